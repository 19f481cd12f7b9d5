//! Print moment arms of MyoLeg muscles over one coordinate's range, all other
//! coordinates at 0.
//!
//! ```text
//! cargo run -p i2s-worker --example moment_arms -- --muscle vasmed_r,vaslat_r --joint knee_angle_r \
//!     [--from 0 --to 120 --step 10]
//! ```
//!
//! `--muscle` takes a comma-separated list and may be repeated; `--from`/`--to` default to
//! the coordinate's range, `--step` to 10 (degrees). Output: one line per angle, the angle
//! in degrees, then per muscle the moment arm `r = −∂l/∂q` in cm (a "*" marks an active
//! wrap) and the path length in cm.

use i2s_biomech::model::Model;
use i2s_biomech::muscle::{MuscleSet, PointKind};
use std::process::ExitCode;

struct Args {
    muscles: Vec<String>,
    joint: String,
    from: Option<f64>,
    to: Option<f64>,
    step: f64,
}

fn parse_args() -> Result<Args, String> {
    let mut muscles = Vec::new();
    let mut joint = None;
    let (mut from, mut to, mut step) = (None, None, 10.0);
    let mut it = std::env::args().skip(1);
    while let Some(a) = it.next() {
        let mut value = |name: &str| it.next().ok_or_else(|| format!("{name} needs a value"));
        let number = |name: &str, v: String| {
            v.parse::<f64>()
                .map_err(|_| format!("{name}: bad number {v:?}"))
        };
        match a.as_str() {
            "--muscle" => muscles.extend(value("--muscle")?.split(',').map(str::to_string)),
            "--joint" => joint = Some(value("--joint")?),
            "--from" => from = Some(number("--from", value("--from")?)?),
            "--to" => to = Some(number("--to", value("--to")?)?),
            "--step" => step = number("--step", value("--step")?)?,
            "-h" | "--help" => {
                return Err("usage: moment_arms --muscle NAME[,NAME…] --joint COORD [--from DEG --to DEG --step DEG]".into())
            }
            other => return Err(format!("unknown argument {other:?}")),
        }
    }
    if muscles.is_empty() {
        return Err("--muscle is required".into());
    }
    if step.is_nan() || step <= 0.0 {
        return Err("--step must be > 0".into());
    }
    Ok(Args {
        muscles,
        joint: joint.ok_or("--joint is required")?,
        from,
        to,
        step,
    })
}

fn main() -> ExitCode {
    let args = match parse_args() {
        Ok(a) => a,
        Err(e) => {
            eprintln!("{e}");
            return ExitCode::from(2);
        }
    };
    let model = Model::myoleg();
    let set = match MuscleSet::myoleg(&model) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("{e}");
            return ExitCode::FAILURE;
        }
    };
    let Ok(k) = model.coord_id(&args.joint) else {
        eprintln!(
            "unknown coordinate {:?}; known: {}",
            args.joint,
            model.coord_names().join(" ")
        );
        return ExitCode::from(2);
    };
    let mut ids = Vec::new();
    for m in &args.muscles {
        match set.muscle_id(m) {
            Some(i) => ids.push(i),
            None => {
                let names: Vec<&str> = set.muscles().iter().map(|m| m.name.as_str()).collect();
                eprintln!("unknown muscle {m:?}; known: {}", names.join(" "));
                return ExitCode::from(2);
            }
        }
    }
    let (lo, hi) = model.coords[k].range;
    // Default to the range, rounded to 1e-6 deg (MyoLeg stores radians to 6 digits).
    let deg6 = |x: f64| (x.to_degrees() * 1e6).round() / 1e6;
    let from = args.from.unwrap_or(deg6(lo));
    let to = args.to.unwrap_or(deg6(hi));
    if !lo.is_finite() && (args.from.is_none() || args.to.is_none()) {
        eprintln!("{} is unbounded; give --from and --to", args.joint);
        return ExitCode::from(2);
    }
    if from < lo.to_degrees() - 1e-9 || to > hi.to_degrees() + 1e-9 {
        eprintln!(
            "warning: {}..{} deg leaves the range of {} ({:.1}..{:.1} deg); MyoLeg's knee flexion is positive",
            from,
            to,
            args.joint,
            lo.to_degrees(),
            hi.to_degrees()
        );
    }
    print!("# {:>7}", format!("{}[deg]", args.joint));
    for m in &args.muscles {
        print!("  {:>14}  {:>8}", format!("{m} r[cm]"), "l[cm]");
    }
    println!("    (r = -dl/dq; * = wrap active)");
    let n = ((to - from) / args.step + 1e-9).floor() as usize;
    for s in 0..=n {
        let deg = from + s as f64 * args.step;
        let mut q = vec![0.0; model.nq()];
        q[k] = deg.to_radians();
        let poses = model.forward(&q);
        let (lengths, r, paths) = set.evaluate(&model, &poses);
        print!("{deg:9.1}");
        for &i in &ids {
            let wrapped = paths[i]
                .branches
                .iter()
                .flat_map(|b| &b.points)
                .any(|p| matches!(p.kind, PointKind::WrapStart { .. }));
            print!(
                "  {:>13.3}{}  {:8.2}",
                100.0 * r[(i, k)],
                if wrapped { '*' } else { ' ' },
                100.0 * lengths[i]
            );
        }
        println!();
    }
    ExitCode::SUCCESS
}
