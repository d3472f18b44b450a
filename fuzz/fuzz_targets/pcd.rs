//! Fuzz target: `hazardd::fuzzing::pcd`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| hazardd::fuzzing::pcd(data));
