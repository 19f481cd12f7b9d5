use super::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn setup() -> (Model, MuscleSet) {
    let model = Model::myoleg();
    let set = MuscleSet::myoleg(&model).expect("bundled tendons and muscles parse");
    (model, set)
}

/// A configuration with every coordinate uniform in its range (±0.5 m / rad where the
/// range is unbounded: pelvis pose).
fn random_q(model: &Model, rng: &mut ChaCha8Rng) -> Vec<f64> {
    model
        .coords
        .iter()
        .map(|c| {
            let (lo, hi) = c.range;
            let lo = if lo.is_finite() { lo } else { -0.5 };
            let hi = if hi.is_finite() { hi } else { 0.5 };
            rng.gen_range(lo..=hi)
        })
        .collect()
}

fn q_with(model: &Model, set: &[(&str, f64)]) -> Vec<f64> {
    let mut q = vec![0.0; model.nq()];
    for (name, v) in set {
        q[model.coord_id(name).unwrap()] = *v;
    }
    q
}

/// Moment arm (m) of `muscle` about `coord` at `q`.
fn arm(model: &Model, set: &MuscleSet, q: &[f64], muscle: &str, coord: &str) -> f64 {
    let poses = model.forward(q);
    let (_, r) = set.lengths_and_moment_arms(model, &poses, q);
    r[(
        set.muscle_id(muscle).unwrap(),
        model.coord_id(coord).unwrap(),
    )]
}

/// Lengths and moment arms equal MuJoCo's own `ten_length` / `ten_J` (see
/// `mujoco_reference.rs` for how they were produced) to 1e-12 m and 1e-12 m/rad: this
/// checks the wrapping rules, the model's kinematics and knee couplings, and the
/// moment-arm derivation together against the reference implementation.
#[test]
fn matches_mujoco_reference() {
    use super::mujoco_reference::{COORDS, LENGTHS, MOMENT_ARMS, POSES};
    let (model, set) = setup();
    let cols: Vec<usize> = COORDS.iter().map(|c| model.coord_id(c).unwrap()).collect();
    let mut wraps = 0;
    for (p, pose) in POSES.iter().enumerate() {
        let mut q = vec![0.0; model.nq()];
        for (&c, &v) in cols.iter().zip(pose) {
            q[c] = v;
        }
        let poses = model.forward(&q);
        let (l, r, paths) = set.evaluate(&model, &poses);
        wraps += paths
            .iter()
            .filter(|x| {
                x.branches[0]
                    .points
                    .iter()
                    .any(|x| matches!(x.kind, PointKind::WrapStart { .. }))
            })
            .count();
        for (name, expect) in LENGTHS[p] {
            let i = set.muscle_id(name).unwrap();
            assert!(
                (l[i] - expect).abs() < 1e-12,
                "pose {p} {name}: {} vs MuJoCo {expect}",
                l[i]
            );
        }
        for (name, expect) in MOMENT_ARMS[p] {
            let i = set.muscle_id(name).unwrap();
            for (k, &c) in cols.iter().enumerate() {
                let got = r[(i, c)];
                assert!(
                    (got - expect[k]).abs() < 1e-12,
                    "pose {p} {name} / {}: {got} vs MuJoCo {}",
                    COORDS[k],
                    expect[k]
                );
            }
        }
    }
    assert!(wraps >= 20, "reference poses exercise only {wraps} wraps");
}

#[test]
fn parses_bundled_myoleg() {
    let (_, set) = setup();
    assert_eq!(set.len(), 80);
    assert_eq!(set.tendons.len(), 80);
    let m = &set.muscles[set.muscle_id("addlong_r").unwrap()];
    assert_eq!(set.tendons[m.tendon].name, "addlong_r_tendon");
    assert!((m.f0 - 881.938).abs() < 1e-9);
    // L0 = (0.301499 - 0.170925) / (1.56839 - 0.361607)
    let l0 = m.optimal_length().unwrap();
    assert!((l0 - 0.130574 / 1.206783).abs() < 1e-9, "L0 = {l0}");
    let vasmed = &set.muscles[set.muscle_id("vasmed_l").unwrap()];
    assert!((vasmed.f0 - 2422.17).abs() < 1e-9);
    // 36 wrap elements, all with side sites; every muscle F0 in a plausible range.
    let wraps: usize = set
        .tendons
        .iter()
        .flat_map(|t| &t.elements)
        .filter(|e| matches!(e, PathElement::Geom { side: Some(_), .. }))
        .count();
    assert_eq!(wraps, 36);
    assert!(set.f0().iter().all(|&f| (100.0..6000.0).contains(&f)));
}

#[test]
fn parse_errors_name_file_and_element() {
    let model = Model::myoleg();
    let muscles = XmlSource {
        name: "m.xml",
        text: r#"<mujoco><actuator><general name="a" tendon="t" gainprm="1 2 300 1 0 1 10 1 1.4 0"/></actuator></mujoco>"#,
    };
    let bad_site = XmlSource {
        name: "t.xml",
        text: r#"<mujoco><tendon><spatial name="t"><site site="soleus_r-P1"/><site site="nope"/></spatial></tendon></mujoco>"#,
    };
    let e = MuscleSet::from_xml(&model, bad_site, muscles)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("t.xml") && e.contains("spatial name=\"t\"") && e.contains("\"nope\""),
        "{e}"
    );

    let geom_at_end = XmlSource {
        name: "t.xml",
        text: r#"<mujoco><tendon><spatial name="t"><site site="soleus_r-P1"/><site site="soleus_r-P2"/>
            <geom geom="KnExt_at_fem_r_wrap"/></spatial></tendon></mujoco>"#,
    };
    let e = MuscleSet::from_xml(&model, geom_at_end, muscles)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("t.xml") && e.contains("between two sites"),
        "{e}"
    );

    let good = XmlSource {
        name: "t.xml",
        text: r#"<mujoco><tendon><spatial name="t"><site site="soleus_r-P1"/><site site="soleus_r-P2"/></spatial></tendon></mujoco>"#,
    };
    let no_tendon = XmlSource {
        name: "m.xml",
        text: r#"<mujoco><actuator><general name="a" gainprm="1 2 300 1 0 1 10 1 1.4 0"/></actuator></mujoco>"#,
    };
    let e = MuscleSet::from_xml(&model, good, no_tendon)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("m.xml") && e.contains("<general name=\"a\">"),
        "{e}"
    );

    let auto_force = XmlSource {
        name: "m.xml",
        text: r#"<mujoco><actuator><muscle name="b" tendon="t"/></actuator></mujoco>"#,
    };
    let e = MuscleSet::from_xml(&model, good, auto_force)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("<muscle name=\"b\">") && e.contains("automatic"),
        "{e}"
    );

    // <muscle> with force= gives F0; the straight two-site path has the site distance.
    let muscle_elem = XmlSource {
        name: "m.xml",
        text: r#"<mujoco><actuator><muscle name="b" tendon="t" force="1234.5" lengthrange="0.2 0.3"/></actuator></mujoco>"#,
    };
    let set = MuscleSet::from_xml(&model, good, muscle_elem).unwrap();
    assert_eq!(set.muscles[0].f0, 1234.5);
    assert_eq!(set.muscles[0].params.range, [0.75, 1.05]);
    let q = vec![0.0; model.nq()];
    let poses = model.forward(&q);
    let s0 = model.site("soleus_r-P1").unwrap();
    let s1 = model.site("soleus_r-P2").unwrap();
    let d = (poses.body[s0.body] * Point3::from(s0.pos)
        - poses.body[s1.body] * Point3::from(s1.pos))
    .norm();
    assert!((set.lengths(&model, &poses)[0] - d).abs() < 1e-15);
}

#[test]
fn pulley_divides_later_branches() {
    let model = Model::myoleg();
    let tendon = XmlSource {
        name: "t.xml",
        text: r#"<mujoco><tendon><spatial name="t">
            <site site="soleus_r-P1"/><site site="soleus_r-P2"/>
            <pulley divisor="2"/>
            <site site="tibant_r-P1"/><site site="tibant_r-P4"/>
        </spatial></tendon></mujoco>"#,
    };
    let muscle = XmlSource {
        name: "m.xml",
        text: r#"<mujoco><actuator><muscle name="b" tendon="t" force="100"/></actuator></mujoco>"#,
    };
    let set = MuscleSet::from_xml(&model, tendon, muscle).unwrap();
    let q = q_with(&model, &[("ankle_angle_r", 0.2), ("knee_angle_r", 0.5)]);
    let poses = model.forward(&q);
    let pt = |n: &str| {
        let s = model.site(n).unwrap();
        poses.body[s.body] * Point3::from(s.pos)
    };
    let expect = (pt("soleus_r-P1") - pt("soleus_r-P2")).norm()
        + 0.5 * (pt("tibant_r-P1") - pt("tibant_r-P4")).norm();
    let (l, r) = set.lengths_and_moment_arms(&model, &poses, &q);
    assert!((l[0] - expect).abs() < 1e-15);
    let paths = set.paths(&model, &poses);
    assert_eq!(paths[0].branches.len(), 2);
    assert_eq!(paths[0].branches[1].divisor, 2.0);
    // Gradient through the pulley matches finite differences.
    let k = model.coord_id("ankle_angle_r").unwrap();
    let h = 1e-6;
    let mut qp = q.clone();
    qp[k] += h;
    let mut qm = q.clone();
    qm[k] -= h;
    let fd = -(set.lengths(&model, &model.forward(&qp))[0]
        - set.lengths(&model, &model.forward(&qm))[0])
        / (2.0 * h);
    assert!((fd - r[(0, k)]).abs() < 1e-8, "{fd} vs {}", r[(0, k)]);
}

/// The central claim of the module docs: analytic moment arms equal central finite
/// differences of the path length, for all 80 muscles and all coordinates, over random
/// poses within the joint ranges. Tolerance 1e-6 m/rad absolute; step 1e-6 rad (the
/// truncation error is ~1e-13, round-off ~1e-10).
#[test]
fn moment_arms_match_finite_differences() {
    let (model, set) = setup();
    let mut rng = ChaCha8Rng::seed_from_u64(20_260_612);
    let h = 1e-6;
    let nq = model.nq();
    let mut worst: (f64, String) = (0.0, String::new());
    let mut wrapped = 0usize;
    for _ in 0..40 {
        let q = random_q(&model, &mut rng);
        let poses = model.forward(&q);
        let (l, r, paths) = set.evaluate(&model, &poses);
        wrapped += paths
            .iter()
            .filter(|p| {
                p.branches[0]
                    .points
                    .iter()
                    .any(|x| matches!(x.kind, PointKind::WrapStart { .. }))
            })
            .count();
        assert_eq!(l, set.lengths(&model, &poses));
        for k in 0..nq {
            let mut qp = q.clone();
            qp[k] += h;
            let mut qm = q.clone();
            qm[k] -= h;
            let lp = set.lengths(&model, &model.forward(&qp));
            let lm = set.lengths(&model, &model.forward(&qm));
            for i in 0..set.len() {
                let fd = -(lp[i] - lm[i]) / (2.0 * h);
                let err = (fd - r[(i, k)]).abs();
                if err > worst.0 {
                    worst = (
                        err,
                        format!(
                            "{} / {} at q = {q:?}",
                            set.muscles[i].name, model.coords[k].name
                        ),
                    );
                }
            }
        }
    }
    eprintln!(
        "worst |fd − analytic| = {:e} ({}); {wrapped} wrapped paths",
        worst.0, worst.1
    );
    assert!(
        worst.0 < 1e-6,
        "worst |fd − analytic| = {:e} for {}",
        worst.0,
        worst.1
    );
    // The sample exercised wrapping (not only straight paths).
    assert!(wrapped > 100, "only {wrapped} wrapped paths");
}

#[test]
fn rigid_motion_and_lumbar_do_not_change_lengths() {
    // Pelvis translation/rotation moves everything rigidly, and no muscle crosses the
    // lumbar joint: those moment-arm columns are zero.
    let (model, set) = setup();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for _ in 0..5 {
        let q = random_q(&model, &mut rng);
        let poses = model.forward(&q);
        let (_, r) = set.lengths_and_moment_arms(&model, &poses, &q);
        for name in [
            "pelvis_tx",
            "pelvis_ty",
            "pelvis_tz",
            "pelvis_rotation",
            "pelvis_tilt",
            "pelvis_list",
            "lumbar_extension",
            "lumbar_bending",
            "lumbar_rotation",
        ] {
            let k = model.coord_id(name).unwrap();
            let m = r.column(k).amax();
            assert!(m < 1e-12, "{name}: max |r| = {m:e}");
        }
    }
}

#[test]
fn vasti_extend_the_knee_3_to_6_cm_near_full_extension() {
    let (model, set) = setup();
    for deg in [0.0f64, 5.0, 10.0] {
        let q = q_with(
            &model,
            &[
                ("knee_angle_r", deg.to_radians()),
                ("knee_angle_l", deg.to_radians()),
            ],
        );
        for m in [
            "vasmed_r", "vasint_r", "vaslat_r", "vasmed_l", "vasint_l", "vaslat_l",
        ] {
            let side = &m[m.len() - 1..];
            let r = arm(&model, &set, &q, m, &format!("knee_angle_{side}"));
            // Knee flexion is positive: an extensor has r < 0.
            assert!((-0.06..=-0.03).contains(&r), "{m} at {deg}°: {r}");
        }
    }
}

#[test]
fn soleus_plantarflexes_3_to_6_cm_at_neutral() {
    let (model, set) = setup();
    let q = vec![0.0; model.nq()];
    for (m, c) in [("soleus_r", "ankle_angle_r"), ("soleus_l", "ankle_angle_l")] {
        let r = arm(&model, &set, &q, m, c);
        // Dorsiflexion is positive: a plantarflexor has r < 0.
        assert!((-0.06..=-0.03).contains(&r), "{m}: {r}");
        // Soleus crosses only the ankle complex: no knee moment arm.
        let rk = arm(&model, &set, &q, m, &c.replace("ankle", "knee"));
        assert!(rk.abs() < 1e-12, "{m} knee: {rk}");
    }
}

#[test]
fn published_signs_hip_knee_ankle() {
    let (model, set) = setup();
    let q = vec![0.0; model.nq()];
    let a = |m: &str, c: &str| arm(&model, &set, &q, m, c);
    // Gluteus maximus: hip extensor (hip flexion +), 2–8 cm at neutral.
    for m in ["glmax1_r", "glmax2_r", "glmax3_r"] {
        let r = a(m, "hip_flexion_r");
        assert!((-0.08..=-0.02).contains(&r), "{m}: {r}");
    }
    // Iliacus, psoas: hip flexors at neutral, 3–7 cm for the iliacus; the psoas is
    // smaller here (~1.9 cm) because MyoLeg disables its pelvic-brim wrap
    // (`PS_at_brim` is commented out in the tendon file), so 1.5–7 cm.
    let r = a("iliacus_r", "hip_flexion_r");
    assert!((0.03..=0.07).contains(&r), "iliacus_r: {r}");
    let r = a("psoas_r", "hip_flexion_r");
    assert!((0.015..=0.07).contains(&r), "psoas_r: {r}");
    // Tibialis anterior: dorsiflexor, 2–6 cm at neutral.
    let r = a("tibant_r", "ankle_angle_r");
    assert!((0.02..=0.06).contains(&r), "tibant_r: {r}");
    // Gastrocnemii: plantarflexors at the ankle.
    for m in ["gasmed_r", "gaslat_r"] {
        let r = a(m, "ankle_angle_r");
        assert!((-0.06..=-0.03).contains(&r), "{m}: {r}");
    }
    // Hamstrings and gastrocnemii flex the knee (r > 0 with flexion +) at 30°, and the
    // biarticular hamstrings extend the hip.
    let q30 = q_with(&model, &[("knee_angle_r", 30f64.to_radians())]);
    for m in [
        "semimem_r",
        "semiten_r",
        "bflh_r",
        "bfsh_r",
        "gasmed_r",
        "gaslat_r",
    ] {
        let r = arm(&model, &set, &q30, m, "knee_angle_r");
        assert!((0.01..=0.07).contains(&r), "{m} knee: {r}");
    }
    for m in ["semimem_r", "semiten_r", "bflh_r"] {
        let r = a(m, "hip_flexion_r");
        assert!((-0.09..=-0.03).contains(&r), "{m} hip: {r}");
    }
    // Rectus femoris: hip flexor and knee extensor.
    assert!(a("recfem_r", "hip_flexion_r") > 0.02);
    assert!(a("recfem_r", "knee_angle_r") < -0.02);
}

#[test]
fn left_and_right_are_mirror_images() {
    // Same q on both sides is a mirrored pose (MyoLeg mirrors the left axes), so the
    // sagittal moment arms of r/l muscle pairs agree. The iliacus side sites are not
    // mirror images in the file, so it is left out.
    let (model, set) = setup();
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    for _ in 0..5 {
        let mut q = random_q(&model, &mut rng);
        for c in [
            "hip_flexion",
            "knee_angle",
            "ankle_angle",
            "hip_adduction",
            "hip_rotation",
            "subtalar_angle",
        ] {
            q[model.coord_id(&format!("{c}_l")).unwrap()] =
                q[model.coord_id(&format!("{c}_r")).unwrap()];
        }
        let poses = model.forward(&q);
        let (l, r) = set.lengths_and_moment_arms(&model, &poses, &q);
        for (i, m) in set.muscles.iter().enumerate() {
            let Some(base) = m.name.strip_suffix("_r") else {
                continue;
            };
            if base == "iliacus" {
                continue;
            }
            let j = set.muscle_id(&format!("{base}_l")).unwrap();
            assert!(
                (l[i] - l[j]).abs() < 1e-5,
                "{base} length {} vs {}",
                l[i],
                l[j]
            );
            for c in ["hip_flexion", "knee_angle", "ankle_angle"] {
                let kr = model.coord_id(&format!("{c}_r")).unwrap();
                let kl = model.coord_id(&format!("{c}_l")).unwrap();
                assert!(
                    (r[(i, kr)] - r[(j, kl)]).abs() < 1e-4,
                    "{base} {c}: {} vs {}",
                    r[(i, kr)],
                    r[(j, kl)]
                );
            }
        }
    }
}

#[test]
fn knee_extensor_wraps_in_flexion() {
    // KnExt_at_fem wrap is active for the vasti in deep knee flexion (110°; it engages
    // between 90° and 100°) and the path then goes through two tangent points on the femur.
    let (model, set) = setup();
    let q = q_with(&model, &[("knee_angle_r", 110f64.to_radians())]);
    let poses = model.forward(&q);
    let paths = set.paths(&model, &poses);
    let femur = model.body_id("femur_r").unwrap();
    for m in ["vasmed_r", "vasint_r", "vaslat_r"] {
        let p = &paths[set.muscle_id(m).unwrap()];
        let w: Vec<_> = p.branches[0]
            .points
            .iter()
            .filter(|x| {
                matches!(
                    x.kind,
                    PointKind::WrapStart { .. } | PointKind::WrapEnd { .. }
                )
            })
            .collect();
        assert_eq!(w.len(), 2, "{m} does not wrap at 110°");
        assert!(w.iter().all(|x| x.body == femur));
        // The path is longer than the straight line through the same sites.
        let straight: f64 = p.branches[0]
            .points
            .iter()
            .filter(|x| matches!(x.kind, PointKind::Site(_)))
            .collect::<Vec<_>>()
            .windows(2)
            .map(|w| (w[1].world - w[0].world).norm())
            .sum();
        assert!(
            p.length > straight + 1e-4,
            "{m}: {} vs straight {straight}",
            p.length
        );
    }
}
