//! How one sensor's I2S error spreads through the tracked leg, under tracker variants
//! (thesis §4.2.3; issue 12's physics must-show).
//!
//! `cargo run --release -p i2s-biomech --example tracking_variants [FILE.c3d] [SENSOR]
//! [θ_seg°] [θ_lat°]` (default: the bundled walk, `shank_r`, 0°, 10°) prints, per variant
//! and configuration, the mean change of the pelvis, right-leg and left hip/knee angles
//! against the error-free track of the same seed, and the mean world rotation vector
//! (x, y, z, degrees) of pelvis, femur, tibia and calcaneus. `ALL=1` adds more variants;
//! `SERIES=1` prints the segments' errors every 8th frame with the sensors' placements;
//! `LEVER=1` prints how fast the distal joint would move if the femur or the tibia alone
//! were turned by 10° about its lateral axis (`Δ = R(C − I)ℓ`, and its rates: what the
//! chain's other sensors would see of such a turn). `KNEE_SD=0,0.002,0.01` runs only the
//! tracker with those knee slacks (`knee_position_sd_m`, 0 = exact), `CONTACT=1:2,2:4`
//! only those rest-detection thresholds (rad/s : m/s²); `POS=1` adds the RMS displacement
//! of hip centres and feet (lab axes, mm) and of the feet against each other.
mod common;

use i2s_biomech::imu::{Configuration, I2sError};
use i2s_biomech::tracking::pipeline::{simulate_and_track, ImuSetup};
use i2s_biomech::tracking::JointModel;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let path = args
        .first()
        .cloned()
        .unwrap_or("data/gait/overground_pig_fullbody.c3d".into());
    let sensor = args.get(1).cloned().unwrap_or("shank_r".into());
    let seg: f64 = args.get(2).and_then(|v| v.parse().ok()).unwrap_or(0.0);
    let lat: f64 = args.get(3).and_then(|v| v.parse().ok()).unwrap_or(10.0);
    let (s, data) = common::load(&path);
    let model = &data.reference.model;
    let names = [
        "pelvis_tilt",
        "pelvis_list",
        "pelvis_rotation",
        "hip_flexion_r",
        "hip_adduction_r",
        "hip_rotation_r",
        "knee_angle_r",
        "ankle_angle_r",
        "subtalar_angle_r",
        "hip_flexion_l",
        "knee_angle_l",
    ];
    let r = &data.reference.ik.q_filtered;
    // The error-free and the perturbed track of one setup, same seed.
    let tracks = |setup: &ImuSetup| {
        let track =
            |errs: &[(String, I2sError)]| simulate_and_track(&data, setup, errs, 11).unwrap();
        let err = I2sError::from_degrees(seg, lat);
        (track(&[]), track(&[(sensor.clone(), err)]))
    };
    let variant = |label: &str, f: &dyn Fn(&mut ImuSetup)| {
        let mut out = String::new();
        for config in [Configuration::Lateral, Configuration::Anterior] {
            let mut setup = ImuSetup::new(config, &s.ik);
            f(&mut setup);
            let (t0, t) = tracks(&setup);
            // Poses of the perturbed and the error-free track, frame by frame.
            let poses: Vec<_> = t
                .q_filtered
                .iter()
                .zip(&t0.q_filtered)
                .map(|(a, z)| (model.forward(a), model.forward(z)))
                .collect();
            out += &format!("{label:28} {:4}", &config.name()[..4]);
            for n in names {
                let k = model.coord_id(n).unwrap();
                let d: f64 = t
                    .q_filtered
                    .iter()
                    .zip(&t0.q_filtered)
                    .map(|(a, b)| a[k] - b[k])
                    .sum::<f64>()
                    / r.len() as f64;
                out += &format!(" {:6.2}", d.to_degrees());
            }
            // Segment orientation errors (world rotation vector, deg, mean over frames).
            for b in ["pelvis", "femur_r", "tibia_r", "calcn_r"] {
                let id = model.body_id(b).unwrap();
                let mut acc = nalgebra::Vector3::zeros();
                for (pa, pz) in &poses {
                    let d = pa.body[id].rotation * pz.body[id].rotation.inverse();
                    acc += d.scaled_axis();
                }
                acc /= r.len() as f64;
                out += &format!(
                    " | {b} {:5.1} {:5.1} {:5.1}",
                    acc.x.to_degrees(),
                    acc.y.to_degrees(),
                    acc.z.to_degrees()
                );
            }
            if std::env::var("POS").is_ok() {
                // RMS over the frames of a point's displacement against the error-free
                // track, lab axes, mm; the point a function of one track's poses.
                let rms_mm =
                    |point: &dyn Fn(&i2s_biomech::model::Poses) -> nalgebra::Vector3<f64>| {
                        let acc: nalgebra::Vector3<f64> = poses
                            .iter()
                            .map(|(pa, pz)| {
                                let d = point(pa) - point(pz);
                                d.component_mul(&d)
                            })
                            .sum();
                        (acc / r.len() as f64).map(|v| v.sqrt() * 1e3)
                    };
                let origin = |b: &str| {
                    let id = model.body_id(b).unwrap();
                    move |p: &i2s_biomech::model::Poses| p.body[id].translation.vector
                };
                // Segment origins (femur origin = hip centre).
                for b in ["femur_r", "femur_l", "calcn_r", "calcn_l"] {
                    let rms = rms_mm(&origin(b));
                    out += &format!(" | {b} {:4.0} {:4.0} {:4.0}", rms.x, rms.y, rms.z);
                }
                // The feet against each other (step length and width, foot heights).
                let (fr, fl) = (origin("calcn_r"), origin("calcn_l"));
                let rms = rms_mm(&|p| fr(p) - fl(p));
                out += &format!(" | feet r−l {:4.0} {:4.0} {:4.0}", rms.x, rms.y, rms.z);
            }
            out += &format!("  div {}\n", t.health.diverged);
        }
        print!("{out}");
    };
    print!("{:33}", "variant (Δ vs error-free track)");
    for n in names {
        print!(" {:>6}", &n[..6.min(n.len())]);
    }
    println!();
    if std::env::var("LEVER").is_ok() {
        // Hypothesis: segment rotated by C = 10° about its body z (the lateral normal),
        // every other segment as in the reference: the distal child moves by
        // Δ(t) = R(t)(C − I)ℓ(t). Its rates are what the chain's sensors would see.
        let rate = data.trial.marker_rate_hz;
        let c = nalgebra::UnitQuaternion::from_axis_angle(
            &nalgebra::Vector3::z_axis(),
            10f64.to_radians(),
        );
        for (seg, child) in [("femur_r", "tibia_r"), ("tibia_r", "talus_r")] {
            let (b, ch) = (model.body_id(seg).unwrap(), model.body_id(child).unwrap());
            let d: Vec<nalgebra::Vector3<f64>> = r
                .iter()
                .map(|q| {
                    let p = model.forward(q);
                    let rb = p.body[b].rotation;
                    let l = rb.inverse()
                        * (p.body[ch].translation.vector - p.body[b].translation.vector);
                    rb * (c * l - l)
                })
                .collect();
            let v: Vec<f64> = (1..d.len() - 1)
                .map(|k| ((d[k + 1] - d[k - 1]) * rate / 2.0).norm())
                .collect();
            let a: Vec<f64> = (1..d.len() - 1)
                .map(|k| ((d[k + 1] - 2.0 * d[k] + d[k - 1]) * rate * rate).norm())
                .collect();
            let rms = |x: &[f64]| (x.iter().map(|y| y * y).sum::<f64>() / x.len() as f64).sqrt();
            let mx = |x: &[f64]| x.iter().cloned().fold(0.0, f64::max);
            println!(
                "{seg}: |Δ| {:.3} m; |Δ'| rms {:.3} max {:.3} m/s; |Δ''| rms {:.2} max {:.2} m/s²",
                d[0].norm(),
                rms(&v),
                mx(&v),
                rms(&a),
                mx(&a)
            );
        }
        return;
    }
    if std::env::var("SERIES").is_ok() {
        let setup = ImuSetup::new(Configuration::Lateral, &s.ik);
        let (t0, t) = tracks(&setup);
        for (a, b) in t.true_placements.iter().zip(&t0.true_placements) {
            println!(
                "{} body {} pos {:?} vs {:?} rotΔ {:.2}°",
                a.name,
                model.bodies[a.body].name,
                a.pos.as_slice(),
                b.pos.as_slice(),
                a.rot.angle_to(&b.rot).to_degrees()
            );
        }
        let ids: Vec<usize> = ["femur_r", "tibia_r", "calcn_r"]
            .iter()
            .map(|b| model.body_id(b).unwrap())
            .collect();
        let cz = model.body_id("calcn_r").unwrap();
        for k in (0..r.len()).step_by(8) {
            let pa = model.forward(&t.q_filtered[k]);
            let pz = model.forward(&t0.q_filtered[k]);
            let pr = model.forward(&r[k]);
            print!("{k:4} calcn z {:.3}", pr.body[cz].translation.z);
            for &id in &ids {
                let d = (pa.body[id].rotation * pz.body[id].rotation.inverse()).scaled_axis();
                print!(" | {:5.1} {:5.1}", d.x.to_degrees(), d.y.to_degrees());
            }
            println!();
        }
        return;
    }
    if let Ok(v) = std::env::var("KNEE_SD") {
        // `KNEE_SD=0,0.002,0.01`: 0 = the knee positions exact.
        for sd in v.split(',') {
            let sd: f64 = sd.parse().expect("KNEE_SD: numbers, comma-separated");
            variant(&format!("knee position sd {sd}"), &|s| {
                s.tracker.knee_position_sd_m = sd;
            });
        }
        return;
    }
    if let Ok(v) = std::env::var("CONTACT") {
        // `CONTACT=gyro:acc,…`: the foot's rest detection thresholds (rad/s, m/s²).
        for pair in v.split(',') {
            let (g, a) = pair.split_once(':').expect("CONTACT=gyro:acc,…");
            let (g, a): (f64, f64) = (g.parse().unwrap(), a.parse().unwrap());
            variant(&format!("rest below {g} rad/s, {a} m/s²"), &|s| {
                s.tracker.contact_gyro_max = g;
                s.tracker.contact_acc_max = a;
            });
        }
        return;
    }
    variant("defaults", &|_| {});
    variant("knee positions exact", &|s| {
        s.tracker.knee_position_sd_m = 0.0;
    });
    variant("no contact rows", &|s| {
        s.tracker.contact_velocity_sd = 1e3;
        s.tracker.contact_height_sd = 1e3;
        s.tracker.floor = false;
    });
    variant("no range limits", &|s| {
        s.tracker.range_limits = false;
    });
    variant("acc 1.0", &|s| {
        s.tracker.acc_sd = 1.0;
    });
    variant("heading 1.0", &|s| {
        s.tracker.heading_sd = 1.0;
    });
    variant("gyro 0.02", &|s| {
        s.tracker.gyro_sd = 0.02;
    });
    variant("1 pass", &|s| {
        s.tracker.passes = 1;
    });
    variant("no smoother", &|s| {
        s.tracker.smoother = false;
        s.tracker.passes = 1;
    });
    variant("3 contact points", &|s| {
        s.tracker.contact_points = i2s_biomech::tracking::ContactPoints::HeelAndMetatarsals;
    });
    if std::env::var("ALL").is_err() {
        return;
    }
    variant("contact loose .2/.05", &|s| {
        s.tracker.contact_velocity_sd = 0.2;
        s.tracker.contact_height_sd = 0.05;
    });
    variant("acc 0.05", &|s| {
        s.tracker.acc_sd = 0.05;
    });
    variant("gyro .005 acc .05 hd .02", &|s| {
        s.tracker.acc_sd = 0.05;
        s.tracker.gyro_sd = 0.005;
        s.tracker.heading_sd = 0.02;
    });
    variant("rigid", &|s| {
        s.tracker.joints = JointModel::Rigid;
    });
    variant("no project", &|s| {
        s.tracker.project = false;
    });
    variant("unconstrained", &|s| {
        s.tracker.joints = JointModel::Unconstrained;
    });
}
