//! Diagnostic: which part of the modelled trunk costs the prediction (motion or inertia).
#![allow(
    clippy::field_reassign_with_default,
    clippy::needless_range_loop,
    clippy::type_complexity
)]
mod common;

use i2s_biomech::assemble::{AssembleSettings, TrialData};
use i2s_biomech::dynamics::{validate, DynamicsSettings, FrictionModel};
use i2s_biomech::ik::filter_coords;
use i2s_biomech::model::trunk::{self, TrunkModel, TrunkPitch};
use i2s_biomech::trial::MarkerSet;

fn main() {
    let path = std::env::args()
        .nth(1)
        .unwrap_or("data/gait/overground_pig_fullbody.c3d".into());
    let bytes = std::fs::read(&path).unwrap();
    let build = |set: &str, t: TrunkModel| {
        let mut s = AssembleSettings::default();
        s.arm_swing = false;
        s.body_mass_from_plates = true;
        s.ik.trunk = t;
        s.ik.trunk_balance_sagittal = std::env::var("SAGITTAL").is_ok();
        if let Ok(b) = std::env::var("BAND") {
            s.ik.trunk_balance_band = b.parse().unwrap();
        }
        let (m, h) = common::thesis_subject(&path, &mut s);
        TrialData::build(&bytes, &path, &MarkerSet::builtin(set).unwrap(), &s, m, h).unwrap()
    };
    let full = build("plug_in_gait_full_body", TrunkModel::Auto);
    let low = build("plug_in_gait_lower_body", TrunkModel::Auto);
    let mut ds = DynamicsSettings::default();
    ds.recruit.friction_model = FrictionModel::Actuators;
    let rate = full.trial.marker_rate_hz;
    let hat = full.reference.model.body_id("torso").unwrap();
    let run = |name: &str, d: &TrialData, q: &[Vec<f64>]| {
        let r = d.solve(q, &ds).unwrap();
        let t = validate::compare(&r, [&d.measured[0], &d.measured[1]]);
        let m = t.mean.unwrap();
        let w = validate::compare_whole_body(&r, &d.whole_body).unwrap();
        println!(
            "{name:34} r {:6.3?} whole {:6.3?} resid {}",
            m.r, w.r, r.frames_with_residuals
        );
        if std::env::var("DETAIL").is_ok() {
            let mut fm = [0.0f64; 6];
            let mut st = std::collections::BTreeMap::new();
            let mut lt = [0.0f64; 3];
            for f in &r.frames {
                for i in 0..3 {
                    fm[i] = fm[i].max(f.residual_force_n[i].abs());
                    fm[3 + i] = fm[3 + i].max(f.residual_moment_nm[i].abs());
                    lt[i] = lt[i].max(f.lumbar_torque_nm[i].abs());
                }
                *st.entry(format!("{:?}", f.solver.first_status))
                    .or_insert(0) += 1;
            }
            println!(
                "   max residual F/M {:5.1?} first status {:?} max lumbar torque {:5.1?}",
                fm, st, lt
            );
        }
    };
    run("full measured", &full, &full.reference.ik.q_filtered);
    run("lower upright", &low, &low.reference.ik.q_filtered);
    println!("balance: {:?}", low.trunk_balance);
    if std::env::var("BAND").is_ok() {
        return;
    }
    // full inertia, lumbar by the model (from the full IK's pelvis)
    for (pitch, hw) in [
        (TrunkPitch::BalancedOverHips, 1.5),
        (TrunkPitch::PelvisMean, 1.5),
        (TrunkPitch::BalancedOverHips, 1000.0),
        (TrunkPitch::PelvisMean, 1000.0),
        (TrunkPitch::BalancedOverHips, 3.0),
        (TrunkPitch::BalancedOverHips, 0.5),
    ] {
        let mut q = full.reference.ik.q.clone();
        let d =
            trunk::apply_upright(&full.reference.model, &mut q, rate, hw, pitch, [1.0; 3]).unwrap();
        let mut ql = low.reference.ik.q.clone();
        trunk::apply_upright(&low.reference.model, &mut ql, rate, hw, pitch, [1.0; 3]).unwrap();
        let qf = filter_coords(&ql, 5.0, rate).unwrap();
        run(&format!("lower upright {pitch:?} hw {hw}"), &low, &qf);
        let qf = filter_coords(&q, 5.0, rate).unwrap();
        run(
            &format!("full inertia + upright {pitch:?} {:.1}°", d.to_degrees()),
            &full,
            &qf,
        );
    }
    // measured lumbar, but the neutral HAT inertia
    let mut f2 = build("plug_in_gait_full_body", TrunkModel::Auto);
    f2.dynamics_model.inertia[hat] = low.dynamics_model.inertia[hat];
    run(
        "measured motion + neutral HAT",
        &f2,
        &full.reference.ik.q_filtered,
    );
    // lower, rigid lumbar
    let mut q = low.reference.ik.q_filtered.clone();
    let k: Vec<usize> = ["lumbar_extension", "lumbar_bending", "lumbar_rotation"]
        .iter()
        .map(|n| low.reference.model.coord_id(n).unwrap())
        .collect();
    for f in &mut q {
        for &i in &k {
            f[i] = 0.0;
        }
    }
    run("lower rigid", &low, &q);
    // lower: only the mean pitch of the measured trunk, modelled counter-rotation
    let mean_ext: f64 = full
        .reference
        .ik
        .q_filtered
        .iter()
        .map(|f| f[k[0]])
        .sum::<f64>()
        / q.len() as f64;
    let mut q = low.reference.ik.q_filtered.clone();
    for (f, m) in q.iter_mut().zip(&full.reference.ik.q_filtered) {
        f[k[0]] = m[k[0]];
        let _ = mean_ext;
    }
    run("lower upright, measured extension", &low, &q);
    let mut q = low.reference.ik.q_filtered.clone();
    for (f, m) in q.iter_mut().zip(&full.reference.ik.q_filtered) {
        f[k[1]] = m[k[1]];
        f[k[2]] = m[k[2]];
    }
    run("lower upright, measured bend+rot", &low, &q);
    for (lab, idx) in [("bend", 1usize), ("rot", 2usize)] {
        let mut q = low.reference.ik.q_filtered.clone();
        for (f, m) in q.iter_mut().zip(&full.reference.ik.q_filtered) {
            f[k[idx]] = m[k[idx]];
        }
        run(&format!("lower upright, measured {lab}"), &low, &q);
    }
    {
        let mean = |q: &[Vec<f64>], i: usize| q.iter().map(|f| f[i]).sum::<f64>() / q.len() as f64;
        let mf = mean(&full.reference.ik.q_filtered, k[1]);
        let ml = mean(&low.reference.ik.q_filtered, k[1]);
        let mut q = low.reference.ik.q_filtered.clone();
        for (f, m) in q.iter_mut().zip(&full.reference.ik.q_filtered) {
            f[k[1]] = m[k[1]] - mf + ml;
        }
        run("lower, measured bend shape, model mean", &low, &q);
        let mut q = low.reference.ik.q_filtered.clone();
        for f in q.iter_mut() {
            f[k[1]] += mf - ml;
        }
        run(
            &format!(
                "lower, model bend + measured mean {:.2}",
                (mf - ml).to_degrees()
            ),
            &low,
            &q,
        );
        let mut q = low.reference.ik.q_filtered.clone();
        for f in q.iter_mut() {
            f[k[1]] -= mf - ml;
        }
        run("lower, model bend - measured mean", &low, &q);
    }
    {
        let pl = low.reference.model.coord_id("pelvis_list").unwrap();
        let mut out = String::from("frame,list_full,bend_full,list_low,bend_low\n");
        for (f, (a, b)) in full
            .reference
            .ik
            .q_filtered
            .iter()
            .zip(&low.reference.ik.q_filtered)
            .enumerate()
        {
            out += &format!(
                "{f},{:.3},{:.3},{:.3},{:.3}\n",
                a[pl].to_degrees(),
                a[k[1]].to_degrees(),
                b[pl].to_degrees(),
                b[k[1]].to_degrees()
            );
        }
        std::fs::write("/tmp/lb/bend.csv", out).unwrap();
    }
    for fc in [0.5f64, 1.0, 1.5, 3.0] {
        let diff: Vec<f64> = full
            .reference
            .ik
            .q_filtered
            .iter()
            .zip(&low.reference.ik.q_filtered)
            .map(|(a, b)| a[k[1]] - b[k[1]])
            .collect();
        let lp = i2s_biomech::numeric::filter::lowpass(&diff, fc, rate).unwrap();
        let mut q = low.reference.ik.q_filtered.clone();
        for (f, d) in q.iter_mut().zip(&lp) {
            f[k[1]] += d;
        }
        let sd = (lp.iter().map(|v| v * v).sum::<f64>() / lp.len() as f64)
            .sqrt()
            .to_degrees();
        run(
            &format!("lower + bend diff lowpassed {fc} Hz (sd {sd:.2}°)"),
            &low,
            &q,
        );
    }
    {
        let pl = low.reference.model.coord_id("pelvis_list").unwrap();
        let hp = |x: &[f64], fc: f64| -> Vec<f64> {
            let l = i2s_biomech::numeric::filter::lowpass(x, fc, rate).unwrap();
            x.iter().zip(&l).map(|(a, b)| a - b).collect()
        };
        let col = |q: &[Vec<f64>], i: usize| -> Vec<f64> { q.iter().map(|f| f[i]).collect() };
        for fc in [1.5f64, 2.0, 3.0] {
            let bm = hp(&col(&full.reference.ik.q_filtered, k[1]), fc);
            let li = hp(&col(&full.reference.ik.q_filtered, pl), fc);
            let bl = hp(&col(&low.reference.ik.q_filtered, k[1]), fc);
            let g = bm.iter().zip(&li).map(|(a, b)| a * b).sum::<f64>()
                / li.iter().map(|b| b * b).sum::<f64>();
            let sd = |v: &[f64]| {
                (v.iter().map(|x| x * x).sum::<f64>() / v.len() as f64)
                    .sqrt()
                    .to_degrees()
            };
            println!("fast (> {fc} Hz): measured bend = {g:.2} x list, r {:.2}; sd bend meas {:.2}° model {:.2}° list {:.2}°", i2s_biomech::numeric::stats::pearson(&bm, &li), sd(&bm), sd(&bl), sd(&li));
            let d: Vec<f64> = col(&full.reference.ik.q_filtered, k[1])
                .iter()
                .zip(col(&low.reference.ik.q_filtered, k[1]))
                .map(|(a, b)| a - b)
                .collect();
            let dh = hp(&d, fc);
            let mut q = low.reference.ik.q_filtered.clone();
            for (f, x) in q.iter_mut().zip(&dh) {
                f[k[1]] += x;
            }
            run(&format!("lower + bend diff highpassed {fc} Hz"), &low, &q);
            // model: the trunk follows the pelvis' fast roll: bend fast part = 0
            let mut q = low.reference.ik.q_filtered.clone();
            let bfast = hp(&col(&low.reference.ik.q_filtered, k[1]), fc);
            for (f, x) in q.iter_mut().zip(&bfast) {
                f[k[1]] -= x;
            }
            run(
                &format!("lower, trunk follows pelvis roll > {fc} Hz"),
                &low,
                &q,
            );
        }
    }
    if std::env::var("BANDS").is_ok() {
        let pl = [
            low.reference.model.coord_id("pelvis_tilt").unwrap(),
            low.reference.model.coord_id("pelvis_list").unwrap(),
            low.reference.model.coord_id("pelvis_rotation").unwrap(),
        ];
        let hp = |x: &[f64], fc: f64| -> Vec<f64> {
            let l = i2s_biomech::numeric::filter::lowpass(x, fc, rate).unwrap();
            x.iter().zip(&l).map(|(a, b)| a - b).collect()
        };
        for (fc, g) in [
            (1.5, [0.0, 0.0, 0.0]),
            (1.5, [0.0, 0.1, 0.0]),
            (1.5, [0.0, 0.2, 0.0]),
            (1.5, [0.0, 0.3, 0.0]),
            (1.5, [0.0, 0.3, 0.2]),
            (1.5, [0.2, 0.3, 0.2]),
            (1.0, [0.0, 0.2, 0.0]),
            (2.0, [0.0, 0.2, 0.0]),
        ] {
            let mut q = low.reference.ik.q_filtered.clone();
            for i in 0..3 {
                let x: Vec<f64> = low
                    .reference
                    .ik
                    .q_filtered
                    .iter()
                    .map(|f| f[pl[i]])
                    .collect();
                let h = hp(&x, fc);
                for (f, v) in q.iter_mut().zip(&h) {
                    f[k[i]] -= g[i] * v;
                }
            }
            run(&format!("BAND > {fc} Hz extra counter {g:?}"), &low, &q);
        }
        return;
    }
    if std::env::var("GAINS").is_ok() {
        for g in [
            [1.0, 1.0, 1.0],
            [1.0, 1.15, 1.0],
            [1.0, 1.3, 1.0],
            [1.0, 1.45, 1.0],
            [1.0, 1.3, 1.2],
            [1.0, 1.3, 0.8],
            [0.5, 1.3, 1.0],
            [1.5, 1.3, 1.0],
        ] {
            let mut ql = low.reference.ik.q.clone();
            trunk::apply_upright(
                &low.reference.model,
                &mut ql,
                rate,
                2.0,
                TrunkPitch::BalancedOverHips,
                g,
            )
            .unwrap();
            let qf = filter_coords(&ql, 5.0, rate).unwrap();
            run(&format!("GAIN tilt/list/rot {g:?}"), &low, &qf);
        }
        return;
    }
    // pure counter-rotation with gains
    for g in [0.8, 0.9, 1.0] {
        let mut q = low.reference.ik.q_filtered.clone();
        let pl = [
            low.reference.model.coord_id("pelvis_tilt").unwrap(),
            low.reference.model.coord_id("pelvis_list").unwrap(),
            low.reference.model.coord_id("pelvis_rotation").unwrap(),
        ];
        let mean = |i: usize| q.iter().map(|f| f[i]).sum::<f64>() / q.len() as f64;
        let (ml, mr) = (mean(pl[1]), mean(pl[2]));
        for f in q.iter_mut() {
            f[k[1]] = -g * (f[pl[1]] - ml);
            f[k[2]] = -g * (f[pl[2]] - mr);
        }
        run(
            &format!("lower, counter-rotating list+rot gain {g}"),
            &low,
            &q,
        );
    }
    println!(
        "HAT inertia full {:?}\nlow {:?}",
        full.dynamics_model.inertia[hat], low.dynamics_model.inertia[hat]
    );
}
