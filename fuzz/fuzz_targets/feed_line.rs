//! Fuzz target: `hazardd::fuzzing::feed_line`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| hazardd::fuzzing::feed_line(data));
