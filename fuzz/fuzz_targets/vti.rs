//! Fuzz target: arbitrary bytes as a vti file (voxray_io::harness::vti).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    voxray_io::harness::vti(data);
});
