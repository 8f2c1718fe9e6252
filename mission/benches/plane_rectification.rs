//! The plane search of the rectified OCR views (`plane_rectification.rs`) on one 1280 × 960
//! depth frame of the rendered text camera's intrinsics: a 0.9 × 0.6 m board 1 m ahead seen
//! 40° off its normal, in front of a wall 4 m away seen head-on, the floor below (19 200
//! samples).
//!
//! `cargo bench -p contextslam-mission --bench plane_rectification`

use std::hint::black_box;

use contextslam_hal::{CameraPose, PinholeIntrinsics};
use contextslam_mission::plane_rectification::{RectificationConfig, oblique_planes};
use criterion::{Criterion, criterion_group, criterion_main};

/// Depth along the optical axis of the ray through `(u, v)` to the vertical plane through
/// `c` with horizontal normal `n`, if it meets it in front.
fn plane_hit(ray: [f32; 3], c: [f32; 3], n: [f32; 2]) -> Option<f32> {
    let denom = ray[0] * n[0] + ray[1] * n[1];
    let t = (c[0] * n[0] + c[1] * n[1]) / denom;
    (denom.abs() > 1e-6 && t > 0.0).then_some(t)
}

fn frame(k: &PinholeIntrinsics, cam: &CameraPose) -> Vec<f32> {
    let turn = 40f32.to_radians();
    let board_n = [-(turn.cos()), turn.sin()];
    let along = [turn.sin(), turn.cos()];
    let mut depth = vec![f32::NAN; (k.width * k.height) as usize];
    for v in 0..k.height {
        for u in 0..k.width {
            let ray = cam.ray(k, u as f32 + 0.5, v as f32 + 0.5);
            let mut best = f32::INFINITY;
            if let Some(t) = plane_hit(ray, [1.0, 0.0, 0.0], board_n) {
                let p = [ray[0] * t - 1.0, ray[1] * t, ray[2] * t];
                let s = p[0] * along[0] + p[1] * along[1];
                if s.abs() < 0.45 && p[2].abs() < 0.3 {
                    best = t;
                }
            }
            if let Some(t) = plane_hit(ray, [4.0, 0.0, 0.0], [-1.0, 0.0]) {
                best = best.min(t);
            }
            if ray[2] < -1e-3 {
                best = best.min(cam.position[2] / -ray[2]);
            }
            if best.is_finite() {
                depth[(v * k.width + u) as usize] = best;
            }
        }
    }
    depth
}

fn bench(c: &mut Criterion) {
    let k = contextslam_sim::camera_image::legibility_intrinsics(
        &contextslam_sim::sensors::LegibilityCameraConfig::default(),
    );
    let cam = CameraPose {
        position: [0.0, 0.0, 1.2],
        yaw: 0.0,
        pitch: 0.0,
    };
    let depth = frame(&k, &cam);
    let cfg = RectificationConfig::default();
    let views = oblique_planes(&depth, &k, &cam, &cfg);
    eprintln!(
        "1280 x 960 frame: {} oblique plane(s) {:?}",
        views.len(),
        views
            .iter()
            .map(|v| (v.heading_rad.to_degrees(), v.width, v.height, v.support))
            .collect::<Vec<_>>()
    );
    c.bench_function("oblique_planes 1280x960", |b| {
        b.iter(|| oblique_planes(black_box(&depth), &k, &cam, &cfg))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
