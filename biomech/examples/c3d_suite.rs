//! Reads every non-empty `.c3d` file under a directory (e.g. the c3d.org sample
//! suite) and prints, per file, whether the C3D *structure* was read (frames, points,
//! analog channels) and, separately, whether it is *usable for gait* as a
//! [`Trial`] (force plates not required; plate count or the reason it is refused).
//!
//! ```text
//! cargo run -p i2s-biomech --release --example c3d_suite -- DIR [--notes]
//! ```
//! Output: tab-separated `file, structure, detail, gait, gait detail`; with
//! `--notes`, the deviations from the standard that were tolerated follow each file.
//! `--dump OUT` also writes, per file read, `OUT/<file with / as __>.pts.f64`
//! (x, y, z per point per frame, frame slowest; NaN where invalid) and `.ana.f64`
//! (channel-major analog samples), little-endian f64, for cross-checks against
//! other readers (`tests/c3d_suite/compare_ezc3d.py`).

use std::path::{Path, PathBuf};

use i2s_biomech::trial::c3d::C3dFile;
use i2s_biomech::trial::{Trial, TrialOptions};

fn walk(d: &Path, out: &mut Vec<PathBuf>) {
    let Ok(rd) = std::fs::read_dir(d) else {
        return;
    };
    let mut entries: Vec<PathBuf> = rd.flatten().map(|e| e.path()).collect();
    entries.sort();
    for p in entries {
        if p.is_dir() {
            walk(&p, out);
        } else if p.extension().is_some_and(|x| x.eq_ignore_ascii_case("c3d")) {
            out.push(p);
        }
    }
}

fn write_dump(out: &Path, rel: &str, c: &C3dFile) {
    let key = rel.replace('/', "__");
    let mut pts = Vec::new();
    for f in 0..c.layout.frames {
        for track in &c.points {
            for v in track[f].unwrap_or([f64::NAN; 3]) {
                pts.extend_from_slice(&v.to_le_bytes());
            }
        }
    }
    let ana: Vec<u8> = c
        .analog
        .channels
        .iter()
        .flatten()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    let _ = std::fs::write(out.join(format!("{key}.pts.f64")), pts);
    let _ = std::fs::write(out.join(format!("{key}.ana.f64")), ana);
}

fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

fn main() {
    let mut args = std::env::args().skip(1);
    let Some(dir) = args.next() else {
        eprintln!("usage: c3d_suite DIR [--notes]");
        std::process::exit(2);
    };
    let rest: Vec<String> = args.collect();
    let show_notes = rest.iter().any(|a| a == "--notes");
    let dump = rest
        .iter()
        .position(|a| a == "--dump")
        .and_then(|i| rest.get(i + 1))
        .map(PathBuf::from);
    let mut files = Vec::new();
    walk(Path::new(&dir), &mut files);
    let opts = TrialOptions {
        require_force_plates: false,
        ..Default::default()
    };
    println!("file\tstructure\tdetail\tgait\tgait_detail");
    let (mut n, mut read, mut usable) = (0, 0, 0);
    for f in files {
        let Ok(bytes) = std::fs::read(&f) else {
            println!("{}\trefused\tcannot read the file\t-\t-", f.display());
            continue;
        };
        if bytes.is_empty() {
            continue;
        }
        n += 1;
        let rel = f
            .strip_prefix(&dir)
            .unwrap_or(&f)
            .display()
            .to_string()
            .trim_start_matches('/')
            .to_string();
        let structure = std::panic::catch_unwind(|| C3dFile::read(&bytes));
        let (verdict, detail, notes) = match structure {
            Ok(Ok(c)) => {
                read += 1;
                if let Some(out) = &dump {
                    write_dump(out, &rel, &c);
                }
                (
                    "read",
                    format!(
                        "frames={} points={} analog={}x{} {:?}",
                        c.layout.frames,
                        c.layout.n_points,
                        c.layout.analog_channels,
                        c.layout.analog_samples_per_frame,
                        c.layout.processor
                    ),
                    c.notes,
                )
            }
            Ok(Err(e)) => ("refused", one_line(&e), Vec::new()),
            Err(_) => ("PANIC", String::new(), Vec::new()),
        };
        let gait = std::panic::catch_unwind(|| Trial::from_c3d_bytes(&bytes, &rel, &opts));
        let (g, gd) = match gait {
            Ok(Ok(t)) => {
                usable += 1;
                (
                    "usable",
                    format!(
                        "markers={} outputs={} plates={}",
                        t.markers.len(),
                        t.model_outputs.len(),
                        t.plates.len()
                    ),
                )
            }
            Ok(Err(e)) => ("refused", one_line(&e.to_string())),
            Err(_) => ("PANIC", String::new()),
        };
        println!("{rel}\t{verdict}\t{detail}\t{g}\t{gd}");
        if show_notes {
            for note in notes {
                println!("#\t{}", one_line(&note));
            }
        }
    }
    eprintln!("{n} files: structure read {read}, usable for gait {usable}");
}
