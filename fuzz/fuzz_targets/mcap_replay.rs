//! Fuzz target `mcap_replay`: the body, and what it asserts, is
//! `contextslam_tests::fuzz_bodies::mcap_replay` (shared with the corpus replay test).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| contextslam_tests::fuzz_bodies::mcap_replay(data));
