//! contextslam mission layer: reads recordings, runs the contextSLAM core, writes results.

pub mod atomic_file;
pub mod bench_logs;
pub mod carmen;
pub mod carmen_writer;
pub mod context_identification;
pub mod context_map_file;
pub mod eval;
pub mod filter_memory;
pub mod filter_worker;
pub mod foxglove_live;
#[cfg(feature = "sim")]
pub mod leg_training;
pub mod log_replay;
pub mod map_command;
pub mod map_output;
pub mod mcap_recording;
pub mod mcap_replay;
pub mod navigation;
pub mod odometry_sync;
pub mod plane_rectification;
pub mod pose2d;
#[cfg(feature = "apriltag")]
pub mod product_detection;
pub mod random_forest;
pub mod relations;
pub mod ros_replay;
#[cfg(feature = "rosbag")]
pub mod rosbag_replay;
pub mod run_stats;
pub mod search;
pub mod settings;
#[cfg(all(feature = "ocr", feature = "sim"))]
pub mod sign_image_trials;
#[cfg(feature = "sim")]
pub mod sim_paths;
#[cfg(feature = "sim")]
pub mod sim_run;
#[cfg(feature = "sim")]
pub mod slam_experiment;
pub mod slam_experiment_report;
#[cfg(all(feature = "apriltag", feature = "sim"))]
pub mod tag_image_trials;
pub mod timestamp;
pub mod tum;
