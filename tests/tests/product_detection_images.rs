//! Product Detection (§3.6.3) on images a robot would see: tag36h11 tags rendered by the
//! simulator on shelf faces at distances, angles, heights, blur and lighting, found and located
//! by the AprilTag detector (issue 7's tag tests; the figures over a wider grid are
//! `mission/examples/apriltag_images.rs`).

use contextslam_hal::CameraPose;
use contextslam_mission::product_detection::TagFamilyPrints;
use contextslam_mission::tag_image_trials::{TagView, default_detector, tag_trials};
use contextslam_sim::builtin_worlds;
use contextslam_sim::camera_image::{
    DEFAULT_FONT_PATH, FontVec, Look, RenderError, SceneRenderer, TagPrint, load_font,
    standard_looks, tag_camera_intrinsics,
};
use contextslam_sim::sensors::{TagCameraConfig, tag_targets};
use contextslam_sim::world::PRODUCT_TAG_SIZE_M;
use std::path::Path;

fn font() -> FontVec {
    load_font(Path::new(DEFAULT_FONT_PATH)).expect("scripts/setup installs fonts-dejavu-core")
}

fn print_of(prints: &TagFamilyPrints) -> impl Fn(u32) -> Option<TagPrint> + '_ {
    |id| {
        prints.cells(id).map(|c| TagPrint {
            cells: c.cells,
            black_cells: c.black_cells,
            black: c.black,
        })
    }
}

/// Within the tag camera's range (≤ 1.5 m), up to 40° off the tag's normal, at the camera's
/// height and 0.5 m above it, centred and near the image's edge, in even, dim and bright light:
/// the rig's figures are 100 % of these frames at 0.6 m and ≥ 94 % at 1.1 m; asserted: ≥ 95 %
/// over all, no wrong id ever, each centre within 1 cm + 2 % of the distance (p95 2.6 cm at
/// 1.5 m over every view of the figures), and the normal within 5° in nine of ten frames.
#[test]
fn shelf_tags_are_found_and_located_up_to_1_5_m_and_40_degrees() {
    let prints = TagFamilyPrints::tag36h11().expect("the family builds");
    let mut detector = default_detector().expect("default configuration is valid");
    let looks: Vec<_> = standard_looks()
        .into_iter()
        .filter(|l| l.name != "blur")
        .collect();
    let mut views = Vec::new();
    for height_m in [0.6, 1.1] {
        for distance_m in [0.5, 1.0, 1.5] {
            for angle_deg in [-40.0, 0.0, 40.0] {
                for offset_rad in [0.0, 0.35] {
                    views.push(TagView {
                        distance_m,
                        angle_deg,
                        height_m,
                        offset_rad,
                    });
                }
            }
        }
    }
    let font = font();
    let mut all = Vec::new();
    for id in [3, 411] {
        all.extend(
            tag_trials(&mut detector, &font, &prints, id, &views, &looks)
                .expect("renders and detects"),
        );
    }
    let missed: Vec<_> = all
        .iter()
        .filter(|r| !r.detected)
        .map(|r| (r.id, r.view, r.look))
        .collect();
    let found = all.iter().filter(|r| r.detected).count();
    assert!(
        found as f64 >= 0.95 * all.len() as f64,
        "found {found} of {}; missed {missed:?}",
        all.len()
    );
    assert_eq!(all.iter().map(|r| r.wrong_ids).sum::<usize>(), 0);
    let mut facing_ok = 0;
    for r in all.iter().filter(|r| r.detected) {
        let e = r.position_error_m.expect("a detection has a position");
        assert!(
            e <= 0.01 + 0.02 * r.view.distance_m,
            "tag {} at {:?} ({}): {e} m off",
            r.id,
            r.view,
            r.look
        );
        if r.facing_error_deg.expect("and a facing") <= 5.0 {
            facing_ok += 1;
        }
    }
    assert!(
        facing_ok * 10 >= found * 9,
        "{facing_ok} of {found} normals within 5°"
    );
}

/// The whole `real-store` with its shelves, signs, packaging and tags drawn: in front of each of
/// a dozen tags, 1 m out at the tag camera's height, a tag in full view is found with its id,
/// and every detection is a tag of the world where that tag is (none invented or misplaced).
#[test]
fn tags_in_a_rendered_store_are_found_where_they_are() {
    let world = builtin_worlds::load("real-store").expect("built in");
    let prints = TagFamilyPrints::tag36h11().expect("the family builds");
    let mut scene = SceneRenderer::new(&world, &font()).expect("renders");
    let n = scene
        .add_tags(&world, PRODUCT_TAG_SIZE_M, print_of(&prints))
        .expect("every tag has a print");
    let targets = tag_targets(&world).expect("tags placed");
    assert_eq!(n, targets.len());
    let cam = TagCameraConfig::default();
    let k = tag_camera_intrinsics(&cam);
    let mut detector = default_detector().expect("valid");
    let step = (targets.len() / 14).max(1);
    let (mut tried, mut hidden) = (0, 0);
    for t in targets.iter().step_by(step) {
        let (s, c) = t.facing.sin_cos();
        let pose = CameraPose {
            position: [t.position[0] + c, t.position[1] + s, cam.height_m],
            yaw: t.facing + std::f32::consts::PI,
            pitch: (t.position[2] - cam.height_m).atan2(1.0),
        };
        let frame = scene.render(&pose, &k, &Look::default()).expect("renders");
        let found = detector.detect_rgb(&frame.rgb, &k, &pose).expect("detects");
        // In full view: its centre and corners are the nearest thing along their rays (the
        // store's packaging, 12 mm off the shelf face, hides some tags, 5 mm off it).
        let half = 0.5 * PRODUCT_TAG_SIZE_M * 10.0 / 8.0 * 0.95;
        let in_view = [
            (0.0, 0.0),
            (-1.0, -1.0),
            (1.0, -1.0),
            (1.0, 1.0),
            (-1.0, 1.0),
        ]
        .iter()
        .all(|&(i, j)| {
            let p = [
                t.position[0] - s * half * i,
                t.position[1] + c * half * i,
                t.position[2] + half * j,
            ];
            let q = pose.to_optical(p);
            k.project(q).is_some_and(|[u, v]| {
                frame
                    .depth_at(u as u32, v as u32)
                    .is_some_and(|z| (z - q[2]).abs() < 0.003)
            })
        });
        if !in_view {
            hidden += 1;
        } else {
            tried += 1;
            assert!(
                found.detections.iter().any(|d| d.id == t.id),
                "tag {} in full view not found from 1 m: {:?}",
                t.id,
                found
            );
        }
        for d in &found.detections {
            let truth = targets
                .iter()
                .find(|x| x.id == d.id)
                .unwrap_or_else(|| panic!("detected id {} is no tag of the world", d.id));
            let e = (0..3)
                .map(|i| (d.position[i] - truth.position[i]).powi(2))
                .sum::<f32>()
                .sqrt();
            assert!(e < 0.06, "tag {} placed {e} m from where it is", d.id);
        }
    }
    assert!(tried >= 10, "{tried} tags in full view, {hidden} hidden");
}

#[test]
fn a_tag_that_cannot_be_printed_is_refused_naming_it() {
    let mut world = builtin_worlds::load("store-like").expect("built in");
    let prints = TagFamilyPrints::tag36h11().expect("the family builds");
    let font = font();
    let id = world.tags[0].id;
    world.tags[0].id = 9000;
    let mut scene = SceneRenderer::new(&world, &font).expect("renders");
    match scene.add_tags(&world, PRODUCT_TAG_SIZE_M, print_of(&prints)) {
        Err(RenderError::BadTag { id: 9000, reason }) => {
            assert!(reason.contains("no code"), "{reason}")
        }
        other => panic!("{other:?}"),
    }
    world.tags[0].id = id;
    let e = scene
        .add_tags(&world, f32::NAN, print_of(&prints))
        .unwrap_err()
        .to_string();
    assert!(e.contains("tag size"), "{e}");
}
