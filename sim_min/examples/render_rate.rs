//! The rendered camera's cost per frame (`camera_image.rs`): `store-like` and a generated
//! store, 1280 × 960 frames from poses along an aisle and across the front area, even look.
//!
//! ```sh
//! cargo run --release --locked -p contextslam-sim --example render_rate
//! ```

use contextslam_sim::builtin_worlds;
use contextslam_sim::camera_image::{
    CameraPose, DEFAULT_FONT_PATH, Look, SceneRenderer, legibility_intrinsics, load_font,
};
use contextslam_sim::sensors::LegibilityCameraConfig;
use std::time::Instant;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let font = load_font(std::path::Path::new(DEFAULT_FONT_PATH))?;
    let k = legibility_intrinsics(&LegibilityCameraConfig::default());
    for name in ["store-like", "real-store"] {
        let world = builtin_worlds::load(name)?;
        let t0 = Instant::now();
        let scene = SceneRenderer::new(&world, &font)?;
        let build_ms = t0.elapsed().as_secs_f64() * 1e3;
        let [x0, y0, x1, y1] = world.bounds;
        let mut times = Vec::new();
        let mut bare_times = Vec::new();
        for i in 0..20 {
            let f = i as f32 / 19.0;
            let pose = CameraPose {
                position: [x0 + (x1 - x0) * (0.2 + 0.6 * f), y0 + (y1 - y0) * 0.15, 1.2],
                yaw: 1.0 + f,
                pitch: 0.3,
            };
            let t = Instant::now();
            let frame = scene.render(&pose, &k, &Look::default())?;
            times.push(t.elapsed().as_secs_f64() * 1e3);
            std::hint::black_box(frame);
            let t = Instant::now();
            let bare = Look {
                blur_sigma_px: 0.0,
                noise_sigma: 0.0,
                ..Look::default()
            };
            let frame = scene.render(&pose, &k, &bare)?;
            bare_times.push(t.elapsed().as_secs_f64() * 1e3);
            std::hint::black_box(frame);
        }
        times.sort_by(f64::total_cmp);
        bare_times.sort_by(f64::total_cmp);
        println!(
            "{name}: scene built in {build_ms:.0} ms; per 1280×960 frame median {:.0} ms, max {:.0} ms; without blur and noise median {:.0} ms",
            times[times.len() / 2],
            times[times.len() - 1],
            bare_times[bare_times.len() / 2]
        );
    }
    Ok(())
}
