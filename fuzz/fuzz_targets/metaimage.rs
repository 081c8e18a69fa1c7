//! Fuzz target: arbitrary bytes as a metaimage file (voxray_io::harness::metaimage).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    voxray_io::harness::metaimage(data);
});
