//! contextslam mission layer: reads recordings, runs the contextSLAM core, writes results.

pub mod atomic_file;
pub mod bench_logs;
pub mod carmen;
pub mod carmen_writer;
pub mod eval;
pub mod filter_memory;
#[cfg(feature = "sim")]
pub mod leg_training;
pub mod log_replay;
pub mod map_command;
pub mod map_output;
pub mod odometry_sync;
pub mod pose2d;
pub mod random_forest;
pub mod relations;
pub mod run_stats;
pub mod settings;
#[cfg(feature = "sim")]
pub mod sim_paths;
#[cfg(feature = "sim")]
pub mod sim_run;
#[cfg(feature = "sim")]
pub mod slam_experiment;
pub mod slam_experiment_report;
pub mod timestamp;
pub mod tum;
