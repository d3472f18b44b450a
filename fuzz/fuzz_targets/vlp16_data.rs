//! Fuzz target: `hazardd::fuzzing::vlp16_data`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| hazardd::fuzzing::vlp16_data(data));
