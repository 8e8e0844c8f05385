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
