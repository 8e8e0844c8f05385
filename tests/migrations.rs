//! Released migrations never change (migrations/README.md): sqlx refuses
//! to start on a database migrated by a different text, so an edit breaks
//! every deployed database. The SHA-256 of each released file is pinned
//! here; a new migration gets a higher number than every released one, and
//! its line here when it is released.

use std::path::Path;

use sha2::{Digest, Sha256};

/// (file under migrations/, SHA-256 of its bytes).
const RELEASED: &[(&str, &str)] = &[
    (
        "sqlite/0001_jobs.sql",
        "659cd973dd3dcc57ebf1f4f4f9b4ac6a43a63a2a35fe100749e449eab994f28b",
    ),
    (
        "sqlite/0002_leases.sql",
        "de28d0496addee1cd6654aea9d183a351e0d71c1d0f2149046bd807eed24b578",
    ),
    (
        "postgres/0001_jobs.sql",
        "8c982780893b09496a926f9f571da2f96fbc029414c9a57433fbab80534a5ecc",
    ),
    (
        "postgres/0002_leases.sql",
        "aa80130a8e529473a9d764b8a7861e6c72a610efb1e0ce854097c8d8421b4b36",
    ),
];

fn dir() -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("migrations")
}

fn sha256(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// The leading number of `NNNN_name.sql`.
fn number(file: &str) -> u32 {
    let name = file.rsplit('/').next().unwrap();
    name.split('_')
        .next()
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{file}: not named NNNN_name.sql"))
}

#[test]
fn released_migrations_are_unchanged() {
    let mut changed = Vec::new();
    for (file, expected) in RELEASED {
        let bytes = std::fs::read(dir().join(file)).unwrap_or_else(|e| panic!("released migration {file}: {e}"));
        let got = sha256(&bytes);
        if got != *expected {
            changed.push(format!("{file}: SHA-256 {got}, released as {expected}"));
        }
    }
    assert!(
        changed.is_empty(),
        "released migrations were edited (add a new numbered migration instead):\n{}",
        changed.join("\n")
    );
}

#[test]
fn new_migrations_come_after_every_released_one() {
    for backend in ["sqlite", "postgres"] {
        let last_released = RELEASED
            .iter()
            .filter(|(f, _)| f.starts_with(&format!("{backend}/")))
            .map(|(f, _)| number(f))
            .max()
            .unwrap();
        for entry in std::fs::read_dir(dir().join(backend)).unwrap() {
            let name = entry.unwrap().file_name().to_string_lossy().into_owned();
            let file = format!("{backend}/{name}");
            if RELEASED.iter().any(|(f, _)| *f == file) {
                continue;
            }
            assert!(
                number(&file) > last_released,
                "{file} is not released but numbered at or below the last released migration {last_released:04}"
            );
        }
    }
}

/// The pin catches an edit: one changed byte changes the digest.
#[test]
fn the_checksum_sees_a_one_byte_edit() {
    let bytes = std::fs::read(dir().join(RELEASED[0].0)).unwrap();
    assert_eq!(sha256(&bytes), RELEASED[0].1);
    let mut edited = bytes.clone();
    edited.push(b'\n');
    assert_ne!(sha256(&edited), RELEASED[0].1);
}
