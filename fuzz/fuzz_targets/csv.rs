//! The correspondence CSV of `unicorrn solve` on arbitrary text: `parse_csv_rows` with the
//! column count of each estimator (essential 4, pnp 5, rigid 6). Accepted rows have exactly
//! that many values, all finite.
#![no_main]

use libfuzzer_sys::fuzz_target;
use unicorrn_model::parse_csv_rows;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    for cols in [4, 5, 6] {
        if let Ok(rows) = parse_csv_rows(&text, cols) {
            assert!(!rows.is_empty());
            assert!(
                rows.iter()
                    .all(|r| r.len() == cols && r.iter().all(|v| v.is_finite()))
            );
        }
    }
});
