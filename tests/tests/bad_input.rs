//! Bad input gives a typed error naming file, line and field, or a counted skip — never a
//! panic, and never a half-written output.

use contextslam_mission::log_replay::{ReplayError, ReplayOptions, replay_carmen};
use contextslam_mission::map_command::{MapSource, run_map};
use contextslam_tests::{committed_settings, shared_data};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// A synthetic CARMEN log in a 6 × 4 m room, the robot driving 2 m forward, with `extra(i)`
/// spliced in after reading i.
fn room_log(dir: &Path, extra: impl Fn(usize, f64, f64) -> Option<String>) -> PathBuf {
    let mut s = String::from("# synthetic\nPARAM robot_frontlaser_offset 0.0 nohost 0\n");
    for i in 0..60usize {
        let x = -1.0 + 0.035 * i as f64;
        let mut ranges = Vec::new();
        for b in 0..180 {
            let a = -std::f64::consts::FRAC_PI_2 + b as f64 * std::f64::consts::PI / 180.0;
            let (dx, dy) = (a.cos(), a.sin());
            let mut best = f64::INFINITY;
            for (wx, wy, nx, ny) in [
                (3.0, 0.0, 1.0, 0.0),
                (-3.0, 0.0, 1.0, 0.0),
                (0.0, 2.0, 0.0, 1.0),
                (0.0, -2.0, 0.0, 1.0),
            ] {
                let den = dx * nx + dy * ny;
                if den.abs() > 1e-9 {
                    let t = ((wx - x) * nx + wy * ny) / den;
                    if t > 0.0 {
                        best = best.min(t);
                    }
                }
            }
            ranges.push(format!("{best:.3}"));
        }
        let t = 100.0 + 0.2 * i as f64;
        writeln!(s, "ODOM {x:.4} 0.0 0.0 0.1 0.0 0.0 {t:.6} nohost 0").unwrap();
        writeln!(
            s,
            "FLASER 180 {} {x:.4} 0.0 0.0 {x:.4} 0.0 0.0 {t:.6} nohost 0",
            ranges.join(" ")
        )
        .unwrap();
        if let Some(e) = extra(i, x, t) {
            s.push_str(&e);
            s.push('\n');
        }
    }
    let p = dir.join("room.clf");
    std::fs::write(&p, s).unwrap();
    p
}

#[test]
fn malformed_line_is_an_error_naming_line_and_field() {
    let dir = tempfile::tempdir().unwrap();
    let log = room_log(dir.path(), |i, _, _| {
        (i == 10).then(|| "FLASER 180 1.0 2.0 three".to_string())
    });
    let err = replay_carmen(&log, &committed_settings(), &ReplayOptions::default())
        .err()
        .expect("a malformed line stops the replay");
    let msg = err.to_string();
    assert!(matches!(err, ReplayError::Log(_)), "{msg}");
    assert!(
        msg.contains("room.clf:") && msg.contains("FLASER"),
        "names the file and message: {msg}"
    );
    // Line 2 (PARAM) + 2 lines per reading for 11 readings + the comment: the bad line is 25.
    assert!(msg.contains(":25:"), "names the line: {msg}");
    // Skipping instead: the line is counted, the rest is mapped.
    let options = ReplayOptions {
        skip_bad_lines: true,
        ..ReplayOptions::default()
    };
    let out = replay_carmen(&log, &committed_settings(), &options).expect("skipped");
    assert_eq!(out.skipped_lines, 1);
    assert_eq!(out.trajectory.len(), 60);
}

#[test]
fn nan_inf_and_empty_scans_are_counted_not_fatal() {
    let dir = tempfile::tempdir().unwrap();
    let log = room_log(dir.path(), |i, x, t| {
        let bad = match i {
            5 => vec!["nan"; 90]
                .into_iter()
                .chain(vec!["inf"; 90])
                .collect::<Vec<_>>(),
            7 => vec![],
            9 => vec!["-1.0"; 180],
            _ => return None,
        };
        let t = t + 0.01;
        Some(format!(
            "FLASER {} {} {x:.4} 0.0 0.0 {x:.4} 0.0 0.0 {t:.6} nohost 0",
            bad.len(),
            bad.join(" ")
        ))
    });
    let out =
        replay_carmen(&log, &committed_settings(), &ReplayOptions::default()).expect("replayed");
    assert_eq!(out.trajectory.len(), 63);
    assert_eq!(
        out.filter_stats.beams_invalid, 360,
        "NaN, inf and negative readings counted"
    );
    assert_eq!(out.filter_stats.odometry_jumps, 0);
    assert!(out.trajectory.iter().all(|(_, p)| p.is_finite()));
}

#[test]
fn absurd_odometry_jump_is_counted_and_not_applied() {
    let dir = tempfile::tempdir().unwrap();
    // After reading 30 the odometry jumps 500 m away within 0.1 s and stays there.
    let log_text = std::fs::read_to_string(room_log(dir.path(), |_, _, _| None)).unwrap();
    let jumped: String = log_text
        .lines()
        .map(|l| {
            let mut f: Vec<String> = l.split_whitespace().map(str::to_string).collect();
            let (kind, t) = match f.first().map(String::as_str) {
                Some("ODOM") => ("ODOM", f.get(7).and_then(|t| t.parse::<f64>().ok())),
                Some("FLASER") => ("FLASER", f.get(188).and_then(|t| t.parse::<f64>().ok())),
                _ => ("", None),
            };
            if let Some(t) = t.filter(|&t| t >= 106.1) {
                let _ = t;
                let idx: &[usize] = if kind == "ODOM" { &[1] } else { &[182, 185] };
                for &i in idx {
                    let v: f64 = f[i].parse().unwrap();
                    f[i] = format!("{:.4}", v + 500.0);
                }
            }
            f.join(" ") + "\n"
        })
        .collect();
    let log = dir.path().join("jump.clf");
    std::fs::write(&log, jumped).unwrap();
    let out =
        replay_carmen(&log, &committed_settings(), &ReplayOptions::default()).expect("replayed");
    assert_eq!(out.filter_stats.odometry_jumps, 1, "one jump, counted");
    let last = out.trajectory.last().unwrap().1;
    assert!(
        last.x < 10.0,
        "the jump was not applied as motion: {last:?}"
    );
}

#[test]
fn missing_log_is_a_clear_error_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let err = run_map(
        MapSource::Carmen(Path::new("/nonexistent/x.clf")),
        &out,
        &committed_settings(),
        &ReplayOptions::default(),
    )
    .err()
    .expect("error");
    assert!(err.to_string().contains("/nonexistent/x.clf"), "{err}");
    assert!(!out.join("trajectory.tum").exists());
    let _ = shared_data("intel/intel.clf");
}
