//! Every file of the fuzzers' corpora (`fuzz/corpus/<target>/`, what `tools/fuzz` found and
//! kept) and of their fixed findings (`fuzz/regressions/<target>/`: each once crashed, hung or
//! ran out of memory, and became a fixed bug) through its target, on stable Rust: a found
//! bug stays fixed without a nightly toolchain. A panic, or an input that takes over 20 s,
//! fails the test and names the file.

use std::path::Path;

/// Runs `target` on `input` on a worker: `Err` if it panicked or did not finish in 20 s.
fn guarded(target: leafhil_fuzz::Target, input: Vec<u8>) -> Result<(), String> {
    leafhil_fuzz::guarded(move || target(&input))
}

fn files(dir: &Path) -> Vec<std::path::PathBuf> {
    let mut v: Vec<_> = std::fs::read_dir(dir)
        .map(|d| d.filter_map(|e| e.ok().map(|e| e.path())).collect())
        .unwrap_or_default();
    v.retain(|p| p.is_file());
    v.sort();
    v
}

#[test]
fn every_corpus_and_regression_file_replays_through_its_target() {
    let mut failures = Vec::new();
    let mut counts = Vec::new();
    for (name, target) in leafhil_fuzz::TARGETS {
        let corpus = files(&Path::new("fuzz/corpus").join(name));
        let fixed = files(&Path::new("fuzz/regressions").join(name));
        assert!(
            !corpus.is_empty(),
            "fuzz/corpus/{name} is empty: every target keeps its seeds and finds"
        );
        for p in corpus.iter().chain(&fixed) {
            if let Err(e) = guarded(target, std::fs::read(p).unwrap()) {
                failures.push(format!("{}: {e}", p.display()));
            }
        }
        counts.push(format!("{name} {}+{}", corpus.len(), fixed.len()));
    }
    eprintln!("fuzz corpora replayed: {}", counts.join(", "));
    assert!(failures.is_empty(), "{}", failures.join("\n"));
}

#[test]
fn every_target_has_its_cargo_fuzz_binary() {
    let manifest = std::fs::read_to_string("fuzz/Cargo.toml").unwrap();
    for (name, _) in leafhil_fuzz::TARGETS {
        assert!(
            manifest.contains(&format!("name = \"{name}\""))
                && Path::new(&format!("fuzz/fuzz_targets/{name}.rs")).exists(),
            "{name}: no fuzz/fuzz_targets/{name}.rs in fuzz/Cargo.toml"
        );
    }
}
