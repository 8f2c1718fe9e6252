//! Workspace integration tests (in `tests/tests/`) and the helpers they share.

use std::path::PathBuf;

/// The bodies of the fuzz targets in `fuzz/`, shared with the corpus replay test.
pub mod fuzz_bodies;

/// A file of the shared real data, `../shared/data/slam/<rel>` from the workspace root. Panics
/// with a clear message when it is missing: these tests must not silently skip.
#[must_use]
pub fn shared_data(rel: &str) -> PathBuf {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../shared/data/slam")
        .join(rel);
    assert!(
        p.exists(),
        "missing real data file {} (see ../shared/data/slam/README.md)",
        p.display()
    );
    p
}

/// The committed configuration.
#[must_use]
pub fn committed_settings() -> contextslam_mission::settings::Settings {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../config/contextslam.toml");
    contextslam_mission::settings::Settings::load(&path).expect("committed configuration loads")
}
