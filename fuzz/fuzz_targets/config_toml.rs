//! Network configs: `glass_model::config::MatrConfig::from_toml_str` (TOML, then `validate`), what
//! `--config FILE` and a checkpoint's embedded config go through.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let _ = glass_model::config::MatrConfig::from_toml_str(text);
});
