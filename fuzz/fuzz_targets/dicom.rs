//! Fuzz target: arbitrary bytes as a DICOM series' one slice (voxray_io::harness::dicom).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    voxray_io::harness::dicom(data);
});
