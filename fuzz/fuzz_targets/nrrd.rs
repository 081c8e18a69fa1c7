//! Fuzz target: arbitrary bytes as a nrrd file (voxray_io::harness::nrrd).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    voxray_io::harness::nrrd(data);
});
