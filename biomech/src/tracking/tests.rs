use super::pipeline::{simulate_and_track, ImuSetup, Tracked};
use super::*;
use crate::imu::{self, Configuration, I2sError, SensorNoise};
use crate::testdata::bundled;

/// Joint coordinates the tracker is judged on.
const JOINT_DOFS: [&str; 6] = [
    "hip_flexion",
    "hip_adduction",
    "hip_rotation",
    "knee_angle",
    "ankle_angle",
    "subtalar_angle",
];

fn setup(config: Configuration) -> ImuSetup {
    ImuSetup::new(config, &crate::ik::IkSettings::default())
}

fn run(config: Configuration, errors: &[(&str, I2sError)], seed: u64) -> Tracked {
    let errs: Vec<(String, I2sError)> = errors.iter().map(|(n, e)| (n.to_string(), *e)).collect();
    simulate_and_track(bundled(), &setup(config), &errs, seed).unwrap()
}

/// Mean tracked − reference of coordinate `name`, degrees.
fn mean_offset(t: &Tracked, name: &str) -> f64 {
    let data = bundled();
    let k = data.reference.model.coord_id(name).unwrap();
    let r = &data.reference.ik.q_filtered;
    t.q_filtered
        .iter()
        .zip(r)
        .map(|(a, b)| a[k] - b[k])
        .sum::<f64>()
        .to_degrees()
        / r.len() as f64
}

fn rmse(t: &Tracked, name: &str) -> f64 {
    let data = bundled();
    let k = data.reference.model.coord_id(name).unwrap();
    let r = &data.reference.ik.q_filtered;
    (t.q_filtered
        .iter()
        .zip(r)
        .map(|(a, b)| (a[k] - b[k]).powi(2))
        .sum::<f64>()
        / r.len() as f64)
        .sqrt()
        .to_degrees()
}

/// Error-free placement with the MTi-1 noise on the bundled walk: every hip, knee,
/// ankle and subtalar DoF within 1° RMSE of the marker-based reference (after the
/// downstream 5 Hz filter, which alone costs up to 0.55° here: the reference is filtered
/// already), in both configurations; healthy tracks.
#[test]
fn error_free_track_is_within_one_degree() {
    for config in [Configuration::Anterior, Configuration::Lateral] {
        let t = run(config, &[], 11);
        assert!(!t.health.diverged, "{:?}", t.health);
        assert_eq!(t.sensors.len(), 8, "full-body trial: a HAT sensor too");
        for dof in JOINT_DOFS {
            for s in ["r", "l"] {
                let name = format!("{dof}_{s}");
                let e = rmse(&t, &name);
                assert!(e < 1.0, "{}: {name} RMSE {e:.2}°", config.name());
            }
        }
        assert!(t.health.contact_samples[0] > 50 && t.health.contact_samples[1] > 50);
    }
}

/// Thesis §4.2.3 on the bundled walk, 10° errors on the right shank sensor.
/// - θ_lat on an *anterior* sensor (about the anterior normal: a frontal-plane tilt the
///   knee hinge cannot take): knee flexion moves < 3°; its frontal-plane effect (hip
///   adduction, subtalar angle) stays below the lateral case's sagittal effect.
/// - θ_lat on a *lateral* sensor (about the lateral normal, nearly the knee and ankle
///   axes): the hinge cannot absorb it, knee flexion moves by 10 ± 2°. This needs the
///   soft knee position (`knee_position_sd_m`): with the tibia hung exactly on the femur
///   the tibia followed its sensor by a quarter (knee −4.6°, ankle −8.4°), because its
///   turn about the planted foot would move the knee, and with it femur and pelvis,
///   whose sensors see that (module doc, example `tracking_variants`).
/// - θ_seg on either sensor: knee flexion moves < 2°.
#[test]
fn shank_errors_reach_the_kinematics_as_the_thesis_found() {
    let lat = I2sError::from_degrees(0.0, 10.0);
    let seg = I2sError::from_degrees(10.0, 0.0);
    let a = run(Configuration::Anterior, &[("shank_r", lat)], 11);
    let l = run(Configuration::Lateral, &[("shank_r", lat)], 11);
    let (ak, aa, as_) = (
        mean_offset(&a, "knee_angle_r"),
        mean_offset(&a, "hip_adduction_r"),
        mean_offset(&a, "subtalar_angle_r"),
    );
    let (lk, la) = (
        mean_offset(&l, "knee_angle_r"),
        mean_offset(&l, "ankle_angle_r"),
    );
    println!(
        "anterior θ_lat 10°: knee {ak:.2}°, hip adduction {aa:.2}°, subtalar {as_:.2}°; lateral θ_lat 10°: knee {lk:.2}°, ankle {la:.2}°"
    );
    assert!(ak.abs() < 3.0, "anterior θ_lat: knee {ak:.2}°");
    assert!(
        (lk.abs() - 10.0).abs() <= 2.0,
        "lateral θ_lat: knee {lk:.2}°, ankle {la:.2}°"
    );
    assert!(aa.abs().max(as_.abs()) < lk.abs());
    for config in [Configuration::Anterior, Configuration::Lateral] {
        let t = run(config, &[("shank_r", seg)], 11);
        let k = mean_offset(&t, "knee_angle_r");
        println!("{} θ_seg 10°: knee {k:.2}°", config.name());
        assert!(k.abs() < 2.0, "{} θ_seg: knee {k:.2}°", config.name());
    }
}

/// The tracker's per-sample figures are stated at `TUNED_RATE_HZ` and scaled: the
/// bundled walk (100 Hz markers) resampled to 300 Hz IMUs tracks about as well as at
/// 100 Hz. Before the scaling its worst joint RMSE there was 8.4° (contact rows three
/// times as many per second, pinning the feet; contact NIS 10 against 0.04).
#[test]
fn the_tracker_is_tuned_per_second_not_per_sample() {
    let mut s = setup(Configuration::Anterior);
    s.rate_hz = Some(300.0);
    let t = simulate_and_track(bundled(), &s, &[], 11).unwrap();
    let base = run(Configuration::Anterior, &[], 11);
    assert!(!t.health.diverged, "{:?}", t.health);
    assert!(t.health.nis_contact < 1.0, "{:?}", t.health);
    for dof in JOINT_DOFS {
        for side in ["r", "l"] {
            let name = format!("{dof}_{side}");
            let e = rmse(&t, &name);
            assert!(
                e < 1.5,
                "300 Hz: {name} RMSE {e:.2}° (100 Hz {:.2}°)",
                rmse(&base, &name)
            );
        }
    }
    // The same share of samples at rest (the shortest rest is in seconds).
    for foot in 0..2 {
        let at = |t: &Tracked| t.health.contact_samples[foot] as f64 / t.samples as f64;
        assert!(
            (at(&t) - at(&base)).abs() < 0.02,
            "foot {foot}: {} vs {}",
            at(&t),
            at(&base)
        );
    }
}

/// The rate rules on their own: the default IMU rate (every marker frame a sample, at
/// least 200 Hz) and the shortest rest scaled from `TUNED_RATE_HZ`.
#[test]
fn the_default_imu_rate_and_the_rest_length_follow_the_rate() {
    use super::pipeline::default_imu_rate;
    for (markers, imu) in [
        (100.0, 200.0),
        (120.0, 240.0),
        (60.0, 240.0),
        (50.0, 200.0),
        (200.0, 200.0),
        (250.0, 250.0),
    ] {
        assert_eq!(default_imu_rate(markers), imu, "{markers} Hz markers");
    }
    let st = TrackerSettings::default();
    assert_eq!(
        contact_min_samples_at(&st, TUNED_RATE_HZ),
        st.contact_min_samples
    );
    assert_eq!(
        contact_min_samples_at(&st, 3.0 * TUNED_RATE_HZ),
        3 * st.contact_min_samples
    );
    assert_eq!(contact_min_samples_at(&st, 1.0), 1);
}

/// Same seed: bit-identical signals and tracked coordinates; another seed: other noise
/// and another track.
#[test]
fn tracking_is_deterministic_per_seed() {
    let a = run(Configuration::Lateral, &[], 5);
    let b = run(Configuration::Lateral, &[], 5);
    let c = run(Configuration::Lateral, &[], 6);
    assert_eq!(a.q, b.q);
    assert_eq!(a.q_filtered, b.q_filtered);
    assert_ne!(a.q, c.q);
}

/// TRIAD of exact static readings gives the sensor's orientation back.
#[test]
fn triad_recovers_a_static_orientation() {
    let r = UnitQuaternion::from_euler_angles(0.3, -0.7, 2.1);
    let acc = r.inverse() * Vector3::new(0.0, 0.0, GRAVITY);
    let mag = r.inverse() * magnetic_field();
    let got = triad([acc.x, acc.y, acc.z], [mag.x, mag.y, mag.z]).unwrap();
    assert!(got.angle_to(&r) < 1e-9);
    assert!(triad([0.0; 3], [1.0, 0.0, 0.0]).is_none());
}

/// Bad signals: a NaN names the sensor and sample; garbage (the accelerometers of the
/// wrong sensors) ends as a track with health, never a panic.
#[test]
fn bad_signals_are_errors_or_health() {
    let data = bundled();
    let model = &data.reference.model;
    let ms = imu::mounts(model, Configuration::Anterior, true).unwrap();
    let pl: Vec<Placement> = ms
        .iter()
        .map(|m| m.placement(I2sError::default()))
        .collect();
    let rate = data.trial.marker_rate_hz;
    let mut sig = imu::simulate(
        model,
        &data.reference.ik.q_filtered,
        rate,
        &pl,
        rate,
        &SensorNoise::xsens_mti1(),
        1,
    )
    .unwrap();
    let nq = model.nq();
    let s = TrackerSettings::default();
    let mut bad = sig.clone();
    bad.gyro[3][17][1] = f64::NAN;
    let e = track(model, &pl, &bad, &vec![false; nq], &vec![0.0; nq], &s)
        .unwrap_err()
        .to_string();
    assert!(e.contains("foot_r") && e.contains("sample 17"), "{e}");
    // Swap the thighs' and feet's signals: nothing fits, nothing panics.
    sig.acc.swap(1, 3);
    sig.gyro.swap(2, 6);
    let t = track(model, &pl, &sig, &vec![false; nq], &vec![0.0; nq], &s).unwrap();
    assert_eq!(t.q.len(), sig.n_samples());
    assert!(t.health.nis_inertial > 10.0, "{:?}", t.health);
    let mut no = s.clone();
    no.gyro_sd = -1.0;
    let e = track(model, &pl, &sig, &vec![false; nq], &vec![0.0; nq], &no)
        .unwrap_err()
        .to_string();
    assert!(e.contains("tracker.gyro_sd"), "{e}");
}

/// The measurement model at the true state reproduces noise-free signals: gyroscope and
/// accelerometer to 1e-9, the heading row exactly 0 (so the truth is a fixed point of the
/// filter).
#[test]
fn measurement_model_is_exact_at_the_truth() {
    let data = bundled();
    let model = &data.reference.model;
    let q = &data.reference.ik.q_filtered;
    let rate = data.trial.marker_rate_hz;
    let ms = imu::mounts(model, Configuration::Lateral, true).unwrap();
    let pl: Vec<Placement> = ms
        .iter()
        .map(|m| m.placement(I2sError::default()))
        .collect();
    let sig = imu::simulate(model, q, rate, &pl, rate, &SensorNoise::NONE, 1).unwrap();
    let idx: Vec<usize> = (0..model.nq()).collect();
    let ev = Evaluator::new(model, &pl, idx, ContactPoints::Centre).unwrap();
    let spline = crate::numeric::spline::TrajectorySpline::new(q, rate);
    for k in [0, 100, 250] {
        let st = spline.state(k);
        let (poses, motion) = ev.kinematics(&st.q, &st.qd, &st.qdd);
        let mag: Vec<Vector3<f64>> = (0..pl.len())
            .map(|i| Vector3::from(sig.mag[i][k]).normalize())
            .collect();
        let p = ev.predict(&poses, &motion, &mag);
        for i in 0..pl.len() {
            assert!(
                (p.gyro[i] - Vector3::from(sig.gyro[i][k])).norm() < 1e-9,
                "{k} {i}"
            );
            assert!(
                (p.acc[i] - Vector3::from(sig.acc[i][k])).norm() < 1e-9,
                "{k} {i}"
            );
            let want = magnetic_field().y.atan2(magnetic_field().x);
            assert!(
                wrap(want - p.heading[i]).abs() < 1e-12,
                "{k} {i} {}",
                p.heading[i]
            );
        }
    }
}

/// The analytic sensor rows ([`Evaluator::sensor_rows`]) against forward differences
/// (ε = 1e-6) of the measurement model, the rows the tracker used to compute: every
/// sensor of the full-body set on the soft-joint model, at four states of the bundled
/// walk with the extra DoFs moving too (so the coupled knee, the slides, the lumbar and
/// the added hinges are all off zero and moving). Every block (gyroscope, accelerometer
/// or heading rows over the q, q̇ or q̈ columns) within 1e-4 of the differences, relative
/// to the block's largest entry (at least 1); the truncation error of the differences
/// alone is about 1e-6 here.
#[test]
fn analytic_sensor_rows_match_forward_differences() {
    let data = bundled();
    let (model, extra) = with_extra_dofs(&data.reference.model, false).unwrap();
    let rate = data.trial.marker_rate_hz;
    let ms = imu::mounts(&model, Configuration::Lateral, true).unwrap();
    let pl: Vec<Placement> = ms
        .iter()
        .map(|m| m.placement(I2sError::default()))
        .collect();
    let traj: Vec<Vec<f64>> = data
        .reference
        .ik
        .q_filtered
        .iter()
        .enumerate()
        .map(|(k, q)| {
            let mut q = q.clone();
            q.resize(model.nq(), 0.0);
            for (a, &c) in extra.iter().enumerate() {
                q[c] = 0.1 * (6.0 * k as f64 / rate + a as f64).sin();
            }
            q
        })
        .collect();
    let spline = crate::numeric::spline::TrajectorySpline::new(&traj, rate);
    let idx: Vec<usize> = (0..model.nq()).collect();
    let ev = Evaluator::new(&model, &pl, idx, ContactPoints::Centre).unwrap();
    let field = magnetic_field();
    let eps = 1e-6;
    let mut worst = 0.0f64;
    for k in [20, 100, 180, 250] {
        let st = spline.state(k);
        let (q, qd, qdd) = (st.q.clone(), st.qd.clone(), st.qdd.clone());
        let poses = model.forward(&q);
        // The field as each sensor reads it, turned 0.3 rad off north.
        let off = UnitQuaternion::from_euler_angles(0.0, 0.0, 0.3);
        let mag: Vec<Vector3<f64>> = pl
            .iter()
            .map(|p| (poses.body[p.body].rotation * p.rot).inverse() * (off * field))
            .collect();
        let predict = |q: &[f64], qd: &[f64], qdd: &[f64]| {
            let (poses, motion) = ev.kinematics(q, qd, qdd);
            ev.predict(&poses, &motion, &mag)
        };
        let base = predict(&q, &qd, &qdd);
        let tw = ev.twists(&poses, &q, &qd, &qdd);
        for s in 0..pl.len() {
            let h = ev.sensor_rows(s, &poses, &tw, &mag[s]);
            let chain = &ev.chain[s];
            let nc = chain.len();
            let mut num = DMatrix::zeros(7, 3 * nc);
            for (a, &i) in chain.iter().enumerate() {
                for block in 0..3 {
                    let (mut q, mut qd, mut qdd) = (q.clone(), qd.clone(), qdd.clone());
                    [&mut q, &mut qd, &mut qdd][block][i] += eps;
                    let p = predict(&q, &qd, &qdd);
                    let col = block * nc + a;
                    for r in 0..3 {
                        num[(r, col)] = (p.gyro[s][r] - base.gyro[s][r]) / eps;
                        num[(3 + r, col)] = (p.acc[s][r] - base.acc[s][r]) / eps;
                    }
                    num[(6, col)] = wrap(p.heading[s] - base.heading[s]) / eps;
                }
            }
            for (rows, name) in [
                (0..3, "gyroscope"),
                (3..6, "accelerometer"),
                (6..7, "heading"),
            ] {
                for block in 0..3 {
                    let cols = block * nc..(block + 1) * nc;
                    let a = h.view((rows.start, cols.start), (rows.len(), nc));
                    let b = num.view((rows.start, cols.start), (rows.len(), nc));
                    let scale = b.amax().max(1.0);
                    let err = (a - b).amax() / scale;
                    worst = worst.max(err);
                    assert!(
                        err < 1e-4,
                        "sample {k}, sensor {}, {name} over the {} columns: relative error {err:.2e}\nanalytic {a:.5}\nnumeric {b:.5}",
                        pl[s].name,
                        ["q", "q̇", "q̈"][block]
                    );
                }
            }
        }
    }
    println!("largest relative difference {worst:.2e}");
}
