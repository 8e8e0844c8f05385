//! The parsers' entry points for coverage-guided fuzzing (`fuzz/`, afl.rs on
//! the stable toolchain) and for replaying its corpus in `cargo test`
//! (`tests/fuzz_corpus.rs`). Each takes arbitrary bytes and must return
//! whether it accepted them: a refusal is fine, a panic, a hang or an
//! allocation out of proportion to the input is a bug. Where a parser has
//! a writer, what it read must survive a write and a second read.

use crate::formats::msh::{self, MshVersion};
use crate::formats::{FormatError, ImportedMesh, bou, tetgen, veg};
use crate::job::{Limits, load_job_within};

/// A target's name (the corpus folder `fuzz/corpus/<name>`) and function.
pub type Target = (&'static str, fn(&[u8]) -> bool);

pub const TARGETS: &[Target] = &[
    ("job", job),
    ("veg", veg_with_includes),
    ("bou", bou),
    ("msh", msh),
    ("tetgen", tetgen),
    #[cfg(feature = "service")]
    ("query", query),
];

/// Splits the input at NUL bytes: the files of one input (a .veg and its
/// includes, a .node and its .ele).
fn parts(data: &[u8]) -> Vec<String> {
    data.split(|&b| b == 0)
        .map(|p| String::from_utf8_lossy(p).into_owned())
        .collect()
}

/// Small bounds, so that a valid job's validation stays fast.
const LIMITS: Limits = Limits {
    max_elements: 20_000,
    max_result_bytes: 100_000_000,
    max_memory_bytes: 1 << 30,
};

/// The job JSON through the server's intake (parse, import, bounds, validation).
pub fn job(data: &[u8]) -> bool {
    std::str::from_utf8(data).is_ok_and(|text| load_job_within(text, &LIMITS).is_ok())
}

/// A mesh read back from its own writer's output must be the same mesh.
fn round_trip(what: &str, first: &ImportedMesh, again: Result<ImportedMesh, FormatError>) {
    let again = again.unwrap_or_else(|e| panic!("{what}: the writer's output does not read back: {e}"));
    assert_eq!(first.tets, again.tets, "{what}: tets changed in a round trip");
    assert_eq!(first.vertices.len(), again.vertices.len(), "{what}: vertices changed");
}

/// A `.veg` (the first part) whose `*INCLUDE`s name the other parts `1`, `2`, ...
pub fn veg_with_includes(data: &[u8]) -> bool {
    let parts = parts(data);
    let includes = |name: &str| -> Result<(String, String), String> {
        name.parse::<usize>()
            .ok()
            .and_then(|k| parts.get(k).filter(|_| k > 0))
            .map(|text| (name.to_string(), text.clone()))
            .ok_or_else(|| format!("no file {name:?}"))
    };
    let Ok(m) = veg::read("f.veg", &parts[0], &includes) else {
        return false;
    };
    round_trip(
        "veg",
        &m,
        veg::read("w.veg", &veg::write(&m), &|n: &str| Err(n.to_string())),
    );
    true
}

/// A `.bou`, the first byte giving the vertex count it is checked against.
pub fn bou(data: &[u8]) -> bool {
    let Some((&n, rest)) = data.split_first() else {
        return false;
    };
    let text = String::from_utf8_lossy(rest);
    let limit = (n != 0).then_some(n as usize);
    let Ok(v) = bou::read("f.bou", &text, limit) else {
        return false;
    };
    assert_eq!(
        bou::read("w.bou", &bou::write(&v), limit).ok(),
        Some(v),
        "bou round trip"
    );
    true
}

/// A `.msh` of either version; what it read is written in both.
pub fn msh(data: &[u8]) -> bool {
    let text = String::from_utf8_lossy(data);
    let Ok(m) = msh::read("f.msh", &text) else { return false };
    for version in [MshVersion::V22, MshVersion::V41] {
        round_trip("msh", &m, msh::read("w.msh", &msh::write(&m, version)));
    }
    true
}

/// A `.node` and an `.ele` (parts 0 and 1).
pub fn tetgen(data: &[u8]) -> bool {
    let parts = parts(data);
    let ele = parts.get(1).map_or("", String::as_str);
    let Ok(m) = tetgen::read("f.node", &parts[0], "f.ele", ele) else {
        return false;
    };
    let (node, ele) = tetgen::write(&m);
    round_trip("tetgen", &m, tetgen::read("w.node", &node, "w.ele", &ele));
    true
}

/// The query string of `GET /v1/jobs`, decoded as the server does.
#[cfg(feature = "service")]
pub fn query(data: &[u8]) -> bool {
    let Ok(text) = std::str::from_utf8(data) else {
        return false;
    };
    let Ok(uri) = format!("/v1/jobs?{text}").parse::<axum::http::Uri>() else {
        return false;
    };
    axum::extract::Query::<std::collections::HashMap<String, String>>::try_from_uri(&uri)
        .is_ok_and(|axum::extract::Query(params)| crate::service::http::jobs::list_params(&params).is_ok())
}
