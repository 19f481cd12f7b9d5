//! Per-frame contact state of a foot-posture perturbation (the diagnosis behind the
//! contact model's defaults, issue 13): for every frame where the right foot is loaded
//! or the disturbed run needs residual actuators, the solver attempts, the right foot's
//! vertical and antero-posterior force (/BW) undisturbed and disturbed, its active
//! points, the lowest height of each of the grid's five rows (heel → toe tip) disturbed
//! and undisturbed, the disturbed run's residual force (z, /BW) and moment (N·m), and
//! for a residual frame how far (as a CoP distance, mm) its demanded wrench is from
//! anything forces on the loaded feet's grid points can produce (`validate::off_soles`;
//! 0 where a contact model could carry it).
//!
//! ```sh
//! cargo run --release -p i2s-study --example contact_probe -- FILE APF_DEG SEV_DEG \
//!     [PIPELINE_JSON] [MASS_KG HEIGHT_M]
//! ```
//! `PIPELINE_JSON` is a `[pipeline]` table as JSON (e.g. `'{"friction_model":
//! "actuators"}'`); the marker set defaults to Plug-in-Gait full body.
use i2s_biomech::dynamics::contact::ContactSet;
use i2s_biomech::dynamics::validate::off_soles;
use i2s_study::context::{marker_set_for, TrialContext};
use i2s_study::settings::PipelineSettings;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a: Vec<String> = std::env::args().collect();
    if a.len() < 4 {
        return Err(
            "usage: contact_probe FILE APF_DEG SEV_DEG [PIPELINE_JSON] [MASS_KG HEIGHT_M]".into(),
        );
    }
    let file = &a[1];
    let apf: f64 = a[2].parse()?;
    let sev: f64 = a[3].parse()?;
    let mut settings: PipelineSettings = match a.get(4) {
        Some(j) => serde_json::from_str(j)?,
        None => PipelineSettings::default(),
    };
    if settings.marker_set == "auto" {
        settings.marker_set = "plug_in_gait_full_body".into();
    }
    let mass = a.get(5).map(|v| v.parse()).transpose()?;
    let height = a.get(6).map(|v| v.parse()).transpose()?;
    let bytes = std::fs::read(file)?;
    let set = marker_set_for(&bytes, file, &settings, &[])?;
    let ctx = TrialContext::build(&bytes, file, &set, &settings, mass, height)?;
    let base = ctx.undisturbed(&settings)?;
    let model = &ctx.dynamics_model;
    let ia = model.coord_id("ankle_angle_r")?;
    let is = model.coord_id("subtalar_angle_r")?;
    let q0 = &ctx.reference.ik.q_filtered;
    let mut q = q0.clone();
    for row in &mut q {
        row[ia] -= apf.to_radians();
        row[is] -= sev.to_radians();
    }
    let d = ctx.solve(&q, &settings)?;
    let n = settings.contact_points_per_foot;
    let cs = ContactSet::myoleg(model, n)?;
    let bw = base.body_weight_n;
    let rows = |q: &[f64]| {
        let poses = model.forward(q);
        let mut z = [f64::INFINITY; 5];
        for i in 0..n {
            let r = (i * 5 / n).min(4);
            z[r] = z[r].min(cs.world(model, &poses, i).z);
        }
        z.map(|v| format!("{v:6.3}")).join(" ")
    };
    println!("frame att_b att_d  Fz_b   Fz_d   Fx_b   Fx_d  act_b act_d | rows z disturbed | rows z undisturbed | resFz/BW resM (N·m) | off soles (mm)");
    for (f, (fb, fd)) in base.frames.iter().zip(&d.frames).enumerate() {
        let (b, o) = (&fb.feet[0], &fd.feet[0]);
        if b.force[2] > 0.02 || o.force[2] > 0.02 || fd.solver.attempts > 1 {
            let off = if fd.solver.attempts > 1 {
                match off_soles(model, &cs, fd, fb, &q[f], settings.friction_mu)? {
                    Some(d) => format!("{:6.1}", d * 1000.0),
                    None => "     -".into(),
                }
            } else {
                "     -".into()
            };
            println!(
                "{f:5} {:5} {:5} {:6.3} {:6.3} {:6.3} {:6.3} {:5} {:5} | {} | {} | {:6.3} {:6.1} {:6.1} {:6.1} | {off}",
                fb.solver.attempts,
                fd.solver.attempts,
                b.force[2],
                o.force[2],
                b.force[0],
                o.force[0],
                b.active_points,
                o.active_points,
                rows(&q[f]),
                rows(&q0[f]),
                fd.residual_force_n[2] / bw,
                fd.residual_moment_nm[0],
                fd.residual_moment_nm[1],
                fd.residual_moment_nm[2]
            );
        }
    }
    Ok(())
}
