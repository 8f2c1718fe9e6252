//! The second visit, closed loop (issue 8): a blind search of the store-like layout saves its
//! context map; the store is re-arranged (`--change SEED`: two aisles' signs swapped with
//! their products, a product moved, a sign repainted with a new category, a shelf moved); a
//! search from the saved map finds every product; its updated map's landmarks match the
//! changed store wherever the visit looked, and none of the strings the change took away
//! remain there. The saved file survives a load and a second save byte for byte, and a
//! corrupted or foreign file is refused with a message naming it.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::indexing_slicing)]

use contextslam_mission::context_map_file::SavedMap;
use contextslam_mission::search::bench_revisit::{STALE_TOLERANCE_M, stale_landmarks};
use contextslam_mission::search::search_command::{
    SearchError, SearchOptions, changed_world, run_search, search_world, write_search_outputs,
};
use contextslam_tests::committed_settings;

const CHANGE_SEED: u64 = 7;

#[test]
fn search_change_the_store_search_again_from_the_map() {
    let settings = committed_settings();
    let dir = tempfile::tempdir().unwrap();
    let first = run_search(&settings, &SearchOptions::default()).unwrap();
    assert!(first.report.products.iter().all(|p| p.found));
    write_search_outputs(&first, dir.path()).unwrap();
    let path = dir.path().join("context_map.cslam");

    // The file: loads, saves again byte-identical.
    let bytes = std::fs::read(&path).unwrap();
    let map = SavedMap::load(&path).unwrap();
    assert_eq!(map.visits, 1);
    assert!(!map.landmarks.is_empty() && !map.tiles.is_empty() && !map.products.is_empty());
    let again = dir.path().join("again.cslam");
    map.save(&again).unwrap();
    assert_eq!(std::fs::read(&again).unwrap(), bytes);

    // The changed store, searched from the map.
    let changed = SearchOptions {
        change: Some(CHANGE_SEED),
        world_seed: 2,
        map: Some(path.clone()),
        ..SearchOptions::default()
    };
    let store = changed_world(search_world("store-like", None).unwrap(), &changed).unwrap();
    let original = search_world("store-like", None).unwrap();
    assert_ne!(
        store.signs, original.signs,
        "the change re-arranged the signs"
    );
    let second = run_search(&settings, &changed).unwrap();
    for p in &second.report.products {
        assert!(p.found, "{} not found on the second visit", p.name);
    }
    assert!(second.report.returned_home);
    assert_eq!(second.report.visits_before, 1);
    let revisit = second.report.revisit.clone().unwrap();
    assert!(revisit.landmarks_removed > 0, "{revisit:?}");

    // Landmarks where the visit looked match the changed store within the tolerance.
    let stale = stale_landmarks(&second.updated_map, &store, &second);
    let looked: Vec<_> = stale.iter().filter(|s| s.2).collect();
    assert!(
        looked.is_empty(),
        "stale landmarks left where the visit looked (tolerance {STALE_TOLERANCE_M} m): {looked:?}"
    );
    // None of the strings the change took off a sign remains at that sign, where looked at.
    for (old, new) in original.signs.iter().zip(&store.signs) {
        for gone in old.front.iter().filter(|s| !new.front.contains(s)) {
            let left = second.updated_map.landmarks.iter().any(|l| {
                &l.text == gone
                    && (l.mean[0] - old.position[0]).hypot(l.mean[1] - old.position[1])
                        <= STALE_TOLERANCE_M
                    && second.visit.looked_at(&l.text, l.mean)
            });
            assert!(
                !left,
                "`{gone}` was taken off the sign at {:?} but remains",
                old.position
            );
        }
    }
    assert_eq!(second.updated_map.visits, 2);
}

#[test]
fn a_corrupt_or_foreign_map_is_refused_naming_the_file() {
    let settings = committed_settings();
    let dir = tempfile::tempdir().unwrap();
    let corrupt = dir.path().join("corrupt.cslam");
    // A real map's bytes with one flipped: the checksum catches it.
    let map = SavedMap {
        config_hash: settings.hash(),
        resolution_m: settings.slam.grid.resolution_m,
        center: [0.0, 0.0],
        home: [0.0, 0.0, 0.0],
        visits: 1,
        tiles: vec![],
        landmarks: vec![],
        aisles: vec![],
        products: vec![],
    };
    let mut bytes = map.to_bytes().unwrap();
    let mid = bytes.len() / 2;
    bytes[mid] ^= 1;
    std::fs::write(&corrupt, &bytes).unwrap();
    let foreign = dir.path().join("map.pgm");
    std::fs::write(&foreign, b"P5\n2 2\n255\n\0\0\0\0").unwrap();
    let other_config = dir.path().join("other.cslam");
    SavedMap {
        config_hash: "0000000000000000".into(),
        ..map
    }
    .save(&other_config)
    .unwrap();
    for (path, says) in [
        (&corrupt, "checksum"),
        (&foreign, "not a contextslam map"),
        (&other_config, "made with configuration 0000000000000000"),
        (&dir.path().join("missing.cslam"), "cannot read the map"),
    ] {
        let options = SearchOptions {
            map: Some(path.clone()),
            max_seconds: 5.0,
            ..SearchOptions::default()
        };
        let Err(e) = run_search(&settings, &options) else {
            panic!("{} was accepted", path.display());
        };
        assert!(matches!(e, SearchError::Map(_)), "{e}");
        let msg = e.to_string();
        assert!(msg.contains(&path.display().to_string()), "{msg}");
        assert!(msg.contains(says), "{msg}");
    }
}
