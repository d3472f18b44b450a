//! Fuzz target: `hazardd::fuzzing::mpr_stream`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| hazardd::fuzzing::mpr_stream(data));
