//! Context Identification (§3.2) on images a robot would see: the built-in stores' signs rendered
//! by the simulator at distances, angles, blur and lighting, read by Tesseract, lifted to 3D with
//! the depth image (issue 7's OCR tests; the figures over every sign side are
//! `mission/examples/ocr_sign_images.rs`).

use contextslam_core::product_match::term_matches;
use contextslam_hal::CameraPose;
use contextslam_mission::context_identification::{
    IdentificationConfig, TesseractReader, identify,
};
use contextslam_mission::search::catalogue::{Catalogue, default_catalogue_path};
use contextslam_mission::sign_image_trials::{SignImageResult, sign_trials, standard_looks};
use contextslam_sim::builtin_worlds;
use contextslam_sim::camera_image::{
    DEFAULT_FONT_PATH, FontVec, Look, SceneRenderer, legibility_intrinsics, load_font,
};
use contextslam_sim::sensors::LegibilityCameraConfig;
use std::path::Path;

fn font() -> FontVec {
    load_font(Path::new(DEFAULT_FONT_PATH)).expect("scripts/setup installs fonts-dejavu-core")
}

fn reader() -> TesseractReader {
    TesseractReader::new(None).expect("scripts/setup installs tesseract-ocr-eng")
}

fn share(rs: &[SignImageResult]) -> f64 {
    let read: usize = rs.iter().map(|r| r.read).sum();
    let shown: usize = rs.iter().map(|r| r.expected).sum();
    read as f64 / shown.max(1) as f64
}

/// The goal is ≥ 95 % of the words at ≤ 3 m and up to ±40°; over these 45 images
/// (even light) 1 and 2 m give 100 %, 3 m 98.8 % (with the rectified views; without them 1 m
/// gave 86 %: text slanted by perspective across a board that fills the frame); the floor
/// asserted here is the goal over all and 93 % at each distance. Each word read lands within
/// 5 cm + 2 % of the range of where the string is.
#[test]
fn store_signs_are_read_at_up_to_3_m_and_40_degrees() {
    let (font, mut reader) = (font(), reader());
    let looks = &standard_looks()[..1];
    let mut all = Vec::new();
    for (world, signs) in [("store-like", 0..3), ("real-store", 0..2)] {
        let w = builtin_worlds::load(world).expect("built in");
        for sign in signs {
            let rs = sign_trials(
                &mut reader,
                &font,
                &w,
                sign,
                false,
                &[1.0, 2.0, 3.0],
                &[-40.0, 0.0, 40.0],
                looks,
                &IdentificationConfig::default(),
            )
            .expect("renders and reads");
            all.extend(rs);
        }
    }
    let missed: Vec<_> = all
        .iter()
        .filter(|r| !r.missed.is_empty())
        .map(|r| (r.sign, r.distance_m, r.angle_deg, r.missed.clone()))
        .collect();
    assert!(
        share(&all) >= 0.95,
        "read {:.3}; missed {missed:?}",
        share(&all)
    );
    for d in [1.0, 2.0, 3.0] {
        let at: Vec<_> = all.iter().filter(|r| r.distance_m == d).cloned().collect();
        assert!(
            share(&at) >= 0.93,
            "{d} m: read {:.3}; missed {missed:?}",
            share(&at)
        );
    }
    for r in &all {
        for e in &r.point_errors_m {
            assert!(
                *e < 0.05 + 0.02 * r.distance_m,
                "point error {e} m at {} m",
                r.distance_m
            );
        }
    }
}

/// Dim and noisy, over-exposed and blurred frames at 2 m still give most words; at 6 m the
/// letters (0.07 m, 11 px) are below what the legibility camera model reads (12 px), and OCR
/// is scored there without a goal, but a word it gives is still a true one.
#[test]
fn lighting_and_blur_at_2_m_and_the_far_limit() {
    let (font, mut reader) = (font(), reader());
    let w = builtin_worlds::load("store-like").expect("built in");
    let looks = standard_looks();
    let near = sign_trials(
        &mut reader,
        &font,
        &w,
        1,
        false,
        &[2.0],
        &[0.0, 30.0],
        &looks,
        &IdentificationConfig::default(),
    )
    .expect("renders and reads");
    for look in ["dim", "bright", "blur"] {
        let rs: Vec<_> = near.iter().filter(|r| r.look == look).cloned().collect();
        assert!(share(&rs) >= 0.8, "{look}: read {:.3}", share(&rs));
    }
    let far = sign_trials(
        &mut reader,
        &font,
        &w,
        1,
        false,
        &[6.0],
        &[0.0],
        &looks[..1],
        &IdentificationConfig::default(),
    )
    .expect("renders and reads");
    assert!(far.iter().all(|r| r.read <= r.expected));
}

/// The whole path of §3.2 on one frame from the robot's own camera height: only dictionary
/// strings come out, each at its string's place, also with half the depth pixels missing.
#[test]
fn a_frame_gives_dictionary_strings_at_their_places_despite_depth_holes() {
    let (font, mut reader) = (font(), reader());
    let world = builtin_worlds::load("store-like").expect("built in");
    let scene = SceneRenderer::new(&world, &font).expect("valid world");
    let cam = LegibilityCameraConfig::default();
    let k = legibility_intrinsics(&cam);
    let sign = &world.signs[1];
    let (s, c) = sign.facing.sin_cos();
    let centre = sign.board_centre();
    // 3.5 m in front, on the aisle's axis, at the robot's camera height, tilted up at the sign.
    let position = [centre[0] + 3.5 * c, centre[1] + 3.5 * s, cam.height_m];
    let pose = CameraPose {
        position,
        yaw: sign.facing + std::f32::consts::PI,
        pitch: (centre[2] - position[2]).atan2(3.5),
    };
    let catalogue = Catalogue::load(&default_catalogue_path()).expect("committed catalogue");
    let terms = catalogue.dictionary();
    let targets = contextslam_sim::sensors::text_targets(&world).expect("valid text");
    for dropout in [0.0, 0.5] {
        let look = Look {
            depth_dropout: dropout,
            ..Look::default()
        };
        let frame = scene.render(&pose, &k, &look).expect("valid camera");
        let cfg = IdentificationConfig::default();
        let words = reader
            .read_rgbd(&frame.rgb, &frame.depth, &k, &pose, &cfg)
            .expect("reads");
        let got = identify(&words, &frame.depth, &k, &pose, &terms, &cfg).expect("sizes match");
        assert!(
            got.observations.len() >= 4,
            "dropout {dropout}: {} strings kept of {} lines ({} rejected, {} without depth): {:?}",
            got.observations.len(),
            got.lines,
            got.rejected,
            got.no_depth,
            got.observations.iter().map(|o| &o.text).collect::<Vec<_>>()
        );
        for o in &got.observations {
            let nearest = targets
                .iter()
                .filter(|t| term_matches(&t.text, &o.text, cfg.phi_min))
                .map(|t| {
                    ((t.position[0] - o.point[0]).powi(2)
                        + (t.position[1] - o.point[1]).powi(2)
                        + (t.position[2] - o.point[2]).powi(2))
                    .sqrt()
                })
                .fold(f32::INFINITY, f32::min);
            assert!(
                nearest < 0.15,
                "{:?} lifted {nearest} m from its string",
                o.text
            );
        }
    }
}

/// The closed loop on images (`--perception images`): §5.2.2's first real-store list found
/// with every string coming from Tesseract and every tag from the AprilTag detector, the robot
/// home without a collision, and every landmark aisle detection saw a string of the product
/// dictionary.
#[test]
fn the_closed_loop_on_rendered_images_finds_the_real_store_list() {
    use contextslam_mission::search::search_command::{Perception, SearchOptions, run_search};
    use contextslam_mission::settings::{Settings, default_config_path};
    let settings = Settings::load(&default_config_path()).expect("committed configuration");
    let options = SearchOptions {
        world: "real-store".into(),
        products: ["crackers", "cereal", "granola"].map(String::from).to_vec(),
        people: Some(0),
        perception: Perception::Images,
        ..SearchOptions::default()
    };
    let run = run_search(&settings, &options).expect("the search runs");
    let r = &run.report;
    assert_eq!(r.terminal_state, "done: all found", "{:?}", r.products);
    assert!(r.returned_home && r.collisions == 0, "{r:#?}");
    assert_eq!(r.perception, Perception::Images);
    let camera = r.image_camera.as_ref().expect("the image camera ran");
    assert!(camera["frames"].as_u64().unwrap_or(0) > 20, "{camera}");
    assert!(camera["strings"].as_u64().unwrap_or(0) > 20, "{camera}");
    assert_eq!(camera["errors"].as_u64(), Some(0), "{camera}");
    // The products were found on tags the AprilTag detector read in rendered frames.
    let tags = r
        .image_tag_camera
        .as_ref()
        .expect("the image tag camera ran");
    assert!(tags["frames"].as_u64().unwrap_or(0) > 60, "{tags}");
    assert!(tags["tags"].as_u64().unwrap_or(0) > 10, "{tags}");
    assert_eq!(tags["errors"].as_u64(), Some(0), "{tags}");
    let catalogue = Catalogue::load(&default_catalogue_path()).expect("committed catalogue");
    let terms = catalogue.dictionary();
    for a in &r.aisles {
        for s in &a.context {
            assert!(
                terms.iter().any(|t| term_matches(t, s, 0.7)),
                "aisle {} holds {s:?}, which no dictionary term matches",
                a.number
            );
        }
    }
}

/// The rectified views (`plane_rectification.rs`) are what reads a near board seen from the
/// side: at 1 m and ±40° the full- and half-size passes alone miss strings of these boards
/// (slanted lines, letters foreshortened), and with the view of the board's plane every
/// string is read.
#[test]
fn a_near_board_seen_from_the_side_is_read_through_its_rectified_view() {
    let (font, mut reader) = (font(), reader());
    let looks = &standard_looks()[..1];
    let with_views = IdentificationConfig::default();
    let without = IdentificationConfig {
        rectification: contextslam_mission::plane_rectification::RectificationConfig {
            max_planes: 0,
            ..with_views.rectification
        },
        ..with_views
    };
    let (mut plain, mut viewed) = (Vec::new(), Vec::new());
    for (world, sign) in [("store-like", 0), ("real-store", 0), ("real-store", 1)] {
        let w = builtin_worlds::load(world).expect("built in");
        for (cfg, out) in [(&without, &mut plain), (&with_views, &mut viewed)] {
            let rs = sign_trials(
                &mut reader,
                &font,
                &w,
                sign,
                false,
                &[1.0],
                &[-40.0, 40.0],
                looks,
                cfg,
            )
            .expect("renders and reads");
            out.extend(rs);
        }
    }
    let missed = |rs: &[SignImageResult]| -> Vec<_> {
        rs.iter()
            .filter(|r| !r.missed.is_empty())
            .map(|r| (r.sign, r.angle_deg, r.missed.clone()))
            .collect()
    };
    assert!(
        share(&plain) < share(&viewed),
        "without views {:.3}, with {:.3}",
        share(&plain),
        share(&viewed)
    );
    assert!(
        share(&viewed) >= 0.95,
        "with views read {:.3}; missed {:?} (without views missed {:?})",
        share(&viewed),
        missed(&viewed),
        missed(&plain)
    );
}

/// A frame whose images do not match the camera is refused, naming which and how.
#[test]
fn a_frame_that_does_not_match_its_camera_is_refused() {
    use contextslam_hal::PinholeIntrinsics;
    use contextslam_mission::context_identification::OcrError;
    let mut reader = reader();
    let k = PinholeIntrinsics {
        width: 32,
        height: 24,
        fx: 30.0,
        fy: 30.0,
        cx: 16.0,
        cy: 12.0,
    };
    let pose = CameraPose {
        position: [0.0, 0.0, 1.0],
        yaw: 0.0,
        pitch: 0.0,
    };
    let cfg = IdentificationConfig::default();
    let rgb = image::RgbImage::new(32, 24);
    let e = reader
        .read_rgbd(&rgb, &[1.0; 10], &k, &pose, &cfg)
        .unwrap_err();
    assert!(matches!(e, OcrError::DepthSize { got: 10, .. }), "{e}");
    let small = image::RgbImage::new(16, 24);
    let e = reader
        .read_rgbd(&small, &[1.0; 32 * 24], &k, &pose, &cfg)
        .unwrap_err();
    assert!(
        e.to_string().contains("16×24 pixels for a 32×24 camera"),
        "{e}"
    );
    // A matching blank frame reads nothing and fails nothing.
    let words = reader
        .read_rgbd(&rgb, &[1.0; 32 * 24], &k, &pose, &cfg)
        .expect("matching sizes");
    assert!(words.is_empty());
}
