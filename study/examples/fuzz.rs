//! Seeded fuzzing of the four input parsers (C3D trial, study spec, marker-set file,
//! MJCF model): `COUNT` mutated inputs per target from the bundled files, each run
//! under `catch_unwind`, with per-target figures. The mutator and the targets are
//! `tests/fuzz_support/mod.rs` (shared with the test suite's `tests/fuzz.rs`).
//!
//! ```sh
//! cargo run --release -p i2s-study --example fuzz -- [--count N] [--seed S] \
//!     [--targets c3d,study,marker_set,mjcf] [--slow-ms MS] [--hang-s S] [--alloc-mb MB]
//! # one input again, without catch_unwind (a panic's backtrace), written to FILE:
//! cargo run --release -p i2s-study --example fuzz -- --seed S --repro TARGET:ITERATION [--dump FILE]
//! ```
//! Exits with status 1 when any target had a finding (panic, slow input, huge
//! allocation); a hang ends the process with status 3, naming the input.

#[path = "../tests/fuzz_support/mod.rs"]
mod fuzz_support;

use fuzz_support::{input_for, run_target, summary, targets, Config, CountingAlloc};

#[global_allocator]
static ALLOC: CountingAlloc = CountingAlloc;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut cfg = Config::default();
    let mut only: Option<Vec<String>> = None;
    let mut repro: Option<(String, u64)> = None;
    let mut dump: Option<String> = None;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut value = || args.next().ok_or_else(|| format!("{a} needs a value"));
        match a.as_str() {
            "--count" => cfg.count = value()?.replace('_', "").parse()?,
            "--seed" => cfg.seed = value()?.parse()?,
            "--slow-ms" => cfg.slow_ms = value()?.parse()?,
            "--hang-s" => cfg.hang_s = value()?.parse()?,
            "--alloc-mb" => cfg.alloc_limit = value()?.parse::<usize>()? << 20,
            "--targets" => only = Some(value()?.split(',').map(str::to_string).collect()),
            "--repro" => {
                let v = value()?;
                let (t, i) = v.split_once(':').ok_or("--repro takes TARGET:ITERATION")?;
                repro = Some((t.to_string(), i.parse()?));
            }
            "--dump" => dump = Some(value()?),
            "--quiet" => cfg.verbose = false,
            "--trace" => cfg.trace = true,
            "-h" | "--help" => {
                println!(
                    "fuzz [--count N] [--seed S] [--targets {}] [--slow-ms MS] [--hang-s S] \
                     [--alloc-mb MB] [--quiet] [--trace] | --repro TARGET:ITERATION [--dump FILE]",
                    fuzz_support::TARGET_NAMES.join(",")
                );
                return Ok(());
            }
            other => return Err(format!("unknown argument {other:?} (--help)").into()),
        }
    }
    let (shared, all) = targets();

    if let Some((name, iteration)) = repro {
        let t = all
            .iter()
            .find(|t| t.name == name)
            .ok_or_else(|| format!("no target {name:?}"))?;
        let input = input_for(t, cfg.seed, iteration);
        println!(
            "{name} seed {} iteration {iteration}: {} bytes, from corpus file {}",
            cfg.seed,
            input.bytes.len(),
            input.base
        );
        if let Some(path) = dump {
            std::fs::write(&path, &input.bytes)?;
            println!("written to {path}");
        }
        // no catch_unwind: a panic shows its message and (RUST_BACKTRACE=1) backtrace
        let t0 = std::time::Instant::now();
        let r = (t.run)(&shared, &input);
        println!("{:?} after {:.3} s", r, t0.elapsed().as_secs_f64());
        return Ok(());
    }

    println!(
        "fuzz: seed {}, {} inputs per target, slow > {} ms, hang > {} s, alloc > {} MiB",
        cfg.seed,
        cfg.count,
        cfg.slow_ms,
        cfg.hang_s,
        cfg.alloc_limit >> 20
    );
    let mut findings = 0;
    for t in &all {
        if only
            .as_ref()
            .is_some_and(|o| !o.iter().any(|n| n == t.name))
        {
            continue;
        }
        println!("{}: {} corpus files", t.name, t.corpus.len());
        let st = run_target(t, &shared, &cfg);
        println!("{}", summary(&st));
        for e in &st.unnamed_examples {
            println!("    error without the file name: {e}");
        }
        for f in st.findings.iter().take(20) {
            println!("    {f}");
        }
        findings += st.findings.len();
    }
    if findings > 0 {
        println!("{findings} finding(s)");
        std::process::exit(1);
    }
    Ok(())
}
