//! Proves at build time that `contextslam-core`, `contextslam-hal` and all their dependencies are `no_std`: this
//! crate is `#![no_std]`, defines the panic handler, and exposes a function that uses the core.
#![no_std]
#![forbid(unsafe_code)]

use contextslam_core::geometry::{Pose2, wrap_angle};

/// A stopped base command, from the HAL, so the HAL is compiled in too.
pub fn stop_is_valid() -> bool {
    contextslam_hal::VelocityCommand::STOP.is_valid()
}

/// Uses the core so that it is compiled into the library.
pub fn compose_and_wrap(a: f32, b: f32) -> f32 {
    let p = Pose2::new(a, b, a).compose(&Pose2::new(b, a, b));
    wrap_angle(p.theta)
}

#[panic_handler]
fn panic(_info: &core::panic::PanicInfo) -> ! {
    loop {}
}
