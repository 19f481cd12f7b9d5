//! Per-frame view of one I2S sample against its error-free track (the diagnosis behind
//! the tracker's noise and the systematic findings): for every frame where the right foot
//! is loaded, its vertical force (/BW) on the error-free track and with the error, the
//! active contact points, the lowest height of each of the sole grid's five rows (heel →
//! toe tip) and the horizontal speed of the heel and toe rows, and the residual force.
//!
//! ```sh
//! cargo run --release -p i2s-study --example i2s_probe -- FILE MOUNT CONFIG THETA_SEG THETA_LAT \
//!     [PIPELINE_JSON] [MASS_KG HEIGHT_M]
//! ```
//! `MOUNT` is `pelvis`, `thigh_r`, `shank_r`, `foot_r`, … ; `CONFIG` anterior or lateral.
use i2s_biomech::dynamics::contact::ContactSet;
use i2s_biomech::imu::{Configuration, I2sError};
use i2s_study::context::{marker_set_for, TrialContext};
use i2s_study::settings::PipelineSettings;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a: Vec<String> = std::env::args().collect();
    if a.len() < 6 {
        return Err("usage: i2s_probe FILE MOUNT CONFIG THETA_SEG THETA_LAT [PIPELINE_JSON] [MASS_KG HEIGHT_M]".into());
    }
    let file = &a[1];
    let mount = a[2].clone();
    let config = Configuration::parse(&a[3]).ok_or("CONFIG: anterior or lateral")?;
    let ts: f64 = a[4].parse()?;
    let tl: f64 = a[5].parse()?;
    let mut settings: PipelineSettings = match a.get(6) {
        Some(j) => serde_json::from_str(j)?,
        None => PipelineSettings::default(),
    };
    if settings.marker_set == "auto" {
        settings.marker_set = "plug_in_gait_full_body".into();
    }
    let mass = a.get(7).map(|v| v.parse()).transpose()?;
    let height = a.get(8).map(|v| v.parse()).transpose()?;
    let bytes = std::fs::read(file)?;
    let set = marker_set_for(&bytes, file, &settings, &[])?;
    let ctx = TrialContext::build(&bytes, file, &set, &settings, mass, height)?;
    let seed = 3;
    let base = ctx.tracked_baseline(&settings, config, seed)?;
    let (bt, bd) = (&base.0, &base.1);
    let setup = settings.imu_setup(config);
    let t = i2s_biomech::tracking::pipeline::simulate_and_track(
        &ctx.data,
        &setup,
        &[(mount, I2sError::from_degrees(ts, tl))],
        seed,
    )?;
    let d = ctx.solve(&t.q_filtered, &settings)?;
    let model = &ctx.dynamics_model;
    let n = settings.contact_points_per_foot;
    let cs = ContactSet::myoleg(model, n)?;
    let bw = bd.body_weight_n;
    let rate = ctx.trial.marker_rate_hz;
    let world = |q: &[f64]| {
        let poses = model.forward(q);
        (0..n)
            .map(|i| cs.world(model, &poses, i))
            .collect::<Vec<_>>()
    };
    let rows = |p: &[nalgebra::Vector3<f64>]| {
        let mut z = [f64::INFINITY; 5];
        for (i, v) in p.iter().enumerate() {
            let r = (i * 5 / n).min(4);
            z[r] = z[r].min(v.z);
        }
        z.map(|v| format!("{v:6.3}")).join(" ")
    };
    // Horizontal speed of the heel row and the toe row (mean over the row's points).
    let speeds = |p0: &[nalgebra::Vector3<f64>], p1: &[nalgebra::Vector3<f64>]| {
        let mut s = [0.0f64; 2];
        let mut c = [0usize; 2];
        for i in 0..n {
            let r = (i * 5 / n).min(4);
            let k = match r {
                0 => 0,
                4 => 1,
                _ => continue,
            };
            let dv = (p1[i] - p0[i]) * rate;
            s[k] += (dv.x * dv.x + dv.y * dv.y).sqrt();
            c[k] += 1;
        }
        format!(
            "{:5.2} {:5.2}",
            s[0] / c[0].max(1) as f64,
            s[1] / c[1].max(1) as f64
        )
    };
    println!("frame  Fz_b   Fz_d  act_b act_d | rows z error-free | rows z with error | v heel toe (b) | v heel toe (d) | resF/BW");
    let nf = d.frames.len();
    // I2S_PROBE_RAW=1: heights and speeds of the unfiltered tracks.
    let raw = std::env::var("I2S_PROBE_RAW").is_ok_and(|v| v == "1");
    for f in 1..nf {
        let (b, o) = (&bd.frames[f].feet[0], &d.frames[f].feet[0]);
        if b.force[2] > 0.02 || o.force[2] > 0.02 {
            let (bq, tq) = if raw {
                (&bt.q, &t.q)
            } else {
                (&bt.q_filtered, &t.q_filtered)
            };
            let (pb0, pb1) = (world(&bq[f - 1]), world(&bq[f]));
            let (pd0, pd1) = (world(&tq[f - 1]), world(&tq[f]));
            let rf = &d.frames[f].residual_force_n;
            println!(
                "{f:5} {:6.3} {:6.3} {:5} {:5} | {} | {} | {} | {} | {:6.3}",
                b.force[2],
                o.force[2],
                b.active_points,
                o.active_points,
                rows(&pb1),
                rows(&pd1),
                speeds(&pb0, &pb1),
                speeds(&pd0, &pd1),
                (rf[0] * rf[0] + rf[1] * rf[1] + rf[2] * rf[2]).sqrt() / bw
            );
        }
    }
    Ok(())
}
