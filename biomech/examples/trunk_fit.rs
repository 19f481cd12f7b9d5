//! Diagnostic: how the measured lumbar angles follow the pelvis (regression on the
//! pelvis angle's deviation from its mean and its rate).
#![allow(
    clippy::field_reassign_with_default,
    clippy::needless_range_loop,
    clippy::type_complexity
)]
mod common;

use i2s_biomech::assemble::{AssembleSettings, TrialData};
use i2s_biomech::trial::MarkerSet;
use nalgebra::{DMatrix, DVector};

fn main() {
    for path in std::env::args().skip(1) {
        let bytes = std::fs::read(&path).unwrap();
        let mut s = AssembleSettings::default();
        s.arm_swing = false;
        let (m, h) = common::thesis_subject(&path, &mut s);
        let d = TrialData::build(
            &bytes,
            &path,
            &MarkerSet::builtin("plug_in_gait_full_body").unwrap(),
            &s,
            m,
            h,
        )
        .unwrap();
        let q = &d.reference.ik.q_filtered;
        let rate = d.trial.marker_rate_hz;
        let id = |n: &str| d.reference.model.coord_id(n).unwrap();
        println!("{path}: {} frames", q.len());
        for (p, l) in [
            ("pelvis_tilt", "lumbar_extension"),
            ("pelvis_list", "lumbar_bending"),
            ("pelvis_rotation", "lumbar_rotation"),
        ] {
            let (pi, li) = (id(p), id(l));
            let n = q.len();
            let x: Vec<f64> = q.iter().map(|f| f[pi]).collect();
            let y: Vec<f64> = q.iter().map(|f| f[li]).collect();
            let mx = x.iter().sum::<f64>() / n as f64;
            let dx: Vec<f64> = (0..n)
                .map(|i| {
                    let a = i.saturating_sub(1);
                    let b = (i + 1).min(n - 1);
                    (x[b] - x[a]) * rate / (b - a) as f64
                })
                .collect();
            let a = DMatrix::from_fn(n, 3, |i, j| match j {
                0 => 1.0,
                1 => x[i] - mx,
                _ => dx[i],
            });
            let b = DVector::from_vec(y.clone());
            let sol = (a.transpose() * &a)
                .lu()
                .solve(&(a.transpose() * &b))
                .unwrap();
            let fit = &a * &sol;
            let ss_res: f64 = (0..n).map(|i| (y[i] - fit[i]).powi(2)).sum();
            let my = y.iter().sum::<f64>() / n as f64;
            let ss_tot: f64 = y.iter().map(|v| (v - my).powi(2)).sum();
            // gain only
            let g = (0..n).map(|i| (x[i] - mx) * (y[i] - my)).sum::<f64>()
                / (0..n).map(|i| (x[i] - mx).powi(2)).sum::<f64>();
            println!("  {l:17} = {:6.2}° {:+.3}·Δ{p} {:+.4} s·d/dt   R² {:.3}  (gain only {:+.3})  sd pelvis {:.2}° lumbar {:.2}°",
                sol[0].to_degrees(), sol[1], sol[2], 1.0 - ss_res / ss_tot, g,
                ((0..n).map(|i| (x[i]-mx).powi(2)).sum::<f64>() / n as f64).sqrt().to_degrees(), (ss_tot / n as f64).sqrt().to_degrees());
        }
    }
}
