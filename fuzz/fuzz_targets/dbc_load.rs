//! `dbc::Database::parse` on arbitrary text: an error or a database, never a panic; signals of an
//! accepted database decode an all-zero and an all-ones payload without panicking.
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    let Ok(db) = dbc::Database::parse(text) else {
        return;
    };
    for m in db.messages() {
        for fill in [0x00u8, 0xFF] {
            let payload = vec![fill; m.size()];
            let _ = m.check(&payload);
            for s in m.signals() {
                let _ = s.decode(&payload);
            }
        }
    }
});
