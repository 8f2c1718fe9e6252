//! The differential-drive base: odometry in, velocity out.

use contextslam_core::geometry::Pose2;
use contextslam_core::time::Timestamp;

/// The base's dead-reckoned pose at a time, in its own odometry frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OdometrySample {
    /// Measurement time.
    pub stamp: Timestamp,
    /// Pose in the odometry frame (m, rad).
    pub pose: Pose2,
}

/// A velocity command for a differential base.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct VelocityCommand {
    /// Forward speed (m/s).
    pub linear_mps: f32,
    /// Turn rate, counter-clockwise positive (rad/s).
    pub angular_rps: f32,
}

impl VelocityCommand {
    /// Standing still.
    pub const STOP: VelocityCommand = VelocityCommand {
        linear_mps: 0.0,
        angular_rps: 0.0,
    };

    /// True when both speeds are finite.
    #[must_use]
    pub fn is_valid(&self) -> bool {
        self.linear_mps.is_finite() && self.angular_rps.is_finite()
    }
}

/// A differential-drive base.
pub trait DifferentialBase {
    /// The device's error.
    type Error: core::fmt::Debug;

    /// The newest odometry since the previous call, or `None`.
    fn poll_odometry(&mut self) -> Result<Option<OdometrySample>, Self::Error>;

    /// Commands a velocity, held until the next command (a real base times out on its own if
    /// commands stop; the mission's command gate stops it first).
    fn send_velocity(&mut self, command: VelocityCommand) -> Result<(), Self::Error>;
}
