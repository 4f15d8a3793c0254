//! `canbus::candump::parse_line` on arbitrary bytes: never panics, and every line it accepts
//! formats back to a line that parses to the same record and formats to the same bytes.
#![no_main]

use canbus::candump::{format_line, parse_line};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|line: &[u8]| {
    let Ok(record) = parse_line(line) else {
        return;
    };
    let mut formatted = Vec::new();
    format_line(
        &mut formatted,
        record.timestamp,
        record.interface,
        &record.frame,
    );
    let again = parse_line(&formatted).unwrap_or_else(|e| {
        panic!(
            "re-formatted line does not parse ({e}): {:?}",
            String::from_utf8_lossy(&formatted)
        )
    });
    assert_eq!(again, record, "round trip changed the record");
    let mut twice = Vec::new();
    again.format_into(&mut twice);
    assert_eq!(twice, formatted, "formatting is not stable");
});
