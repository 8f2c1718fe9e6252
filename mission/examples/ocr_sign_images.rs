//! Issue 7's OCR figures: words read correctly per sign image at 1, 2, 3 and 6 m and up to ±40°,
//! under four looks (even light, dim and noisy, over-exposed, blurred), and ms per image with
//! Tesseract on one thread. Every sign side of the built-in `store-like` and `real-store`
//! worlds, rendered alone (`mission/src/sign_image_trials.rs`).
//!
//! ```sh
//! OMP_THREAD_LIMIT=1 cargo run --release --locked -p contextslam-mission --features ocr \
//!     --example ocr_sign_images -- out/ocr [DISTANCES]
//! ```
//!
//! `DISTANCES` (metres, comma-separated, default `1,2,3,6`) measures fewer distances.
//!
//! Writes `DIR/ocr.json` (every image's outcome) and `DIR/images/*.png` (the even-light frames
//! of each world's first sign), and prints the tables.

use contextslam_mission::atomic_file::write_atomic;
use contextslam_mission::context_identification::{IdentificationConfig, TesseractReader};
use contextslam_mission::sign_image_trials::{SignImageResult, sign_trials, standard_looks};
use contextslam_sim::builtin_worlds;
use contextslam_sim::camera_image::{DEFAULT_FONT_PATH, load_font};
use indicatif::{ProgressBar, ProgressStyle};
use std::collections::BTreeMap;
use std::path::PathBuf;

const DISTANCES_M: [f32; 4] = [1.0, 2.0, 3.0, 6.0];
const ANGLES_DEG: [f32; 5] = [-40.0, -20.0, 0.0, 20.0, 40.0];

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let out = PathBuf::from(std::env::args().nth(1).unwrap_or_else(|| "out/ocr".into()));
    let distances: Vec<f32> = match std::env::args().nth(2) {
        None => DISTANCES_M.to_vec(),
        Some(list) => list
            .split(',')
            .map(|d| {
                d.trim()
                    .parse::<f32>()
                    .ok()
                    .filter(|d| d.is_finite() && *d > 0.0)
                    .ok_or_else(|| format!("DISTANCES: `{d}` is not a positive number of metres"))
            })
            .collect::<Result<_, _>>()?,
    };
    std::fs::create_dir_all(out.join("images"))?;
    if std::env::var("OMP_THREAD_LIMIT").as_deref() != Ok("1") {
        eprintln!("note: OMP_THREAD_LIMIT is not 1: Tesseract may use several threads");
    }
    let font = load_font(std::path::Path::new(DEFAULT_FONT_PATH))?;
    let mut reader = TesseractReader::new(None)?;
    let looks = standard_looks();
    let worlds = ["store-like", "real-store"];
    let mut faces = Vec::new();
    for name in worlds {
        let world = builtin_worlds::load(name)?;
        for (i, s) in world.signs.iter().enumerate() {
            if !s.front.is_empty() {
                faces.push((name, world.clone(), i, false));
            }
            if !s.back.is_empty() {
                faces.push((name, world.clone(), i, true));
            }
        }
    }
    let total = faces.len() * distances.len() * ANGLES_DEG.len() * looks.len();
    let bar = ProgressBar::new(total as u64).with_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} images, {eta} left")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let mut results: Vec<(&str, SignImageResult)> = Vec::new();
    for (name, world, sign, back) in &faces {
        let rs = sign_trials(
            &mut reader,
            &font,
            world,
            *sign,
            *back,
            &distances,
            &ANGLES_DEG,
            &looks,
            &IdentificationConfig::default(),
        )?;
        bar.inc(rs.len() as u64);
        for r in rs {
            if r.sign == 0 && !r.back && r.look == "even" {
                let file = out.join("images").join(format!(
                    "{name}-sign0-{}m-{}deg.png",
                    r.distance_m, r.angle_deg
                ));
                let mut png = Vec::new();
                r.image
                    .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)?;
                write_atomic(&file, &png)?;
            }
            // The frame is written (or not wanted): dropped, so 960 frames of 3.7 MB are not
            // all held until the tables are made.
            let r = SignImageResult {
                image: image::RgbImage::new(0, 0),
                ..r
            };
            results.push((name, r));
        }
    }
    bar.finish_and_clear();

    // Words read ÷ words shown, by distance × angle (all looks), and by distance × look.
    let mut by_da: BTreeMap<(u32, i32), (usize, usize)> = BTreeMap::new();
    let mut by_dl: BTreeMap<(u32, &str), (usize, usize)> = BTreeMap::new();
    let mut errors: BTreeMap<u32, Vec<f32>> = BTreeMap::new();
    let mut ms: Vec<f64> = Vec::new();
    let mut spurious = 0;
    for (_, r) in &results {
        let d = (r.distance_m * 10.0).round() as u32;
        let e = by_da.entry((d, r.angle_deg.round() as i32)).or_default();
        e.0 += r.read;
        e.1 += r.expected;
        let e = by_dl.entry((d, r.look)).or_default();
        e.0 += r.read;
        e.1 += r.expected;
        errors.entry(d).or_default().extend(&r.point_errors_m);
        ms.push(r.ocr_ms);
        spurious += r.spurious;
    }
    let pct = |(a, b): (usize, usize)| 100.0 * a as f64 / b.max(1) as f64;
    println!(
        "{} images ({} sign sides of {}), words read correctly (exact, normalised), all looks:\n",
        results.len(),
        faces.len(),
        worlds.join(", ")
    );
    print!("| distance |");
    for a in ANGLES_DEG {
        print!(" {a:+}° |");
    }
    println!(" all |\n| --- |{}", " --- |".repeat(ANGLES_DEG.len() + 1));
    for &d in &distances {
        let dk = (d * 10.0).round() as u32;
        print!("| {d} m |");
        let mut sum = (0, 0);
        for a in ANGLES_DEG {
            let v = by_da
                .get(&(dk, a.round() as i32))
                .copied()
                .unwrap_or_default();
            sum.0 += v.0;
            sum.1 += v.1;
            print!(" {:.1} % |", pct(v));
        }
        println!(" {:.1} % |", pct(sum));
    }
    println!("\nBy look (all angles):\n");
    print!("| distance |");
    for l in &looks {
        print!(" {} |", l.name);
    }
    println!(
        " point error median / max (m) |\n| --- |{}",
        " --- |".repeat(looks.len() + 1)
    );
    for &d in &distances {
        let dk = (d * 10.0).round() as u32;
        print!("| {d} m |");
        for l in &looks {
            let v = by_dl.get(&(dk, l.name)).copied().unwrap_or_default();
            print!(" {:.1} % |", pct(v));
        }
        let mut e = errors.get(&dk).cloned().unwrap_or_default();
        e.sort_by(f32::total_cmp);
        let med = e.get(e.len() / 2).copied().unwrap_or(f32::NAN);
        let max = e.last().copied().unwrap_or(f32::NAN);
        println!(" {med:.3} / {max:.3} |");
    }
    ms.sort_by(f64::total_cmp);
    let mean = ms.iter().sum::<f64>() / ms.len().max(1) as f64;
    let p95 = ms.get(ms.len() * 95 / 100).copied().unwrap_or(f64::NAN);
    println!(
        "\nTesseract per 1280×960 image: mean {mean:.0} ms, median {:.0} ms, p95 {p95:.0} ms; lines on no board: {spurious}",
        ms.get(ms.len() / 2).copied().unwrap_or(f64::NAN)
    );

    let json: Vec<serde_json::Value> = results
        .iter()
        .map(|(world, r)| {
            serde_json::json!({
                "world": world, "sign": r.sign, "back": r.back,
                "distance_m": r.distance_m, "angle_deg": r.angle_deg, "look": r.look,
                "expected": r.expected, "read": r.read, "missed": r.missed,
                "point_errors_m": r.point_errors_m, "spurious": r.spurious, "ocr_ms": r.ocr_ms,
            })
        })
        .collect();
    write_atomic(
        &out.join("ocr.json"),
        serde_json::to_string_pretty(&json)?.as_bytes(),
    )?;
    println!("wrote {}", out.join("ocr.json").display());
    Ok(())
}
