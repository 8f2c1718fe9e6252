//! The robot's clock.

use contextslam_core::time::Timestamp;

/// A monotonic clock in integer microseconds: the time base of every stamp the devices give.
pub trait Clock {
    /// The current time. Never decreases between calls.
    fn now(&self) -> Timestamp;
}
