//! Fuzz target: `hazardd::fuzzing::thermal_frame`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| hazardd::fuzzing::thermal_frame(data));
