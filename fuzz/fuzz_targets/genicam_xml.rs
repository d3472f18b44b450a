//! Fuzz target: `hazardd::fuzzing::genicam_xml`.
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| hazardd::fuzzing::genicam_xml(data));
