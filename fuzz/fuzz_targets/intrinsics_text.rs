//! Intrinsics text (3x3 matrix or `fx fy cx cy`): `glass_geometry::camera::Intrinsics::parse`,
//! what `Intrinsics::read` runs on the file's text.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let _ = glass_geometry::camera::Intrinsics::parse(text);
});
