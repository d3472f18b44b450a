//! Fuzz target: `hazardd::fuzzing::gvsp`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| hazardd::fuzzing::gvsp(data));
