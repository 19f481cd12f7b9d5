//! Diagnostic: per-frame contact state of a foot-posture perturbation.
//! cargo run --release -p i2s-study --example contact_probe -- FILE APF SEV [pipeline-json]
use i2s_biomech::dynamics::contact::ContactSet;
use i2s_study::context::{marker_set_for, TrialContext};
use i2s_study::settings::PipelineSettings;

fn main() {
    let a: Vec<String> = std::env::args().collect();
    let file = &a[1];
    let apf: f64 = a[2].parse().unwrap();
    let sev: f64 = a[3].parse().unwrap();
    let mut settings: PipelineSettings = match a.get(4) {
        Some(j) => serde_json::from_str(j).unwrap(),
        None => PipelineSettings::default(),
    };
    if settings.marker_set == "auto" {
        settings.marker_set = "plug_in_gait_full_body".into();
    }
    let bytes = std::fs::read(file).unwrap();
    let set = marker_set_for(&bytes, file, &settings, &[]).unwrap();
    let mass = std::env::var("PROBE_MASS").ok().map(|v| v.parse().unwrap());
    let height = std::env::var("PROBE_HEIGHT")
        .ok()
        .map(|v| v.parse().unwrap());
    let ctx = TrialContext::build(&bytes, file, &set, &settings, mass, height).unwrap();
    let base = ctx.undisturbed(&settings).unwrap();
    let model = &ctx.dynamics_model;
    let ia = model.coord_id("ankle_angle_r").unwrap();
    let is = model.coord_id("subtalar_angle_r").unwrap();
    let mut q = ctx.reference.ik.q_filtered.clone();
    for row in &mut q {
        row[ia] -= apf.to_radians();
        row[is] -= sev.to_radians();
    }
    let d = ctx.solve(&q, &settings).unwrap();
    let cs = ContactSet::myoleg(model, settings.contact_points_per_foot).unwrap();
    let n = settings.contact_points_per_foot;
    let bw = base.body_weight_n;
    println!("sole offset {:?}", model.sole_offset_m);
    println!("frame  base_att dist_att  Fz_b   Fz_d  act_b act_d | min z (rows heel..toe) of the disturbed right foot | res_F_d");
    for (f, (fb, fd)) in base.frames.iter().zip(&d.frames).enumerate() {
        let poses = model.forward(&q[f]);
        let poses0 = model.forward(&ctx.reference.ik.q_filtered[f]);
        let mut rows = [f64::INFINITY; 5];
        let mut rows0 = [f64::INFINITY; 5];
        for i in 0..n {
            let r = (i * 5 / n).min(4);
            rows[r] = rows[r].min(cs.world(model, &poses, i).z);
            rows0[r] = rows0[r].min(cs.world(model, &poses0, i).z);
        }
        if fb.feet[0].force[2] > 0.02 || fd.feet[0].force[2] > 0.02 || fd.solver.attempts > 1 {
            println!(
                "{f:4} {} {} {:6.3} {:6.3} fx {:6.3} {:6.3} {:3} {:3} | d {} | b {} | {:.3} M {:6.1} {:6.1} {:6.1}",
                fb.solver.attempts,
                fd.solver.attempts,
                fb.feet[0].force[2],
                fd.feet[0].force[2],
                fb.feet[0].force[0],
                fd.feet[0].force[0],
                fb.feet[0].active_points,
                fd.feet[0].active_points,
                rows.iter().map(|z| format!("{:6.3}", z)).collect::<Vec<_>>().join(" "),
                rows0.iter().map(|z| format!("{:6.3}", z)).collect::<Vec<_>>().join(" "),
                (fd.residual_force_n[2]) / bw,
                fd.residual_moment_nm[0],
                fd.residual_moment_nm[1],
                fd.residual_moment_nm[2]
            );
        }
    }
}
