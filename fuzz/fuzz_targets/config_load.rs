//! `estimatord::Config::from_toml_str` on arbitrary text: an error or a config, never a panic.
#![no_main]

use std::path::Path;

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    // The path only anchors relative paths (gains, dbc); nothing is read from it.
    if let Ok(config) = estimatord::Config::from_toml_str(text, Path::new("/fuzz/estimatord.toml"))
    {
        // Debug-formatting an accepted config must not panic either.
        let _ = format!("{config:?}");
    }
});
