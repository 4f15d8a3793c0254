//! Helpers shared by the integration tests.
#![allow(dead_code)]

/// Parses a `cansend`-style frame, `"1A0#0102030405060708"`, into (id, data).
pub fn cansend(frame: &str) -> (u32, Vec<u8>) {
    let (id, data) = frame.split_once('#').expect("cansend frame needs '#'");
    let id = u32::from_str_radix(id, 16).expect("hex id");
    assert!(data.len() % 2 == 0, "odd number of hex digits in {frame}");
    let bytes = (0..data.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&data[i..i + 2], 16).expect("hex byte"))
        .collect();
    (id, bytes)
}

/// Formats (id, data) back as a `cansend` string.
pub fn to_cansend(id: u32, data: &[u8]) -> String {
    let hex: String = data.iter().map(|b| format!("{b:02X}")).collect();
    format!("{id:03X}#{hex}")
}

/// vehicle.dbc, parsed once per test binary.
pub fn builtin() -> &'static dbc::Database {
    static DB: std::sync::OnceLock<dbc::Database> = std::sync::OnceLock::new();
    DB.get_or_init(|| dbc::Database::builtin().expect("vehicle.dbc parses"))
}
