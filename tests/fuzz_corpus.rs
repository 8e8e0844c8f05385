//! Replays the committed fuzz corpus (`fuzz/corpus/<target>/*`: hand-written
//! seeds, and the inputs the long afl.rs runs kept for new coverage, named
//! `id:...`) through every parser's fuzz entry point: each must return,
//! never panic. Fast: the corpus is small; CI runs it in `cargo test --release`.

use std::path::Path;

use homogenizer::fuzz_targets::TARGETS;

#[test]
fn every_corpus_input_parses_or_fails_cleanly() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus");
    for (name, target) in TARGETS {
        let dir = root.join(name);
        let mut inputs: Vec<_> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .map(|e| e.unwrap().path())
            .collect();
        inputs.sort();
        assert!(!inputs.is_empty(), "no corpus for {name}");
        let mut accepted = 0;
        for input in &inputs {
            let data = std::fs::read(input).unwrap();
            let ok = std::panic::catch_unwind(|| target(&data))
                .unwrap_or_else(|_| panic!("{name}: {} panicked", input.display()));
            accepted += ok as usize;
            // a hand-written seed is a valid input (so that fuzzing starts
            // from the parser's deep paths), unless named `bad-...`
            let file = input.file_name().unwrap().to_string_lossy().into_owned();
            let seed = !file.starts_with("id") && !file.starts_with("bad-");
            assert!(ok || !seed, "{name}: the seed {} is refused", input.display());
        }
        eprintln!("{name}: {} inputs, {accepted} accepted", inputs.len());
    }
}

/// Bytes and tokens that reach the parsers' edge cases: counts, signs,
/// exponents, separators, section and include keywords, JSON structure.
const TOKENS: &[&[u8]] = &[
    b"0",
    b"-1",
    b"18446744073709551616",
    b"99999999999",
    b"1e308",
    b"-0",
    b"nan",
    b"inf",
    b"\n",
    b" ",
    b",",
    b"\0",
    b"\"",
    b"{",
    b"}",
    b"[",
    b"]",
    b"*INCLUDE 1\n",
    b"*VERTICES\n",
    b"*ELEMENTS\nTET\n",
    b"$EndNodes\n",
    b"$Nodes\n",
    b"$Elements\n",
    b"&status=",
    b"%ff",
];

/// One random edit: a bit flip, a byte or token written or inserted, a run
/// deleted or repeated, or a piece of another input of the same target.
fn mutate(rng: &mut homogenizer::rng::Rng, data: &mut Vec<u8>, others: &[Vec<u8>]) {
    let mut pick = |n: usize| (rng.next_u64() % n.max(1) as u64) as usize;
    let at = pick(data.len() + 1);
    match pick(6) {
        0 if !data.is_empty() => {
            let i = at.min(data.len() - 1);
            data[i] ^= 1 << pick(8);
        }
        1 => {
            let token = TOKENS[pick(TOKENS.len())];
            data.splice(at..at, token.iter().copied());
        }
        2 if !data.is_empty() => {
            let end = (at + 1 + pick(16)).min(data.len());
            data.drain(at.min(end)..end);
        }
        3 if !data.is_empty() => {
            let start = at.min(data.len() - 1);
            let end = (start + 1 + pick(64)).min(data.len());
            let run: Vec<u8> = data[start..end].to_vec();
            data.splice(start..start, run);
        }
        4 if !others.is_empty() => {
            let other = &others[pick(others.len())];
            let from = pick(other.len());
            let end = (from + 1 + pick(256)).min(other.len());
            data.splice(at..at, other[from..end].iter().copied());
        }
        _ => {
            let i = at.min(data.len());
            let token = TOKENS[pick(TOKENS.len())];
            let end = (i + token.len()).min(data.len());
            data.splice(i..end, token.iter().copied());
        }
    }
}

/// A stable-toolchain mutation run over the corpus (not coverage-guided:
/// afl.rs in `fuzz/` is that): each seed gets 1 to 8 stacked random edits,
/// `HOMOGENIZER_FUZZ_ITERATIONS` inputs per target (default 400, what CI
/// runs), from a fixed seed (`HOMOGENIZER_FUZZ_SEED`). Every input must
/// return; one that panics is written next to the test's temporary files
/// and named in the failure.
#[test]
fn mutated_corpus_inputs_parse_or_fail_cleanly() {
    let iterations: usize = std::env::var("HOMOGENIZER_FUZZ_ITERATIONS")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(400);
    let seed: u64 = std::env::var("HOMOGENIZER_FUZZ_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(14);
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz/corpus");
    let mut rng = homogenizer::rng::Rng::new(seed);
    for (name, target) in TARGETS {
        let mut seeds: Vec<Vec<u8>> = std::fs::read_dir(root.join(name))
            .unwrap()
            .map(|e| std::fs::read(e.unwrap().path()).unwrap())
            .collect();
        seeds.sort();
        let (mut accepted, mut slowest) = (0, std::time::Duration::ZERO);
        for k in 0..iterations {
            let mut data = seeds[k % seeds.len()].clone();
            for _ in 0..1 + rng.next_u64() % 8 {
                mutate(&mut rng, &mut data, &seeds);
            }
            let started = std::time::Instant::now();
            let outcome = std::panic::catch_unwind(|| target(&data));
            slowest = slowest.max(started.elapsed());
            match outcome {
                Ok(ok) => accepted += ok as usize,
                Err(_) => {
                    let file = std::env::temp_dir().join(format!("homogenizer-fuzz-{name}-{seed}-{k}"));
                    std::fs::write(&file, &data).unwrap();
                    panic!("{name}: input {k} of seed {seed} panicked; saved as {}", file.display());
                }
            }
        }
        eprintln!("{name}: {iterations} mutated inputs, {accepted} accepted, slowest {slowest:?}");
    }
}
