use super::*;

fn model() -> Model {
    Model::myoleg()
}

#[test]
fn parses_myoleg() {
    let m = model();
    let names = m.coord_names();
    assert_eq!(
        names,
        vec![
            "pelvis_tx",
            "pelvis_ty",
            "pelvis_tz",
            "pelvis_rotation",
            "pelvis_tilt",
            "pelvis_list",
            "lumbar_extension",
            "lumbar_bending",
            "lumbar_rotation",
            "hip_flexion_r",
            "hip_adduction_r",
            "hip_rotation_r",
            "knee_angle_r",
            "ankle_angle_r",
            "subtalar_angle_r",
            "hip_flexion_l",
            "hip_adduction_l",
            "hip_rotation_l",
            "knee_angle_l",
            "ankle_angle_l",
            "subtalar_angle_l",
        ]
    );
    assert_eq!(m.muscles.len(), 80);
    assert_eq!(m.tendons.len(), 80);
    assert_eq!(m.couplings.len(), 14);
    assert!(m.wrap_geoms.len() >= 40);
    let g = m.wrap_geom("Gmax1_at_pelvis_r_wrap").unwrap();
    assert_eq!(g.kind, WrapKind::Cylinder);
    assert!((g.radius - 0.04).abs() < 1e-12 && (g.half_length - 0.075).abs() < 1e-12);
    assert_eq!(
        m.wrap_geom("PS_at_brim_r_wrap").unwrap().kind,
        WrapKind::Sphere
    );
    let k = m.coord_id("knee_angle_r").unwrap();
    assert!((m.coords[k].range.1 - 2.0944).abs() < 1e-9);
    // Every tendon path element resolves.
    for t in &m.tendons {
        for e in &t.path {
            match e {
                PathElement::Site(s) => {
                    m.site(s).unwrap();
                }
                PathElement::Geom { geom, sidesite } => {
                    m.wrap_geom(geom).unwrap();
                    if let Some(s) = sidesite {
                        m.site(s).unwrap();
                    }
                }
            }
        }
    }
    let f0 = m
        .muscles
        .iter()
        .find(|x| x.name == "addlong_r")
        .unwrap()
        .f_max;
    assert!((f0 - 881.938).abs() < 1e-9);
}

#[test]
fn fk_zero_pose() {
    let m = model();
    let q = vec![0.0; m.nq()];
    let p = m.forward(&q);
    // Pelvis base rotation maps pelvis +y to lab +z and +z (right) to lab -y.
    let pel = p.body[m.body_id("pelvis").unwrap()];
    assert!((pel.rotation * Vector3::y() - Vector3::z()).norm() < 1e-5);
    assert!((pel.rotation * Vector3::z() + Vector3::y()).norm() < 1e-5);
    // Right hip centre: pelvis offset (-0.056276, -0.07849, 0.07726) → lab (x, -z, y).
    let hip = p.body[m.body_id("femur_r").unwrap()].translation.vector;
    assert!(
        (hip - Vector3::new(-0.056276, -0.07726, -0.07849)).norm() < 1e-5,
        "{hip}"
    );
    // Knee at 0: coupled translations at polycoef[0] (≈ 0); tibia below the femur.
    let tib = p.body[m.body_id("tibia_r").unwrap()].translation.vector;
    assert!(
        (tib - hip - Vector3::new(-4.6e-7, 0.00126526, -0.404425)).norm() < 1e-5,
        "{}",
        tib - hip
    );
}

#[test]
fn fk_known_pose_hip_flexion_and_translation() {
    let m = model();
    let mut q = vec![0.0; m.nq()];
    q[0] = 1.0;
    q[1] = 2.0;
    q[2] = 0.9;
    let hf = m.coord_id("hip_flexion_r").unwrap();
    q[hf] = std::f64::consts::FRAC_PI_2;
    let p = m.forward(&q);
    let hip = p.body[m.body_id("femur_r").unwrap()].translation.vector;
    assert!((hip - Vector3::new(1.0 - 0.056276, 2.0 - 0.07726, 0.9 - 0.07849)).norm() < 1e-5);
    // 90° hip flexion: the knee is in front of the hip at hip height.
    let knee = p.body[m.body_id("tibia_r").unwrap()].translation.vector;
    let d = knee - hip;
    assert!((d.x - 0.404425).abs() < 1e-4 && d.z.abs() < 1e-4, "{d}");
    // Yaw 90° about lab z turns pelvis anterior (+x) to +y.
    let mut q2 = vec![0.0; m.nq()];
    q2[3] = std::f64::consts::FRAC_PI_2;
    let p2 = m.forward(&q2);
    let r = p2.body[0].rotation;
    assert!((r * Vector3::x() - Vector3::y()).norm() < 1e-5);
}

#[test]
fn knee_coupling_moves_tibia() {
    let m = model();
    let mut q = vec![0.0; m.nq()];
    let k = m.coord_id("knee_angle_r").unwrap();
    q[k] = 1.0;
    let p = m.forward(&q);
    let j = m
        .joints
        .iter()
        .position(|j| j.name == "knee_angle_r_translation2")
        .unwrap();
    let (v, d) = m.joint_value(j, &q);
    let c = [
        7.69254e-11,
        0.00587971,
        -0.00125622,
        -2.61846e-06,
        6.24355e-07,
    ];
    assert!((v - c.iter().sum::<f64>()).abs() < 1e-15);
    assert!((d - (c[1] + 2.0 * c[2] + 3.0 * c[3] + 4.0 * c[4])).abs() < 1e-15);
    assert!(p.joint_dq[j] == d);
}

fn fd_check(m: &Model, q: &[f64], body: &str, local: Vector3<f64>) {
    let b = m.body_id(body).unwrap();
    let poses = m.forward(q);
    let jac = m.point_jacobian(&poses, b, &local);
    let h = 1e-6;
    for c in 0..m.nq() {
        let mut qp = q.to_vec();
        let mut qm = q.to_vec();
        qp[c] += h;
        qm[c] -= h;
        let fd = (m.point_world(&m.forward(&qp), b, &local)
            - m.point_world(&m.forward(&qm), b, &local))
            / (2.0 * h);
        let an = jac.column(c).into_owned();
        let scale = an.norm().max(fd.norm()).max(1e-3);
        assert!(
            (an - fd).norm() <= 1e-6 * scale + 1e-10,
            "{body} col {} ({}): {an} vs {fd}",
            c,
            m.coords[c].name
        );
    }
}

#[test]
fn point_jacobian_matches_finite_differences() {
    let m = model();
    let q: Vec<f64> = (0..m.nq())
        .map(|i| 0.3 * ((i as f64) * 1.7).sin() + 0.2)
        .collect();
    fd_check(&m, &q, "calcn_r", Vector3::new(0.1, 0.02, 0.03));
    fd_check(&m, &q, "calcn_l", Vector3::new(0.15, -0.01, -0.03));
    fd_check(&m, &q, "patella_r", Vector3::new(0.01, 0.02, 0.0));
    fd_check(&m, &q, HAT, Vector3::new(0.0, 0.4, 0.1));
    fd_check(&m, &q, "pelvis", Vector3::new(0.02, 0.0, 0.12));
}
