//! Fuzz target: arbitrary bytes as a transfer-function JSON file (voxray_io::harness::transfer_json).
#![no_main]

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    voxray_io::harness::transfer_json(data);
});
