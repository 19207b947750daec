//! Pose text: the 7-Scenes 4x4 matrix (`glass_geometry::Se3::parse_matrix_text`) and each line of
//! an RGB-D Scenes v2 `.pose` file (`glass_data::rgbdv2::parse_pose_line`), as the file readers
//! run them on the text.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    // The readers take the file with `read_to_string`: only UTF-8 reaches the parsers.
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let _ = glass_geometry::Se3::parse_matrix_text(text);
    for line in text.lines().filter(|l| !l.trim().is_empty()) {
        let _ = glass_data::rgbdv2::parse_pose_line(line);
    }
});
