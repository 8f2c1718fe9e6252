//! The geometry of an RGB-D camera: pinhole intrinsics and the camera's pose in its parent
//! frame (the robot's base, or the world for a rendered frame). Shared by the simulator's
//! renderer (which projects the world into pixels) and Context Identification (which lifts a
//! word's pixels back to a point), so both use one convention.
//!
//! Conventions: the optical frame has x right, y down, z forward (as ROS's `*_optical_frame`);
//! the parent frame has z up. A pose's `yaw` turns the optical axis about the parent's z,
//! `pitch` tilts it up. Depth is z-depth along the optical axis (m), as RGB-D cameras report it.

use libm::{cosf, sinf};

/// Pinhole intrinsics (pixels), no lens distortion: a point `(x, y, z)` of the optical frame
/// with `z > 0` is at pixel `u = fx·x/z + cx`, `v = fy·y/z + cy` (pixel `(0, 0)`'s centre at
/// `(0.5, 0.5)`).
///
/// Invariant ([`PinholeIntrinsics::is_valid`]): `width` and `height` in `1..=8192`, `fx` and
/// `fy` finite and positive, `cx` and `cy` finite.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PinholeIntrinsics {
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// Focal length along x (px).
    pub fx: f32,
    /// Focal length along y (px).
    pub fy: f32,
    /// Principal point x (px).
    pub cx: f32,
    /// Principal point y (px).
    pub cy: f32,
}

impl PinholeIntrinsics {
    /// Largest image side accepted (px).
    pub const MAX_SIDE: u32 = 8192;

    /// The invariant of the type's doc.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        (1..=Self::MAX_SIDE).contains(&self.width)
            && (1..=Self::MAX_SIDE).contains(&self.height)
            && self.fx.is_finite()
            && self.fx > 0.0
            && self.fy.is_finite()
            && self.fy > 0.0
            && self.cx.is_finite()
            && self.cy.is_finite()
    }

    /// The point of the optical frame at pixel `(u, v)` (fractional, pixel centres at +0.5)
    /// and z-depth `depth` (m).
    #[must_use]
    pub fn unproject(&self, u: f32, v: f32, depth: f32) -> [f32; 3] {
        [
            (u - self.cx) * depth / self.fx,
            (v - self.cy) * depth / self.fy,
            depth,
        ]
    }

    /// The pixel `(u, v)` of a point of the optical frame; `None` behind the camera
    /// (`z ≤ 0`) or for a non-finite result.
    #[must_use]
    pub fn project(&self, p: [f32; 3]) -> Option<[f32; 2]> {
        if p[2].is_nan() || p[2] <= 0.0 {
            return None;
        }
        let uv = [
            self.fx * p[0] / p[2] + self.cx,
            self.fy * p[1] / p[2] + self.cy,
        ];
        (uv[0].is_finite() && uv[1].is_finite()).then_some(uv)
    }
}

/// Where a camera is in its parent frame: the optical centre `position` (m), the heading of
/// the optical axis `yaw` (rad, about the parent's z) and its upward tilt `pitch` (rad).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CameraPose {
    /// `[x, y, z]` (m).
    pub position: [f32; 3],
    /// Heading of the optical axis (rad).
    pub yaw: f32,
    /// Upward tilt of the optical axis (rad).
    pub pitch: f32,
}

fn dot(a: [f32; 3], b: [f32; 3]) -> f32 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

impl CameraPose {
    /// The optical frame's axes in the parent frame: (right, down, forward), orthonormal.
    #[must_use]
    pub fn axes(&self) -> ([f32; 3], [f32; 3], [f32; 3]) {
        let (sy, cy) = (sinf(self.yaw), cosf(self.yaw));
        let (sp, cp) = (sinf(self.pitch), cosf(self.pitch));
        let forward = [cy * cp, sy * cp, sp];
        let right = [sy, -cy, 0.0];
        let down = [cy * sp, sy * sp, -cp];
        (right, down, forward)
    }

    /// A point of the parent frame in the optical frame.
    #[must_use]
    pub fn to_optical(&self, p: [f32; 3]) -> [f32; 3] {
        let (r, d, f) = self.axes();
        let q = [
            p[0] - self.position[0],
            p[1] - self.position[1],
            p[2] - self.position[2],
        ];
        [dot(q, r), dot(q, d), dot(q, f)]
    }

    /// The ray through pixel `(u, v)` (fractional, pixel centres at +0.5) of a camera with
    /// intrinsics `k` at this pose, in the parent frame, scaled so its optical-axis component
    /// is 1: the point at z-depth `d` is `position + d · ray`.
    #[must_use]
    pub fn ray(&self, k: &PinholeIntrinsics, u: f32, v: f32) -> [f32; 3] {
        let q = k.unproject(u, v, 1.0);
        let (r, d, f) = self.axes();
        [
            q[0] * r[0] + q[1] * d[0] + q[2] * f[0],
            q[0] * r[1] + q[1] * d[1] + q[2] * f[1],
            q[0] * r[2] + q[1] * d[2] + q[2] * f[2],
        ]
    }

    /// A point of the optical frame in the parent frame.
    #[must_use]
    pub fn to_parent(&self, q: [f32; 3]) -> [f32; 3] {
        let (r, d, f) = self.axes();
        let [x, y, z] = self.position;
        [
            x + q[0] * r[0] + q[1] * d[0] + q[2] * f[0],
            y + q[0] * r[1] + q[1] * d[1] + q[2] * f[1],
            z + q[0] * r[2] + q[1] * d[2] + q[2] * f[2],
        ]
    }
}

#[cfg(test)]
// A test may index and panic: a failing test is supposed to stop.
#[allow(
    clippy::indexing_slicing,
    clippy::panic,
    clippy::unwrap_used,
    clippy::expect_used
)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn camera() -> PinholeIntrinsics {
        PinholeIntrinsics {
            width: 640,
            height: 480,
            fx: 500.0,
            fy: 500.0,
            cx: 320.0,
            cy: 240.0,
        }
    }

    proptest! {
        #[test]
        fn pose_and_pixel_round_trips(
            x in -20.0f32..20.0, y in -20.0f32..20.0, z in 0.0f32..3.0,
            yaw in -4.0f32..4.0, pitch in -1.2f32..1.2,
            u in 0.0f32..640.0, v in 0.0f32..480.0, depth in 0.2f32..10.0,
        ) {
            let pose = CameraPose { position: [x, y, z], yaw, pitch };
            let k = camera();
            let q = k.unproject(u, v, depth);
            let uv = k.project(q).expect("in front");
            prop_assert!((uv[0] - u).abs() < 1e-2 && (uv[1] - v).abs() < 1e-2);
            let p = pose.to_parent(q);
            let back = pose.to_optical(p);
            for i in 0..3 {
                prop_assert!((back[i] - q[i]).abs() < 1e-3, "{back:?} vs {q:?}");
            }
            let (r, d, f) = pose.axes();
            prop_assert!((dot(r, r) - 1.0).abs() < 1e-5 && (dot(d, d) - 1.0).abs() < 1e-5);
            prop_assert!(dot(r, d).abs() < 1e-5 && dot(r, f).abs() < 1e-5 && dot(d, f).abs() < 1e-5);
            // The pixel's ray reaches, at the depth, the point the pixel unprojects to.
            let ray = pose.ray(&k, u, v);
            for i in 0..3 {
                let on_ray = pose.position[i] + depth * ray[i];
                prop_assert!((on_ray - p[i]).abs() < 1e-3, "{ray:?} at {depth}: {p:?}");
            }
        }
    }

    #[test]
    fn a_level_camera_looks_along_its_yaw_with_right_to_the_right() {
        let pose = CameraPose {
            position: [0.0, 0.0, 1.0],
            yaw: 0.0,
            pitch: 0.0,
        };
        let (r, d, f) = pose.axes();
        assert_eq!(f, [1.0, 0.0, 0.0]);
        assert_eq!(r, [0.0, -1.0, 0.0]);
        assert_eq!(d, [0.0, 0.0, -1.0]);
        assert!(camera().project([0.0, 0.0, -1.0]).is_none());
        assert!(camera().is_valid());
        assert!(
            !PinholeIntrinsics {
                fx: f32::NAN,
                ..camera()
            }
            .is_valid()
        );
        assert!(
            !PinholeIntrinsics {
                width: 0,
                ..camera()
            }
            .is_valid()
        );
    }
}
