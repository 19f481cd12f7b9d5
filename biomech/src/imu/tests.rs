use super::*;
use crate::model::Model;
use nalgebra::Vector3;

fn mount<'a>(ms: &'a [Mount], name: &str) -> &'a Mount {
    ms.iter().find(|m| m.name == name).unwrap()
}

/// A segment spinning at a constant rate about the lab vertical reads that rate on
/// every gyroscope axis combination: ‖y_ω‖ = ω and y_ω = R_SWᵀ (0, 0, ω). Tolerance 1e-9.
#[test]
fn spinning_segment_reads_its_rate() {
    let model = Model::myoleg();
    let rate = 100.0;
    let w = 2.5; // rad/s
    let ir = model.coord_id("pelvis_rotation").unwrap();
    let q: Vec<Vec<f64>> = (0..50)
        .map(|i| {
            let mut q = vec![0.0; model.nq()];
            q[ir] = w * i as f64 / rate;
            q
        })
        .collect();
    let ms = mounts(&model, Configuration::Anterior, true).unwrap();
    let pl: Vec<Placement> = ms
        .iter()
        .map(|m| m.placement(I2sError::default()))
        .collect();
    let s = simulate(&model, &q, rate, &pl, rate, &SensorNoise::NONE, 1).unwrap();
    for (i, p) in pl.iter().enumerate() {
        for (k, g) in s.gyro[i].iter().enumerate() {
            let poses = model.forward(&q[k]);
            let rsw = poses.body[p.body].rotation * p.rot;
            let want = rsw.inverse() * Vector3::new(0.0, 0.0, w);
            let got = Vector3::from(*g);
            assert!(
                (got - want).norm() < 1e-9,
                "{} {k}: {got:?} {want:?}",
                p.name
            );
            assert!((got.norm() - w).abs() < 1e-9);
        }
    }
}

/// A static body: the accelerometer reads the gravity reaction (0, 0, +9.81) rotated
/// into the sensor frame, and the gyroscope zero. Tolerance 1e-9.
#[test]
fn static_segment_reads_gravity_reaction() {
    let model = Model::myoleg();
    let mut q0 = vec![0.0; model.nq()];
    for (k, c) in model.coords.iter().enumerate() {
        if c.range.0.is_finite() && c.range.1.is_finite() {
            q0[k] = 0.3 * c.range.0 + 0.7 * c.range.1;
        }
    }
    let q = vec![q0.clone(); 10];
    let ms = mounts(&model, Configuration::Lateral, true).unwrap();
    let pl: Vec<Placement> = ms
        .iter()
        .map(|m| m.placement(I2sError::from_degrees(7.0, -5.0)))
        .collect();
    let s = simulate(&model, &q, 100.0, &pl, 100.0, &SensorNoise::NONE, 1).unwrap();
    let poses = model.forward(&q0);
    for (i, p) in pl.iter().enumerate() {
        let rsw = poses.body[p.body].rotation * p.rot;
        let want = rsw.inverse() * Vector3::new(0.0, 0.0, GRAVITY);
        for k in 0..10 {
            assert!(
                (Vector3::from(s.acc[i][k]) - want).norm() < 1e-9,
                "{}",
                p.name
            );
            assert!(Vector3::from(s.gyro[i][k]).norm() < 1e-12);
        }
    }
}

/// Zero noise and zero error: the gyroscope, integrated with RK4 (2 ms steps on the
/// 1 kHz signal), reproduces the reference orientation of every sensor over the whole
/// bundled walk to 1e-6 rad.
#[test]
fn integrated_gyroscope_reproduces_the_reference_orientation() {
    let data = crate::testdata::bundled();
    let model = &data.reference.model;
    let q = &data.reference.ik.q_filtered;
    let rate = data.trial.marker_rate_hz;
    let ms = mounts(model, Configuration::Anterior, true).unwrap();
    let pl: Vec<Placement> = ms
        .iter()
        .map(|m| m.placement(I2sError::default()))
        .collect();
    let fs = 1000.0;
    let s = simulate(model, q, rate, &pl, fs, &SensorNoise::NONE, 1).unwrap();
    let spline = TrajectorySpline::new(q, rate);
    let orient = |t: f64, p: &Placement| {
        let poses = model.forward(&spline.state_at(t).q);
        poses.body[p.body].rotation * p.rot
    };
    // q̇ = ½ q ⊗ (0, ω): RK4 with ω at t, t + h/2, t + h (samples k, k+1, k+2).
    let deriv = |r: &nalgebra::Quaternion<f64>, w: [f64; 3]| {
        r * nalgebra::Quaternion::new(0.0, w[0], w[1], w[2]) * 0.5
    };
    let h = 2.0 / fs;
    let mut worst: f64 = 0.0;
    for (i, p) in pl.iter().enumerate() {
        let g = &s.gyro[i];
        let mut r = *orient(0.0, p).quaternion();
        let mut k = 0;
        while k + 2 < g.len() {
            let k1 = deriv(&r, g[k]);
            let k2 = deriv(&(r + k1 * (h / 2.0)), g[k + 1]);
            let k3 = deriv(&(r + k2 * (h / 2.0)), g[k + 1]);
            let k4 = deriv(&(r + k3 * h), g[k + 2]);
            r += (k1 + k2 * 2.0 + k3 * 2.0 + k4) * (h / 6.0);
            k += 2;
            let got = UnitQuaternion::from_quaternion(r);
            let want = orient(k as f64 / fs, p);
            worst = worst.max(got.angle_to(&want));
        }
    }
    assert!(worst < 1e-6, "worst orientation error {worst:e} rad");
}

/// θ_lat = 90° on a lateral right-thigh sensor: x_s (superior) → posterior,
/// y_s (posterior) → inferior, z_s (lateral) unchanged; the position stays.
#[test]
fn lateral_thigh_theta_lat_90_maps_axes() {
    let model = Model::myoleg();
    let ms = mounts(&model, Configuration::Lateral, false).unwrap();
    let m = mount(&ms, "thigh_r");
    let nom = m.placement(I2sError::default());
    let r0 = nom.rot.to_rotation_matrix();
    // Nominal: x superior (along knee → hip), z lateral (+z), y = z × x posterior.
    assert!(r0.matrix().column(0).dot(&Vector3::y()) > 0.99);
    assert!(r0.matrix().column(2).dot(&Vector3::z()) > 0.99);
    assert!(r0.matrix().column(1).dot(&-Vector3::x()) > 0.99);
    let p = m.placement(I2sError::from_degrees(0.0, 90.0));
    let r = p.rot.to_rotation_matrix();
    let (x, y, z) = (
        r0.matrix().column(0),
        r0.matrix().column(1),
        r0.matrix().column(2),
    );
    assert!(
        (r.matrix().column(0) - y).norm() < 1e-12,
        "x_s → old y_s (posterior)"
    );
    assert!(
        (r.matrix().column(1) + x).norm() < 1e-12,
        "y_s → −old x_s (inferior)"
    );
    assert!((r.matrix().column(2) - z).norm() < 1e-12, "z_s unchanged");
    assert!((p.pos - nom.pos).norm() < 1e-15);
    assert!(r.matrix().column(0).dot(&-Vector3::x()) > 0.99);
    assert!(r.matrix().column(1).dot(&-Vector3::y()) > 0.99);
}

/// θ_seg carries the sensor around the bone axis: it stays at its radius from the axis,
/// at the same height along it, turned by θ_seg about it, with its normal pointing away
/// from the axis (it turns with the surface). Every mount, both configurations.
#[test]
fn theta_seg_moves_the_sensor_around_the_limb() {
    let model = Model::myoleg();
    for cfg in [Configuration::Anterior, Configuration::Lateral] {
        for m in mounts(&model, cfg, true).unwrap() {
            let nom = m.placement(I2sError::default());
            let p = m.placement(I2sError::from_degrees(12.0, 0.0));
            let u = m.axis.into_inner();
            let d0 = nom.pos - m.axis_point;
            let d = p.pos - m.axis_point;
            assert!((d.norm() - m.radius).abs() < 1e-12, "{}", m.name);
            assert!(d.dot(&u).abs() < 1e-12, "{}", m.name);
            if m.radius > 0.0 {
                let ang = d0.cross(&d).dot(&u).atan2(d0.dot(&d));
                assert!((ang - 12f64.to_radians()).abs() < 1e-12, "{} {ang}", m.name);
                let z = p.rot * Vector3::z();
                assert!((z - d / m.radius).norm() < 1e-12, "{}", m.name);
            }
            let x = p.rot * Vector3::x();
            assert!((x - u).norm() < 1e-12, "segment axis kept: {}", m.name);
        }
    }
}

/// The left side mirrors the right: lateral normals point outwards on both.
#[test]
fn lateral_normals_point_outwards() {
    let model = Model::myoleg();
    let ms = mounts(&model, Configuration::Lateral, false).unwrap();
    for s in ["thigh", "shank", "foot"] {
        assert!(mount(&ms, &format!("{s}_r")).normal.z > 0.95);
        assert!(mount(&ms, &format!("{s}_l")).normal.z < -0.95);
    }
    assert_eq!(ms.len(), 7);
    assert_eq!(
        mounts(&model, Configuration::Lateral, true).unwrap().len(),
        8
    );
}

/// Same seed, bit-identical signals; another seed, other noise; the noise has the
/// datasheet's per-sample standard deviation (±10 % over 3 × 2,000 samples).
#[test]
fn noise_is_seeded_and_sized() {
    let model = Model::myoleg();
    let q = vec![vec![0.0; model.nq()]; 2000];
    let ms = mounts(&model, Configuration::Anterior, false).unwrap();
    let pl: Vec<Placement> = ms
        .iter()
        .map(|m| m.placement(I2sError::default()))
        .collect();
    let n = SensorNoise::xsens_mti1();
    let a = simulate(&model, &q, 100.0, &pl, 100.0, &n, 7).unwrap();
    let b = simulate(&model, &q, 100.0, &pl, 100.0, &n, 7).unwrap();
    let c = simulate(&model, &q, 100.0, &pl, 100.0, &n, 8).unwrap();
    assert_eq!(a, b);
    assert_ne!(a.gyro, c.gyro);
    let clean = simulate(&model, &q, 100.0, &pl, 100.0, &SensorNoise::NONE, 7).unwrap();
    let mut ss = 0.0;
    let mut cnt = 0.0;
    for (x, y) in a.gyro[1].iter().zip(&clean.gyro[1]) {
        for k in 0..3 {
            ss += (x[k] - y[k]).powi(2);
            cnt += 1.0;
        }
    }
    let sd = (ss / cnt).sqrt();
    let want = n.gyro.sample_sd(100.0);
    assert!((sd / want - 1.0).abs() < 0.1, "{sd} vs {want}");
}
