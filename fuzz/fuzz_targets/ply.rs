//! PLY point clouds (ASCII, binary little and big endian): `glass_data::formats::ply::parse_ply`,
//! what `read_ply` (and `read_cloud` for `.ply`) runs on the file's bytes.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = glass_data::formats::ply::parse_ply(data);
});
