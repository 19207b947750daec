//! XYZ text clouds: `glass_data::formats::xyz::parse_xyz`, what `read_xyz` runs on the text.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let _ = glass_data::formats::xyz::parse_xyz(text);
});
