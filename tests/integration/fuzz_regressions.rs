//! Replays every fuzz finding and every fuzz seed through the entry its fuzz target calls
//! (`unicorrn_tests::fuzz_entry`, the same functions): `tests/fuzz-regressions/<target>/*`
//! and `fuzz/seeds/<target>/*`. Each must return, never panic. A crash found by
//! `fuzz/run-all` is promoted by dropping its input into `tests/fuzz-regressions/<target>/`
//! (and fixing the parser); this test then keeps it fixed. (The memory half of the fuzz
//! property, libFuzzer's limits, is not re-checked here.)
#![allow(clippy::unwrap_used, reason = "test helpers: a panic is a failed test")]

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};

use unicorrn_tests::fuzz_entry::{self, ENTRIES, RequestOutcome};

fn inputs(target: &str) -> Vec<PathBuf> {
    let root = unicorrn_tests::repo_root();
    let mut files = Vec::new();
    for dir in [
        root.join("tests/fuzz-regressions").join(target),
        root.join("fuzz/seeds").join(target),
    ] {
        let Ok(entries) = std::fs::read_dir(&dir) else {
            continue;
        };
        for entry in entries {
            let path = entry.unwrap().path();
            if path.is_file() {
                files.push(path);
            }
        }
    }
    files.sort();
    files
}

/// Runs `entry` on every input of `target`; fails naming every input that panicked.
fn replay(target: &str, entry: impl Fn(&Path, &[u8])) {
    let files = inputs(target);
    assert!(
        !files.is_empty(),
        "no seeds for fuzz target {target} (fuzz/make-seeds writes them)"
    );
    let panicked: Vec<String> = files
        .iter()
        .filter(|path| {
            let bytes = std::fs::read(path).unwrap();
            catch_unwind(AssertUnwindSafe(|| entry(path, &bytes))).is_err()
        })
        .map(|path| path.display().to_string())
        .collect();
    assert!(
        panicked.is_empty(),
        "{target}: {} of {} inputs panicked: {panicked:#?}",
        panicked.len(),
        files.len()
    );
}

#[test]
fn only_known_targets_have_regressions() {
    let dir = unicorrn_tests::repo_root().join("tests/fuzz-regressions");
    let Ok(entries) = std::fs::read_dir(&dir) else {
        return;
    };
    for entry in entries {
        let entry = entry.unwrap();
        let name = entry.file_name().to_string_lossy().into_owned();
        if entry.path().is_dir() {
            assert!(
                ENTRIES.iter().any(|(target, _)| *target == name),
                "tests/fuzz-regressions/{name}/: no fuzz entry of that name (known: {:?})",
                ENTRIES.iter().map(|(target, _)| target).collect::<Vec<_>>()
            );
        }
    }
}

/// Every byte-input target's seeds and findings, through its entry.
#[test]
fn every_target_replays() {
    for (target, entry) in ENTRIES {
        replay(target, |_, bytes| entry(bytes));
    }
}

/// The `valid-*` protocol seeds are requests the server must accept, aligned as iceoryx2
/// hands them over.
#[test]
fn valid_protocol_seeds_validate() {
    replay("protocol", |path, bytes| {
        let name = path.file_name().unwrap().to_string_lossy();
        if name.starts_with("valid-") && bytes.first().is_some_and(|control| control & 1 == 0) {
            assert_eq!(
                fuzz_entry::protocol(bytes),
                RequestOutcome::Valid {
                    misaligned: false,
                    values_ok: true
                },
                "{name}"
            );
        }
    });
}
