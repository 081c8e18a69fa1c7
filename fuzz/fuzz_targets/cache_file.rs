//! Fuzz target: arbitrary bytes as an encoding-cache file (voxray_io::harness::cache_file).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    voxray_io::harness::cache_file(data);
});
