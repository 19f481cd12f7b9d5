//! Benchmark and accuracy check of the IMU tracker: tracking frames/s per core for 7
//! and 8 sensors, with and without the smoother, against a reference measured in the
//! same run (the IMU simulation of the same samples, and one dynamics frame), and the
//! joint-angle RMSE of the error-free track.
//!
//! `cargo run --release -p i2s-biomech --example bench_tracking [FILE] [--reps N]`
#![allow(clippy::needless_range_loop)]
use std::time::Instant;

use i2s_biomech::assemble::{AssembleSettings, TrialData};
use i2s_biomech::imu::Configuration;
use i2s_biomech::tracking::pipeline::{simulate_and_track, ImuSetup};
use i2s_biomech::trial::MarkerSet;

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let path = args
        .iter()
        .find(|a| !a.starts_with("--") && a.ends_with(".c3d"))
        .cloned()
        .unwrap_or("data/gait/overground_pig_fullbody.c3d".into());
    let reps: usize = args
        .iter()
        .position(|a| a == "--reps")
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(3);
    let bytes = std::fs::read(&path).unwrap();
    let any = path.contains("GaitNormal");
    let mut s = AssembleSettings::default();
    if any {
        s.trial.plate.lowpass_hz = 12.0;
    }
    let (m, h) = if any {
        (Some(62.0), Some(1.73))
    } else {
        (None, None)
    };
    let set = MarkerSet::auto(
        &i2s_biomech::trial::Trial::from_c3d_bytes(&bytes, &path, &s.trial).unwrap(),
    )
    .unwrap();
    let mut data = TrialData::build(&bytes, &path, &set, &s, m, h).unwrap();
    if let Ok(spec) = std::env::var("MODQ") {
        for part in spec.split(',') {
            let (n, v) = part.split_once(':').unwrap();
            let k = data.reference.model.coord_id(n).unwrap();
            let v: f64 = v.parse::<f64>().unwrap().to_radians();
            for q in data.reference.ik.q_filtered.iter_mut() {
                q[k] += v;
            }
        }
    }
    if let Ok(f) = std::env::var("STATIC") {
        let f: usize = f.parse().unwrap();
        let q0 = data.reference.ik.q_filtered[f].clone();
        for q in data.reference.ik.q_filtered.iter_mut() {
            *q = q0.clone();
        }
    }
    let model = &data.reference.model;
    let reference = &data.reference.ik.q_filtered;
    let names = model.coord_names();
    let dofs: Vec<usize> = names
        .iter()
        .enumerate()
        .filter(|(_, n)| {
            [
                "pelvis_tilt",
                "pelvis_list",
                "pelvis_rotation",
                "pelvis_tz",
                "hip_",
                "knee_angle",
                "ankle_angle",
                "subtalar",
                "lumbar",
            ]
            .iter()
            .any(|p| n.starts_with(p))
        })
        .map(|(i, _)| i)
        .collect();
    println!(
        "trial {path}: {} frames at {} Hz",
        reference.len(),
        data.trial.marker_rate_hz
    );
    {
        let twice = i2s_biomech::ik::filter_coords(
            reference,
            s.ik.filter_cutoff_hz,
            data.trial.marker_rate_hz,
        )
        .unwrap();
        let mut line = String::new();
        for &k in &dofs {
            let ss: f64 = twice
                .iter()
                .zip(reference)
                .map(|(a, b)| (a[k] - b[k]).powi(2))
                .sum();
            line.push_str(&format!(
                " {}={:.2}",
                names[k],
                (ss / reference.len() as f64).sqrt().to_degrees()
            ));
        }
        println!("the filter applied twice, RMSE deg:{line}");
    }
    if std::env::var("I2S_DEBUG_INIT").is_ok() {
        let v: Vec<String> = [
            "knee_angle_r",
            "ankle_angle_r",
            "hip_rotation_r",
            "pelvis_rotation",
        ]
        .iter()
        .map(|n| {
            format!(
                "{n}={:.2}",
                reference[0][model.coord_id(n).unwrap()].to_degrees()
            )
        })
        .collect();
        eprintln!("reference frame 0: {}", v.join(" "));
    }
    if std::env::var("DIFF").is_ok() {
        use i2s_biomech::imu::{self, I2sError, SensorNoise};
        let rate = data.trial.marker_rate_hz;
        let ms = imu::mounts(model, Configuration::Lateral, true).unwrap();
        let nominal: Vec<_> = ms
            .iter()
            .map(|m| m.placement(I2sError::default()))
            .collect();
        let wrong: Vec<_> = ms
            .iter()
            .map(|m| {
                m.placement(if m.name == "shank_r" {
                    I2sError::from_degrees(0.0, 10.0)
                } else {
                    I2sError::default()
                })
            })
            .collect();
        let a = imu::simulate(model, reference, rate, &wrong, rate, &SensorNoise::NONE, 1).unwrap();
        let mut q2 = reference.clone();
        let (kk, ka) = (
            model.coord_id("knee_angle_r").unwrap(),
            model.coord_id("ankle_angle_r").unwrap(),
        );
        let d: f64 = std::env::var("DIFF").unwrap().parse().unwrap();
        for q in &mut q2 {
            q[kk] += d.to_radians();
            q[ka] += d.to_radians();
        }
        let b = imu::simulate(model, &q2, rate, &nominal, rate, &SensorNoise::NONE, 1).unwrap();
        for i in 0..ms.len() {
            let rms = |x: &[[f64; 3]], y: &[[f64; 3]]| {
                (x.iter()
                    .zip(y)
                    .map(|(u, v)| (0..3).map(|k| (u[k] - v[k]).powi(2)).sum::<f64>())
                    .sum::<f64>()
                    / x.len() as f64)
                    .sqrt()
            };
            println!(
                "{}: gyro diff {:.3} rad/s, acc diff {:.3} m/s2",
                ms[i].name,
                rms(&a.gyro[i], &b.gyro[i]),
                rms(&a.acc[i], &b.acc[i])
            );
        }
    }
    if std::env::var("GEOM").is_ok() {
        use i2s_biomech::imu::{self, I2sError};
        let poses = model.forward(&reference[70]);
        for cfg in [Configuration::Anterior, Configuration::Lateral] {
            for m in imu::mounts(model, cfg, true).unwrap() {
                let p = m.placement(I2sError::default());
                let r = poses.body[p.body].rotation * p.rot;
                println!(
                    "{} {}: x_s {:.2?} z_s {:.2?} (world)",
                    cfg.name(),
                    m.name,
                    (r * nalgebra::Vector3::x()).as_slice(),
                    (r * nalgebra::Vector3::z()).as_slice()
                );
            }
        }
        let k = model.coord_id("knee_angle_r").unwrap();
        let j = model.coords[k].joint;
        println!(
            "knee_r axis world {:.2?}; pelvis heading from x: fwd {:.2?}",
            poses.joint_axis[j].as_slice(),
            (poses.body[0].rotation * nalgebra::Vector3::x()).as_slice()
        );
    }
    if std::env::var("CONTACTDBG").is_ok() {
        use i2s_biomech::imu::{self, I2sError};
        let ms = imu::mounts(model, Configuration::Anterior, false).unwrap();
        let pl: Vec<_> = ms
            .iter()
            .map(|m| m.placement(I2sError::default()))
            .collect();
        let rate = data.trial.marker_rate_hz;
        let sig = imu::simulate(
            model,
            reference,
            rate,
            &pl,
            rate,
            &imu::SensorNoise::NONE,
            1,
        )
        .unwrap();
        let spline = i2s_biomech::numeric::spline::TrajectorySpline::new(reference, rate);
        let ts = i2s_biomech::tracking::TrackerSettings::default();
        for (f, name, body) in [(0, "foot_r", "calcn_r"), (1, "foot_l", "calcn_l")] {
            let i = sig.names.iter().position(|n| n == name).unwrap();
            let c = i2s_biomech::tracking::detect_contact(&sig.gyro[i], &sig.acc[i], &ts);
            let pts = i2s_biomech::tracking::foot_points(model, f).unwrap();
            let b = model.body_id(body).unwrap();
            for k in (0..c.len()).filter(|&k| c[k]).step_by(4) {
                let st = spline.state(k);
                let poses = model.forward(&st.q);
                let mo = model.motion(&poses, &st.q, &st.qd, &st.qdd, None);
                let mut line = format!("{name} {k}:");
                for p in &pts {
                    let w = model.point_world(&poses, b, p);
                    let v = mo[b].point_velocity(&w);
                    line.push_str(&format!(" z {:.3} |v| {:.3}", w.z, v.norm()));
                }
                println!("{line}");
            }
        }
    }
    for config in [Configuration::Anterior, Configuration::Lateral] {
        for trunk in [true, false] {
            for smoother in [true, false] {
                let mut setup = ImuSetup::new(config, &s.ik);
                setup.trunk_sensor = trunk;
                setup.tracker.smoother = smoother;
                if let Ok(k) = std::env::var("TRACKER") {
                    setup.tracker = serde_json::from_str(&k).unwrap();
                    setup.tracker.smoother = smoother;
                }
                if let Ok(k) = std::env::var("SRC") {
                    setup.source_cutoff_hz = k.parse().unwrap();
                }
                if std::env::var("GROUND0").is_ok() {
                    setup.ground_from_reference = false;
                }
                if let Ok(k) = std::env::var("NOISE") {
                    setup.noise = setup.noise.scaled(k.parse().unwrap());
                }
                let mut best_track = f64::INFINITY;
                let mut best_sim = f64::INFINITY;
                let mut last = None;
                for r in 0..reps {
                    let errs: Vec<(String, i2s_biomech::imu::I2sError)> = std::env::var("ERR")
                        .ok()
                        .map(|e| {
                            let v: Vec<&str> = e.split(':').collect();
                            vec![(
                                v[0].to_string(),
                                i2s_biomech::imu::I2sError::from_degrees(
                                    v[1].parse().unwrap(),
                                    v[2].parse().unwrap(),
                                ),
                            )]
                        })
                        .unwrap_or_default();
                    let t = simulate_and_track(&data, &setup, &errs, 1 + r as u64).unwrap();
                    best_track = best_track.min(t.track_s);
                    best_sim = best_sim.min(t.simulate_s);
                    last = Some(t);
                }
                let t = last.unwrap();
                let n = t.samples as f64;
                println!(
                    "{} {} sensors, smoother {}: tracking {:.0} frames/s, simulation {:.0} frames/s (best of {reps}); health {}",
                    config.name(),
                    t.sensors.len(),
                    if smoother { "on " } else { "off" },
                    n / best_track,
                    n / best_sim,
                    serde_json::to_string(&t.health).unwrap()
                );
                let mut line = String::new();
                for &k in &dofs {
                    let mut ss = 0.0;
                    for (a, b) in t.q_filtered.iter().zip(reference) {
                        ss += (a[k] - b[k]).powi(2);
                    }
                    let rmse = (ss / reference.len() as f64).sqrt().to_degrees();
                    line.push_str(&format!(" {}={rmse:.2}", names[k]));
                }
                println!("  RMSE deg:{line}");
                let mut line = String::new();
                for &k in &dofs {
                    let d: f64 = t
                        .q_filtered
                        .iter()
                        .zip(reference)
                        .map(|(a, b)| a[k] - b[k])
                        .sum::<f64>()
                        / reference.len() as f64;
                    line.push_str(&format!(" {}={:.2}", names[k], d.to_degrees()));
                }
                println!("  mean offset deg:{line}");
                if std::env::var("SEGERR").is_ok() {
                    let mut line = String::new();
                    for b in [
                        "pelvis", "femur_r", "tibia_r", "talus_r", "calcn_r", "torso",
                    ] {
                        let bi = model.body_id(b).unwrap();
                        let mut acc = nalgebra::Vector3::zeros();
                        for (a, r) in t.q.iter().zip(reference) {
                            let pa = model.forward(a);
                            let pr = model.forward(r);
                            // error in the reference body frame
                            acc += (pr.body[bi].rotation.inverse() * pa.body[bi].rotation)
                                .scaled_axis();
                        }
                        acc /= reference.len() as f64;
                        line.push_str(&format!(
                            " {b}=[{:.1} {:.1} {:.1}]",
                            acc.x.to_degrees(),
                            acc.y.to_degrees(),
                            acc.z.to_degrees()
                        ));
                    }
                    println!("  mean segment rotation error (body x y z, deg):{line}");
                }
                if let Ok(d) = std::env::var("DOF") {
                    let k = model.coord_id(&d).unwrap();
                    let e: Vec<String> = t
                        .q_filtered
                        .iter()
                        .zip(reference)
                        .step_by(10)
                        .map(|(a, b)| format!("{:.1}", (a[k] - b[k]).to_degrees()))
                        .collect();
                    println!("  {d} error every 10 frames: {}", e.join(" "));
                }
            }
        }
    }
    // Same-run reference: one dynamics solve of the reference kinematics.
    let ds = i2s_biomech::dynamics::DynamicsSettings::default();
    let t0 = Instant::now();
    let r = data.solve(reference, &ds).unwrap();
    let dt = t0.elapsed().as_secs_f64();
    println!(
        "reference: dynamics (p = 3) {:.0} frames/s ({} frames)",
        r.frames.len() as f64 / dt,
        r.frames.len()
    );
}
