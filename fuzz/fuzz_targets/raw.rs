//! Fuzz target: arbitrary bytes as a raw volume (its first bytes choose the layout) (voxray_io::harness::raw).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    voxray_io::harness::raw(data);
});
