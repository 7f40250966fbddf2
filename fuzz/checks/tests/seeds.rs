//! Replays every committed fuzz seed (`fuzz/seeds/TARGET/*`) through its check on stable, so
//! the inputs the fuzzer found — and the hand-written starting corpus — stay fixed.

use std::path::Path;

#[test]
fn every_committed_seed_passes_its_check() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../seeds");
    let mut total = 0;
    for (name, check) in loci_fuzz_checks::TARGETS {
        let dir = root.join(name);
        let mut files: Vec<_> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
            .map(|e| e.unwrap_or_else(|e| panic!("{e}")).path())
            .collect();
        files.sort();
        assert!(!files.is_empty(), "{} has no seeds", dir.display());
        for f in &files {
            let data = std::fs::read(f).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
            check(&data);
        }
        total += files.len();
    }
    assert!(total >= loci_fuzz_checks::TARGETS.len());
}
