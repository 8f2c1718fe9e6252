//! Writes every built-in world to `sim_min/worlds/<name>.toml` from its generator and seed
//! (`contextslam_sim::builtin_worlds::file_text`). Run from anywhere:
//!
//! ```text
//! cargo run -p contextslam-sim --example write_worlds            # all worlds
//! cargo run -p contextslam-sim --example write_worlds -- mixed   # one
//! ```
//!
//! Then rebuild: the files are embedded with `include_str!`.

use std::path::PathBuf;
use std::process::ExitCode;

use contextslam_sim::builtin_worlds;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let names: Vec<&str> = if args.is_empty() {
        builtin_worlds::NAMES.to_vec()
    } else {
        args.iter().map(String::as_str).collect()
    };
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("worlds");
    for name in names {
        let text = match builtin_worlds::file_text(name) {
            Ok(t) => t,
            Err(e) => {
                eprintln!("{e}");
                return ExitCode::FAILURE;
            }
        };
        let path = dir.join(format!("{name}.toml"));
        if let Err(e) = std::fs::write(&path, text) {
            eprintln!("{}: {e}", path.display());
            return ExitCode::FAILURE;
        }
        println!("wrote {}", path.display());
    }
    ExitCode::SUCCESS
}
