//! 2D3D-MATR benchmark metadata: the pickle reader `glass_data::formats::pickle::from_bytes`,
//! then its interpretation as the pair list (`glass_data::matr::pairs_from_value`), which is
//! `read_metadata` on the file's bytes.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(value) = glass_data::formats::pickle::from_bytes(data) {
        let _ = glass_data::matr::pairs_from_value(&value);
    }
});
