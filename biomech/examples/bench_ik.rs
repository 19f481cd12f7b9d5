//! IK throughput on the bundled trial, single thread (= per core).
//!
//! `cargo run -p i2s-worker --release --example bench_ik`
//!
//! Prints one figure per line:
//! - `ik_frames_per_s_per_core`: per-frame IK (eq. 2.23) with registered markers;
//! - `reference_frames_per_s_per_core`: the whole reference pipeline (scaling,
//!   registration, IK, residuals, filtering) divided by the trial's frames;
//! - `ik_mean_rms_mm`, `ik_max_rms_mm`: marker residuals of that run.

use i2s_biomech::ik::{self, IkSettings};
use i2s_biomech::model::Model;
use i2s_biomech::trial::{c3d::ParamTable, MarkerSet, Trial};
use std::time::Instant;

fn main() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../data/gait/overground_pig_fullbody.c3d"
    );
    let bytes = std::fs::read(path).expect("bundled c3d");
    let trial = Trial::from_c3d_bytes(&bytes, path, &Default::default()).expect("trial");
    let params = ParamTable::parse(&bytes).expect("parameters");
    let anthro = ik::anthropometry_from_trial(&trial, Some(&params));
    let ms = MarkerSet::builtin("plug_in_gait_full_body").expect("marker set");
    let table = ik::table_from_tracks(&trial.markers).expect("markers");
    let nf = trial.n_frames;
    let base = Model::myoleg();
    let settings = IkSettings::default();

    let reps = 5;
    let t0 = Instant::now();
    let mut r = None;
    for _ in 0..reps {
        r = Some(
            ik::reference_from_trial_with(&base, &trial, &ms, &anthro, &settings)
                .expect("pipeline"),
        );
    }
    let pipe = t0.elapsed().as_secs_f64() / reps as f64;
    let r = r.unwrap();
    let locked = ik::locked_coords(&r.model, r.ik.trunk);
    let t1 = Instant::now();
    for _ in 0..reps {
        let (q, _) = ik::ik_frames(&r.model, &r.ik.markers, &table, &locked, &settings.solver);
        assert_eq!(q.len(), nf);
    }
    let ik_t = t1.elapsed().as_secs_f64() / reps as f64;
    let rms = &r.ik.rms;
    let mean = rms.iter().sum::<f64>() / rms.len() as f64;
    let max = rms.iter().cloned().fold(0.0, f64::max);
    println!("ik_frames_per_s_per_core {:.0}", nf as f64 / ik_t);
    println!("reference_frames_per_s_per_core {:.0}", nf as f64 / pipe);
    println!("ik_mean_rms_mm {:.2}", mean * 1000.0);
    println!("ik_max_rms_mm {:.2}", max * 1000.0);
    let rep = ik::ik_report_for_trial(&trial, &r).expect("report");
    if let (Some(c), Some(xyz)) = (rep.com_rmse_m, rep.com_rmse_xyz_m) {
        println!(
            "com_rmse_mm {:.1} (x {:.1} y {:.1} z {:.1})",
            c * 1e3,
            xyz[0] * 1e3,
            xyz[1] * 1e3,
            xyz[2] * 1e3
        );
    }
    for j in &rep.joints {
        println!(
            "{} r {:.3} rmse_centered_deg {:.2} offset_deg {:.2}",
            j.coordinate, j.pearson_r, j.rmse_centered_deg, j.mean_offset_deg
        );
    }
}
