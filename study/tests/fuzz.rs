//! The parsers never panic: a fixed-seed corpus of mutated inputs per target (the
//! bundled C3Ds, study files, marker sets and MyoLeg MJCF), each run under
//! `catch_unwind` and refused with an error or accepted. The long run with figures is
//! `examples/fuzz.rs`; both share `fuzz_support`. Deterministic: inputs depend only on
//! the seed and their index; what is asserted (panics, allocation peaks) does not
//! depend on timing — slow inputs are printed, not failed (the machine may be busy).

mod fuzz_support;

use fuzz_support::{run_target, summary, targets, Config, CountingAlloc, FindingKind};

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

const SEED: u64 = 20_240_601;

fn fuzz(name: &str, count: u64) {
    let (shared, all) = targets();
    let t = all.iter().find(|t| t.name == name).expect("target");
    let cfg = Config {
        seed: SEED,
        count,
        slow_ms: 5_000,
        hang_s: 120,
        alloc_limit: 512 << 20,
        verbose: true,
        trace: false,
    };
    let st = run_target(t, &shared, &cfg);
    println!("{}", summary(&st));
    // the unmutated seeds are real files: they must be accepted
    assert!(st.ok >= 1, "{name}: no input was accepted");
    let failures: Vec<String> = st
        .findings
        .iter()
        .filter(|f| !matches!(f.kind, FindingKind::Slow(_)))
        .map(|f| f.to_string())
        .collect();
    assert!(failures.is_empty(), "{name}:\n{}", failures.join("\n"));
}

#[test]
fn c3d_reader_never_panics() {
    fuzz("c3d", 3_000);
}

#[test]
fn study_parser_never_panics() {
    fuzz("study", 3_000);
}

#[test]
fn marker_set_parser_never_panics() {
    fuzz("marker_set", 3_000);
}

#[test]
fn mjcf_parser_never_panics() {
    fuzz("mjcf", 2_000);
}

#[test]
fn unmutated_seeds_are_accepted() {
    let (shared, all) = targets();
    for t in &all {
        for i in 0..t.corpus.len() as u64 {
            let input = fuzz_support::input_for(t, SEED, i);
            let (r, _, _) = fuzz_support::run_one(t, &shared, &input);
            let r = r.unwrap_or_else(|p| panic!("{} seed file {i} panicked: {p}", t.name));
            // C3D samples may be refused (no plates, unsupported plate types): the
            // product's own suite judges them; the other seeds are the product's files.
            if t.name != "c3d" {
                r.unwrap_or_else(|e| panic!("{} seed file {i} refused: {e}", t.name));
            }
        }
    }
}
