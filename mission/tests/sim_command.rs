//! `contextslam sim` end to end: a short run of a §5.1 world writes every output, its estimate
//! is accurate, and its CARMEN log reads back (and maps with `contextslam map`'s code).
#![cfg(feature = "sim")]

use contextslam_mission::carmen::{CarmenReader, Record};
use contextslam_mission::log_replay::ReplayOptions;
use contextslam_mission::map_command::{MapSource, run_map};
use contextslam_mission::settings::Settings;
use contextslam_mission::sim_run::{SimOptions, SimRunError, run_sim_to_dir};
use contextslam_mission::tum::read_tum;
use std::path::PathBuf;

/// With text, the RMSE of Eq. (21) over 60 s of `dead-ends` path 0 stays under this (m); the
/// run measures about 0.03 m, the raw odometry about 0.12 m.
const MAX_RMSE_WITH_TEXT_M: f64 = 0.2;

fn settings() -> Settings {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../config/contextslam.toml");
    Settings::load(&path).expect("committed configuration")
}

#[test]
fn short_sim_run_writes_everything_and_its_log_round_trips() {
    let dir = tempfile::tempdir().expect("temp dir");
    let settings = settings();
    let options = SimOptions {
        world: "dead-ends".into(),
        path: 0,
        seed: 1,
        world_seed: 1,
        text: true,
        max_seconds: 60.0,
        ..SimOptions::default()
    };
    let out = run_sim_to_dir(&settings, &options, dir.path()).expect("sim run");
    let s = &out.summary;
    println!(
        "dead-ends path 0, 60 s: RMSE {:.3} m (odometry {:.3} m), {} readings, {} updates, {} text sightings, {} collisions, path {:.1} m, driven {:.1} m",
        s.rmse_m,
        s.odometry_rmse_m,
        s.readings,
        s.updates,
        s.text_sightings,
        s.collisions,
        s.path_length_m,
        s.driven_length_m
    );
    for f in [
        "truth.tum",
        "estimate.tum",
        "map.png",
        "map.pgm",
        "map.yaml",
        "run.clf",
        "summary.json",
    ] {
        let p = dir.path().join(f);
        assert!(
            std::fs::metadata(&p).is_ok_and(|m| m.len() > 0),
            "{f} missing or empty"
        );
    }
    assert!(
        s.rmse_m.is_finite() && s.rmse_m < MAX_RMSE_WITH_TEXT_M,
        "RMSE {}",
        s.rmse_m
    );
    assert!(
        s.readings >= 590,
        "{} readings in 60 s at 10 Hz",
        s.readings
    );
    assert!(s.updates > 50 && s.text_sightings > 0);
    assert!(s.path_length_m > 10.0 && s.driven_length_m > 5.0);

    // The TUM files read back, one pose per reading, on the same stamps.
    let truth = read_tum(&dir.path().join("truth.tum")).expect("truth.tum");
    let estimate = read_tum(&dir.path().join("estimate.tum")).expect("estimate.tum");
    assert_eq!(truth.len(), s.readings);
    assert_eq!(estimate.len(), s.readings);
    assert!(truth.iter().zip(&estimate).all(|(a, b)| a.0 == b.0));

    // summary.json holds the numbers.
    let json: serde_json::Value = serde_json::from_slice(
        &std::fs::read(dir.path().join("summary.json")).expect("summary.json"),
    )
    .expect("JSON");
    assert_eq!(json["readings"], s.readings);
    assert!(
        json["rmse_m"]
            .as_f64()
            .is_some_and(|r| (r - s.rmse_m).abs() < 1e-12)
    );
    assert_eq!(json["method"], "contextslam");

    // The CARMEN log: every reading as a laser line on the reading's stamp, 360 beams,
    // with ODOM lines around them, all readable by the mission's own reader.
    let clf = dir.path().join("run.clf");
    let records: Vec<Record> = CarmenReader::open(&clf)
        .expect("open run.clf")
        .collect::<Result<_, _>>()
        .expect("run.clf reads back");
    let lasers: Vec<_> = records
        .iter()
        .filter_map(|r| match r {
            Record::Laser(l) => Some(l),
            _ => None,
        })
        .collect();
    let odoms = records
        .iter()
        .filter(|r| matches!(r, Record::Odometry(_)))
        .count();
    assert_eq!(lasers.len(), s.readings);
    assert!(odoms >= 5 * s.readings - 5, "{odoms} ODOM lines");
    for (l, (t, _)) in lasers.iter().zip(&truth) {
        assert_eq!(l.ipc_timestamp, *t);
        assert_eq!(l.ranges.len(), 360);
        assert_eq!(l.max_range, Some(20.0));
    }
    assert_eq!(out.log.laser_lines(), s.readings);

    // `contextslam map --log DIR/run.clf` on it.
    let map_dir = dir.path().join("map");
    let (replay, stats) = run_map(
        MapSource::Carmen(&clf),
        &map_dir,
        &settings,
        &ReplayOptions {
            seed: 1,
            ..ReplayOptions::default()
        },
    )
    .expect("contextslam map on run.clf");
    assert_eq!(stats.readings, s.readings);
    assert_eq!(
        replay.odometry_sync.interpolated + replay.odometry_sync.kept,
        s.readings
    );
    // The replay (laser only) also stays near the truth over this short stretch.
    let (mut sum, mut n) = (0.0f64, 0usize);
    for ((_, e), (_, t)) in replay.trajectory.iter().zip(&truth) {
        sum += (e.x - t.x).powi(2) + (e.y - t.y).powi(2);
        n += 1;
    }
    let replay_rmse = (sum / n as f64).sqrt();
    println!("replay of run.clf (laser only): RMSE {replay_rmse:.3} m");
    assert!(replay_rmse.is_finite() && replay_rmse < 1.0);
    assert!(map_dir.join("trajectory.tum").exists() && map_dir.join("map.pgm").exists());
}

#[test]
fn bad_options_are_typed_errors() {
    let dir = tempfile::tempdir().expect("temp dir");
    let settings = settings();
    let bad_world = SimOptions {
        world: "no-such-world.toml".into(),
        ..SimOptions::default()
    };
    let e = run_sim_to_dir(&settings, &bad_world, dir.path()).err();
    assert!(matches!(e, Some(SimRunError::World { .. })), "{e:?}");
    assert!(e.is_some_and(|e| e.to_string().contains("no-such-world.toml")));
    let bad_sigma = SimOptions {
        sigma_r2: -1.0,
        ..SimOptions::default()
    };
    let e = run_sim_to_dir(&settings, &bad_sigma, dir.path()).err();
    assert!(
        matches!(
            e,
            Some(SimRunError::BadOption {
                flag: "--sigma-r2",
                ..
            })
        ),
        "{e:?}"
    );
    let bad_path = SimOptions {
        path: 7,
        ..SimOptions::default()
    };
    let e = run_sim_to_dir(&settings, &bad_path, dir.path()).err();
    assert!(matches!(e, Some(SimRunError::Path(_))), "{e:?}");
}
