//! NumPy `.npy`: the `(N, 3)` cloud reader `glass_data::formats::npy::parse_npy_points` and the
//! `(H, W)` pseudo-depth reader `glass_data::gt::normal_labels::parse_pseudo_depth_npy`.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = glass_data::formats::npy::parse_npy_points(data);
    let _ = glass_data::gt::normal_labels::parse_pseudo_depth_npy(data);
});
