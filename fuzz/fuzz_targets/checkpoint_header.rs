//! Checkpoints: `glass_model::checkpoint::parse_tensor_file_header`, the check of the
//! safetensors header (names, dtypes, shapes, offsets, the embedded `glass.config`) that
//! `read_tensor_file` runs before it makes any tensor.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = glass_model::checkpoint::parse_tensor_file_header(data);
});
