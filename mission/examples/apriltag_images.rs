//! Issue 7's tag figures: detection rate and pose error by distance and angle, and ms per frame
//! with the detector on one thread. Four tag36h11 ids on a shelf face at two heights, seen from
//! 0.5 to 3 m and up to 60° off the tag's normal, on the image's centre and near its edge, under
//! four looks (even light, dim and noisy, over-exposed, blurred)
//! (`mission/src/tag_image_trials.rs`).
//!
//! ```sh
//! cargo run --release --locked -p contextslam-mission --features apriltag \
//!     --example apriltag_images -- out/tags
//! ```
//!
//! Writes `DIR/tags.json` (every frame's outcome) and `DIR/images/*.png` (the even-light, centred
//! frames of the first id at the lower height), and prints the tables.

use contextslam_mission::atomic_file::write_atomic;
use contextslam_mission::product_detection::TagFamilyPrints;
use contextslam_mission::tag_image_trials::{
    TagImageResult, TagView, default_detector, tag_trials,
};
use contextslam_sim::camera_image::{DEFAULT_FONT_PATH, load_font, standard_looks};
use indicatif::{ProgressBar, ProgressStyle};
use std::collections::BTreeMap;
use std::path::PathBuf;

const IDS: [u32; 4] = [0, 137, 292, 586];
const DISTANCES_M: [f32; 6] = [0.5, 1.0, 1.5, 2.0, 2.5, 3.0];
const ANGLES_DEG: [f32; 7] = [-60.0, -40.0, -20.0, 0.0, 20.0, 40.0, 60.0];
const HEIGHTS_M: [f32; 2] = [0.6, 1.4];
const OFFSETS_RAD: [f32; 2] = [0.0, 0.4];

fn percentile(v: &mut [f32], p: f64) -> f32 {
    if v.is_empty() {
        return f32::NAN;
    }
    v.sort_by(f32::total_cmp);
    let i = ((v.len() - 1) as f64 * p).round() as usize;
    v[i]
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = PathBuf::from(std::env::args().nth(1).unwrap_or_else(|| "out/tags".into()));
    std::fs::create_dir_all(out.join("images"))?;
    let font = load_font(std::path::Path::new(DEFAULT_FONT_PATH))?;
    let prints = TagFamilyPrints::tag36h11()?;
    let mut detector = default_detector()?;
    let looks = standard_looks();
    let mut views = Vec::new();
    for &height_m in &HEIGHTS_M {
        for &distance_m in &DISTANCES_M {
            for &angle_deg in &ANGLES_DEG {
                for &offset_rad in &OFFSETS_RAD {
                    views.push(TagView {
                        distance_m,
                        angle_deg,
                        height_m,
                        offset_rad,
                    });
                }
            }
        }
    }
    let bar = ProgressBar::new((IDS.len() * views.len() * looks.len()) as u64).with_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} frames, {eta} left")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let mut results: Vec<TagImageResult> = Vec::new();
    for &id in &IDS {
        for chunk in views.chunks(OFFSETS_RAD.len() * ANGLES_DEG.len()) {
            let rs = tag_trials(&mut detector, &font, &prints, id, chunk, &looks)?;
            bar.inc(rs.len() as u64);
            for r in rs {
                let v = r.view;
                if id == IDS[0]
                    && v.height_m == HEIGHTS_M[0]
                    && v.offset_rad == 0.0
                    && (r.look == "even" || std::env::var("ALL_LOOKS").is_ok())
                {
                    let file = out.join("images").join(format!(
                        "tag{id}-{}m-{}deg-{}.png",
                        v.distance_m, v.angle_deg, r.look
                    ));
                    let mut png = Vec::new();
                    r.image
                        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)?;
                    write_atomic(&file, &png)?;
                }
                results.push(TagImageResult {
                    image: image::RgbImage::new(0, 0),
                    ..r
                });
            }
        }
    }
    bar.finish_and_clear();

    let json: Vec<serde_json::Value> = results
        .iter()
        .map(|r| {
            serde_json::json!({
                "id": r.id,
                "distance_m": r.view.distance_m,
                "angle_deg": r.view.angle_deg,
                "height_m": r.view.height_m,
                "offset_rad": r.view.offset_rad,
                "look": r.look,
                "detected": r.detected,
                "wrong_ids": r.wrong_ids,
                "position_error_m": r.position_error_m,
                "facing_error_deg": r.facing_error_deg,
                "decoded": r.decoded,
                "weak": r.weak,
                "bad_pose": r.bad_pose,
                "detect_ms": r.detect_ms,
            })
        })
        .collect();
    write_atomic(
        &out.join("tags.json"),
        serde_json::to_string_pretty(&json)?.as_bytes(),
    )?;

    let table = |title: &str, key: &dyn Fn(&TagImageResult) -> String| {
        let mut groups: BTreeMap<String, Vec<&TagImageResult>> = BTreeMap::new();
        for r in &results {
            groups.entry(key(r)).or_default().push(r);
        }
        println!("\n{title}");
        println!(
            "| {:<12} | frames | detected | wrong ids | position error median / p95 / max (mm) | facing error median / p95 (deg) |",
            ""
        );
        println!("| --- | --- | --- | --- | --- | --- |");
        for (k, rs) in groups {
            let detected = rs.iter().filter(|r| r.detected).count();
            let wrong: usize = rs.iter().map(|r| r.wrong_ids).sum();
            let mut pe: Vec<f32> = rs
                .iter()
                .filter_map(|r| r.position_error_m.map(|e| e * 1e3))
                .collect();
            let mut fe: Vec<f32> = rs.iter().filter_map(|r| r.facing_error_deg).collect();
            println!(
                "| {k:<12} | {} | {:.1}% | {wrong} | {:.1} / {:.1} / {:.1} | {:.2} / {:.2} |",
                rs.len(),
                100.0 * detected as f64 / rs.len().max(1) as f64,
                percentile(&mut pe, 0.5),
                percentile(&mut pe, 0.95),
                percentile(&mut pe, 1.0),
                percentile(&mut fe, 0.5),
                percentile(&mut fe, 0.95),
            );
        }
    };
    table("by distance", &|r| format!("{:.1} m", r.view.distance_m));
    table("by angle", &|r| format!("{:+.0}°", r.view.angle_deg));
    table("by look", &|r| r.look.to_owned());
    table("by height, placement", &|r| {
        format!(
            "{:.1} m, {}",
            r.view.height_m,
            if r.view.offset_rad == 0.0 {
                "centre"
            } else {
                "edge"
            }
        )
    });
    let mut ms: Vec<f32> = results.iter().map(|r| r.detect_ms as f32).collect();
    println!(
        "\ndetector, one thread, 640 × 480: median {:.2} ms, p95 {:.2} ms, max {:.2} ms per frame over {} frames",
        percentile(&mut ms, 0.5),
        percentile(&mut ms, 0.95),
        percentile(&mut ms, 1.0),
        results.len()
    );
    println!("wrote {}", out.display());
    Ok(())
}
