//! `contextslam search`: the grocery robot's main job (paper §3, Figure 1), closed loop.
//!
//! | file | what |
//! | --- | --- |
//! | [`host`] | the robot as the loop sees it: the HAL traits and time; the simulator's host |
//! | [`catalogue`] | the product catalogue and the shopping list resolved against it |
//! | [`mission_loop`] | the 10 Hz loop of Figure 1 |
//! | [`search_command`] | `contextslam search`: one search, its report and pictures |
//! | [`context_map_svg`] | the context map picture (Figures 10, 12) |
//! | [`bench_search`] | `contextslam bench search`: §5.2's trials and generated stores |
//! | [`revisit`] | the second visit: a saved map's landmarks and products checked, the map updated |
//! | [`bench_revisit`] | `contextslam bench revisit`: second visits to unchanged and changed stores |
//! | `image_text_camera` (features `sim`, `ocr`) | `--perception images`: rendered frames read by Tesseract as the text camera |
//! | `image_tag_camera` (features `sim`, `apriltag`) | `--perception images`: rendered frames searched by the AprilTag detector as the tag camera |
//! | `delivery_queue` (feature `sim`) | the image cameras' sightings held until their latency has passed |

#[cfg(feature = "sim")]
pub mod bench_revisit;
#[cfg(feature = "sim")]
pub mod bench_search;
pub mod catalogue;
pub mod context_map_svg;
#[cfg(feature = "sim")]
pub mod delivery_queue;
pub mod host;
#[cfg(all(feature = "sim", feature = "apriltag"))]
pub mod image_tag_camera;
#[cfg(all(feature = "sim", feature = "ocr"))]
pub mod image_text_camera;
pub mod mission_loop;
pub mod relocalization;
#[cfg(feature = "sim")]
pub mod relocalization_trials;
pub mod revisit;
#[cfg(feature = "sim")]
pub mod search_command;
