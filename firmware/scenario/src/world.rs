//! The scenario's world, built analytically with `libm` so that it is the same on every target:
//! a closed room with a box in it, signs on the walls, a scripted true path, the noisy odometry
//! along it, the laser's ray-cast ranges and the text observations of Context Identification.

use contextslam_core::context_ekf::RangeBearing;
use contextslam_core::geometry::wrap_angle;
use contextslam_core::rng::SlamRng;
use contextslam_core::{BeamReading, Pose2, ScanGeometry, Timestamp};

/// One wall: from `a` to `b` (m, map frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Segment {
    /// First end.
    pub a: [f32; 2],
    /// Second end.
    pub b: [f32; 2],
}

const fn seg(ax: f32, ay: f32, bx: f32, by: f32) -> Segment {
    Segment {
        a: [ax, ay],
        b: [bx, by],
    }
}

/// The room x ∈ [−2.6, 3.3] m, y ∈ [−2.2, 2.9] m (deliberately not symmetric about the start,
/// so no two poses see the same scan), and a 0.4 × 0.6 m box at x ∈ [2.0, 2.4],
/// y ∈ [−0.9, −0.3]. Every beam from inside the room ends on one of these walls, within the
/// map's 8 × 8 m extent around the start (0, 0).
pub const WALLS: [Segment; 8] = [
    seg(-2.6, -2.2, 3.3, -2.2),
    seg(3.3, -2.2, 3.3, 2.9),
    seg(3.3, 2.9, -2.6, 2.9),
    seg(-2.6, 2.9, -2.6, -2.2),
    seg(2.0, -0.9, 2.4, -0.9),
    seg(2.4, -0.9, 2.4, -0.3),
    seg(2.4, -0.3, 2.0, -0.3),
    seg(2.0, -0.3, 2.0, -0.9),
];

/// A sign: its string and where it hangs (m, map frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sign {
    /// The string Context Identification reads.
    pub text: &'static str,
    /// Position.
    pub at: [f32; 2],
}

/// Four signs; "TEA" twice, so Eq. (11) has to keep two landmarks for one string.
pub const SIGNS: [Sign; 4] = [
    Sign {
        text: "TEA",
        at: [3.3, 0.4],
    },
    Sign {
        text: "CEREAL",
        at: [2.0, -0.6],
    },
    Sign {
        text: "TEA",
        at: [3.3, 2.0],
    },
    Sign {
        text: "PASTA",
        at: [1.0, 2.9],
    },
];

/// Signs are read within this range (m) …
pub const TEXT_RANGE_M: f32 = 3.0;
/// … and this bearing (rad).
pub const TEXT_FOV_RAD: f32 = 1.0;
/// Standard deviations of a text measurement: range (m), bearing (rad).
pub const TEXT_SIGMA: (f32, f32) = (0.05, 0.03);
/// Standard deviation of a laser range (m).
pub const RANGE_SIGMA_M: f32 = 0.01;

/// Beams of the scenario's laser: 181 over ±90° in 1° steps.
pub const BEAMS: usize = 181;

/// The laser: ±90°, 1° steps, 5 cm to 8 m (the room's diagonal is under 7.8 m, so every beam
/// returns), mounted at the base's centre.
#[must_use]
pub fn laser() -> ScanGeometry {
    ScanGeometry {
        angle_min: -core::f32::consts::FRAC_PI_2,
        angle_increment: core::f32::consts::PI / 180.0,
        min_range: 0.05,
        max_range: 8.0,
        sensor_pose: Pose2::IDENTITY,
    }
}

/// Readings of the scripted drive: 24 steps of 5 cm along +x, a quarter turn to the left on a
/// 0.5 m radius in 12 steps of 7.5°, then 16 steps of 5 cm along +y; plus the start.
pub const READINGS: usize = 1 + STRAIGHT_1 + ARC_STEPS + STRAIGHT_2;
const STRAIGHT_1: usize = 24;
const ARC_STEPS: usize = 12;
const STRAIGHT_2: usize = 16;
const STEP_M: f32 = 0.05;
const ARC_RADIUS_M: f32 = 0.5;

/// The true motion from reading `k` to reading `k + 1`, in the robot's frame at reading `k`.
/// The map frame is the world frame and the drive starts at its origin.
#[must_use]
pub fn true_step(k: usize) -> Pose2 {
    if k < STRAIGHT_1 || k >= STRAIGHT_1.saturating_add(ARC_STEPS) {
        Pose2::new(STEP_M, 0.0, 0.0)
    } else {
        // One arc step: the chord of a `dtheta` turn on the radius.
        let dtheta = core::f32::consts::FRAC_PI_2 / ARC_STEPS as f32;
        Pose2::new(
            ARC_RADIUS_M * libm::sinf(dtheta),
            ARC_RADIUS_M * (1.0 - libm::cosf(dtheta)),
            dtheta,
        )
    }
}

/// Readings are 0.1 s apart, from 1 s.
#[must_use]
pub fn stamp(i: usize) -> Timestamp {
    let i = i64::try_from(i).unwrap_or(i64::MAX);
    Timestamp(1_000_000i64.saturating_add(i.saturating_mul(100_000)))
}

/// Distance from `origin` along `angle` to the nearest wall; `f32::INFINITY` if none.
#[must_use]
pub fn ray_cast(origin: [f32; 2], angle: f32, walls: &[Segment]) -> f32 {
    let (dy, dx) = libm::sincosf(angle);
    let mut best = f32::INFINITY;
    for w in walls {
        let (ex, ey) = (w.b[0] - w.a[0], w.b[1] - w.a[1]);
        let den = dx * ey - dy * ex;
        if libm::fabsf(den) < 1e-9 {
            continue;
        }
        let (wx, wy) = (w.a[0] - origin[0], w.a[1] - origin[1]);
        // origin + t·d = a + u·e: t along the ray, u along the wall.
        let t = (wx * ey - wy * ex) / den;
        let u = (wx * dy - wy * dx) / den;
        if t > 0.0 && (0.0..=1.0).contains(&u) && t < best {
            best = t;
        }
    }
    best
}

/// The laser's readings at `pose`: ray-cast ranges plus Gaussian noise; a ray that hits
/// nothing within the maximum range is "no return".
pub fn scan_readings(
    pose: &Pose2,
    geometry: &ScanGeometry,
    rng: &mut SlamRng,
    out: &mut [BeamReading; BEAMS],
) {
    for (i, r) in out.iter_mut().enumerate() {
        let a = pose.theta + geometry.angle_min + geometry.angle_increment * i as f32;
        let d = ray_cast([pose.x, pose.y], a, &WALLS);
        *r = if d < geometry.max_range {
            BeamReading::Range((d + rng.normal(0.0, RANGE_SIGMA_M)).max(geometry.min_range))
        } else {
            BeamReading::NoReturn
        };
    }
}

/// The odometry's report of the true step `truth_step` (robot frame): every distance 3 % too
/// long, plus Gaussian noise growing with the step, as a wheel encoder with a wrong wheel
/// radius would give.
#[must_use]
pub fn odometry_step(truth_step: &Pose2, rng: &mut SlamRng) -> Pose2 {
    let dist = truth_step.translation_norm();
    let sxy = 0.02 * dist + 0.0002;
    let st = 0.02 * libm::fabsf(truth_step.theta) + 0.02 * dist + 0.0002;
    Pose2::new(
        truth_step.x * 1.03 + rng.normal(0.0, sxy),
        truth_step.y * 1.03 + rng.normal(0.0, sxy),
        truth_step.theta + rng.normal(0.0, st),
    )
}

/// The odometry frame's pose at the first reading: arbitrary, unrelated to the map frame.
pub const ODOMETRY_START: Pose2 = Pose2 {
    x: -3.0,
    y: 7.0,
    theta: 2.0,
};

/// The measurement of `sign` from `pose` when it is within the camera's range and field of
/// view (walls are convex from inside and the box hides none of the signs along the drive).
#[must_use]
pub fn see(pose: &Pose2, sign: &Sign, rng: &mut SlamRng) -> Option<RangeBearing> {
    let (dx, dy) = (sign.at[0] - pose.x, sign.at[1] - pose.y);
    let range = libm::sqrtf(dx * dx + dy * dy);
    let bearing = wrap_angle(libm::atan2f(dy, dx) - pose.theta);
    if range > TEXT_RANGE_M || libm::fabsf(bearing) > TEXT_FOV_RAD {
        return None;
    }
    Some(RangeBearing {
        range: range + rng.normal(0.0, TEXT_SIGMA.0),
        bearing: wrap_angle(bearing + rng.normal(0.0, TEXT_SIGMA.1)),
        sigma_range: TEXT_SIGMA.0,
        sigma_bearing: TEXT_SIGMA.1,
    })
}
