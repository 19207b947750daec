//! 16-bit depth PNGs: `glass_data::io::parse_depth_png`, the decoding `read_depth_png` does.
#![no_main]

use glass_geometry::DepthDecoding;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let _ = glass_data::io::parse_depth_png(data, DepthDecoding::default(), None);
});
