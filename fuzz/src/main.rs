//! `fuzz <target>`: one afl.rs harness for every parser; the target names
//! are those of `homogenizer::fuzz_targets::TARGETS`.

fn main() {
    let name = std::env::args().nth(1).unwrap_or_default();
    let Some(&(_, target)) = homogenizer::fuzz_targets::TARGETS.iter().find(|(n, _)| *n == name) else {
        let names: Vec<&str> = homogenizer::fuzz_targets::TARGETS.iter().map(|(n, _)| *n).collect();
        eprintln!("usage: fuzz <target>, one of {names:?}");
        std::process::exit(2);
    };
    afl::fuzz!(|data: &[u8]| {
        target(data);
    });
}
