//! Fuzz target: arbitrary bytes as a nifti file (voxray_io::harness::nifti).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    voxray_io::harness::nifti(data);
});
