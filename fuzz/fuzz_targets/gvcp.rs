//! Fuzz target: `hazardd::fuzzing::gvcp`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| hazardd::fuzzing::gvcp(data));
