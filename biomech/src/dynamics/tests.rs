use super::*;
use crate::dynamics::FrictionModel;
use nalgebra::DMatrix;
use recruit::{ContactInput, FrameProblem, Recruiter};

fn setup() -> (Model, MuscleSet) {
    let m = Model::myoleg();
    let ms = MuscleSet::myoleg(&m).unwrap();
    (m, ms)
}

fn subject(m: &Model) -> SubjectScale {
    SubjectScale::of_model(m, 1.77)
}

/// Deterministic pseudo-random numbers in [-1, 1].
fn lcg(seed: &mut u64) -> f64 {
    *seed = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    ((*seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
}

fn random_state(m: &Model, seed: &mut u64) -> (Vec<f64>, Vec<f64>) {
    let nq = m.nq();
    let mut q = vec![0.0; nq];
    let mut qd = vec![0.0; nq];
    for k in 0..nq {
        let (lo, hi) = m.coords[k].range;
        q[k] = if lo.is_finite() && hi.is_finite() {
            let mid = 0.5 * (lo + hi);
            mid + 0.4 * (hi - lo) * lcg(seed)
        } else {
            0.3 * lcg(seed)
        };
        qd[k] = 2.0 * lcg(seed);
    }
    // Knee inside its range away from 0 so couplings are exercised.
    (q, qd)
}

fn static_state(q: Vec<f64>) -> State {
    let n = q.len();
    State {
        q,
        qd: vec![0.0; n],
        qdd: vec![0.0; n],
    }
}

#[test]
fn mass_matrix_is_symmetric_positive_definite() {
    let (m, _) = setup();
    let mut seed = 7;
    for _ in 0..10 {
        let (q, qd) = random_state(&m, &mut seed);
        let p = m.forward(&q);
        let e = inverse::equations_of_motion(&m, &p, &q, &qd);
        let asym = (&e.mass - e.mass.transpose()).amax() / e.mass.amax();
        assert!(asym < 1e-12, "asymmetry {asym}");
        let ev = e.mass.clone().symmetric_eigen().eigenvalues;
        let min = ev.iter().cloned().fold(f64::INFINITY, f64::min);
        assert!(min > 1e-6, "smallest eigenvalue {min}");
        // Translational block of the pelvis = total mass · I.
        for a in 0..3 {
            assert!((e.mass[(a, a)] - m.total_mass()).abs() < 1e-9 * m.total_mass());
        }
    }
}

#[test]
fn free_fall_accelerates_the_pelvis_with_gravity() {
    // All forces zero: M q̈ + h = 0 ⇒ q̈ = −M⁻¹h = (0, 0, −g, 0 …) at rest, in any pose.
    let (m, _) = setup();
    let mut seed = 11;
    for _ in 0..5 {
        let (q, _) = random_state(&m, &mut seed);
        let qd = vec![0.0; m.nq()];
        let p = m.forward(&q);
        let e = inverse::equations_of_motion(&m, &p, &q, &qd);
        let qdd = e.mass.clone().cholesky().unwrap().solve(&(-&e.bias));
        for k in 0..m.nq() {
            let want = if k == 2 { -GRAVITY } else { 0.0 };
            assert!(
                (qdd[k] - want).abs() < 1e-9,
                "coord {k}: {} vs {want}",
                qdd[k]
            );
        }
    }
}

#[test]
fn root_forces_match_the_root_rows_of_the_equations_of_motion() {
    // Newton–Euler over the bodies vs the root rows of M q̈ + h, at random postures, rates
    // and accelerations (knees inside their range: the couplings are exercised), 1e-9
    // relative.
    let (m, _) = setup();
    let mut seed = 5;
    for _ in 0..6 {
        let (q, qd) = random_state(&m, &mut seed);
        let qdd: Vec<f64> = (0..m.nq()).map(|_| 20.0 * lcg(&mut seed)).collect();
        let p = m.forward(&q);
        let e = inverse::equations_of_motion(&m, &p, &q, &qd);
        let tau = &e.mass * DVector::from_column_slice(&qdd) + &e.bias;
        let rows = inverse::root_forces(&m, &p, &q, &qd, &qdd);
        let coords: Vec<usize> = rows.iter().map(|r| r.0).collect();
        assert_eq!(coords, vec![0, 1, 2, 3, 4, 5]);
        let scale = (0..6).map(|k| tau[k].abs()).fold(0.0, f64::max);
        for (k, v) in rows {
            assert!(
                (v - tau[k]).abs() < 1e-9 * scale,
                "row {k}: {v} vs {} (scale {scale})",
                tau[k]
            );
        }
    }
}

#[test]
fn bias_matches_lagrangian_finite_differences() {
    // h_i = Σ_j (Ṁ q̇)_i − ½ q̇ᵀ ∂M/∂q_i q̇ + ∂V/∂q_i, with Ṁ and ∂M/∂q_i by central
    // differences (step 1e-5): relative agreement better than 1e-6.
    let (m, _) = setup();
    let nq = m.nq();
    let mut seed = 3;
    let mass_at = |q: &[f64]| {
        let p = m.forward(q);
        inverse::equations_of_motion(&m, &p, q, &vec![0.0; nq]).mass
    };
    for _ in 0..3 {
        let (q, qd) = random_state(&m, &mut seed);
        let p = m.forward(&q);
        let e = inverse::equations_of_motion(&m, &p, &q, &qd);
        let v = DVector::from_column_slice(&qd);
        let eps = 1e-5;
        let shift = |dir: &[f64], s: f64| -> Vec<f64> {
            q.iter().zip(dir).map(|(a, b)| a + s * b).collect()
        };
        let mdot = (mass_at(&shift(&qd, eps)) - mass_at(&shift(&qd, -eps))) / (2.0 * eps);
        let mut h = &mdot * &v;
        for i in 0..nq {
            let mut ei = vec![0.0; nq];
            ei[i] = 1.0;
            let dm = (mass_at(&shift(&ei, eps)) - mass_at(&shift(&ei, -eps))) / (2.0 * eps);
            let (_, up) = inverse::energies(&m, &shift(&ei, eps), &qd);
            let (_, um) = inverse::energies(&m, &shift(&ei, -eps), &qd);
            h[i] += -0.5 * v.dot(&(&dm * &v)) + (up - um) / (2.0 * eps);
        }
        let err = (&h - &e.bias).amax() / e.bias.amax();
        assert!(
            err < 1e-6,
            "relative error {err}\n{}\n{}",
            h.transpose(),
            e.bias.transpose()
        );
    }
}

#[test]
fn point_velocity_and_bias_acceleration_match_finite_differences() {
    // v = J q̇ and J̇ q̇ = d²/ds² p(q + s q̇) at s = 0 for a toe contact point.
    let (m, _) = setup();
    let set = ContactSet::myoleg(&m, 25).unwrap();
    let mut seed = 5;
    let (q, qd) = random_state(&m, &mut seed);
    let i = 24;
    let pos = |s: f64| {
        let qs: Vec<f64> = q.iter().zip(&qd).map(|(a, b)| a + s * b).collect();
        set.world(&m, &m.forward(&qs), i)
    };
    let p = m.forward(&q);
    let mo = inverse::body_motion(&m, &p, &q, &qd);
    let c = set.points[i];
    let (v, a) = mo[c.body].point(&p.body[c.body].translation.vector, &pos(0.0));
    let e = 1e-4;
    let v_fd = (pos(e) - pos(-e)) / (2.0 * e);
    let a_fd = (pos(e) - 2.0 * pos(0.0) + pos(-e)) / (e * e);
    assert!((v - v_fd).norm() < 1e-6 * v.norm().max(1.0), "{v} {v_fd}");
    assert!((a - a_fd).norm() < 1e-4 * a.norm().max(1.0), "{a} {a_fd}");
}

#[test]
fn power_cone_convention_gives_cubic_epigraph() {
    use clarabel::algebra::CscMatrix;
    use clarabel::solver::{DefaultSettings, DefaultSolver, IPSolver, SupportedConeT};
    // min t s.t. x = 2, (t, 1, x) ∈ K_pow(1/3) ⇒ t = 8.
    let p = CscMatrix::new(2, 2, vec![0, 0, 0], vec![], vec![]);
    let q = [1.0, 0.0];
    // rows: x = 2 (zero cone); s = (t, 1, x)
    let a = CscMatrix::new(4, 2, vec![0, 1, 3], vec![1, 0, 3], vec![-1.0, 1.0, -1.0]);
    let b = [2.0, 0.0, 1.0, 0.0];
    let cones = [
        SupportedConeT::ZeroConeT(1),
        SupportedConeT::PowerConeT(1.0 / 3.0),
    ];
    let set = DefaultSettings {
        verbose: false,
        ..Default::default()
    };
    let mut s: DefaultSolver<f64> = DefaultSolver::new(&p, &q, &a, &b, &cones, set).unwrap();
    s.solve();
    assert!((s.solution.x[0] - 8.0).abs() < 1e-5, "{:?}", s.solution.x);
}

fn solve_static(
    m: &Model,
    ms: &MuscleSet,
    q: Vec<f64>,
    settings: &crate::dynamics::DynamicsSettings,
) -> FrameResult {
    let mut fs = FrameSolver::new(m, ms, subject(m), settings).unwrap();
    fs.solve_state(0, 0.0, &static_state(q), &Vector3::x())
}

#[test]
fn static_standing_carries_body_weight_under_the_com() {
    let (m, ms) = setup();
    let q = standing_pose(&m).unwrap();
    let poses = m.forward(&q);
    let com = m.com(&poses);
    for friction in [
        FrictionModel::Cone,
        FrictionModel::Pyramid,
        FrictionModel::Actuators,
    ] {
        for p in [2, 3] {
            let s = crate::dynamics::DynamicsSettings::recruitment(friction, p);
            let r = solve_static(&m, &ms, q.clone(), &s);
            assert_eq!(r.solver.status, SolveStatus::Solved, "{friction:?} p={p}");
            assert_eq!(r.solver.attempts, 1, "no residuals needed");
            assert!(r.eom_residual_rel < 1e-6, "{}", r.eom_residual_rel);
            let fz: f64 = r.feet.iter().map(|f| f.force[2]).sum();
            assert!((fz - 1.0).abs() < 0.005, "{friction:?} p={p}: Fz = {fz} BW");
            let w: Vec<f64> = r.feet.iter().map(|f| f.force_world_n[2]).collect();
            let cop: Vec<f64> = (0..2)
                .map(|a| {
                    (r.feet[0].cop_world[a] * w[0] + r.feet[1].cop_world[a] * w[1]) / (w[0] + w[1])
                })
                .collect();
            let d = ((cop[0] - com.x).powi(2) + (cop[1] - com.y).powi(2)).sqrt();
            assert!(
                d < 0.005,
                "{friction:?} p={p}: CoP {cop:?} vs CoM {com}: {d} m"
            );
            // Symmetric double stance splits the vertical force equally (1 %).
            let split = r.feet[0].force[2] / fz;
            assert!(
                (split - 0.5).abs() < 0.005,
                "{friction:?} p={p}: right share {split}"
            );
            assert!(r
                .activation
                .iter()
                .all(|a| (-1e-6..=1.0 + 1e-6).contains(a)));
        }
    }
}

#[test]
fn model_in_the_air_needs_residuals_and_gets_no_contact_force() {
    let (m, ms) = setup();
    let mut q = standing_pose(&m).unwrap();
    q[2] += 0.5;
    let r = solve_static(&m, &ms, q, &crate::dynamics::DynamicsSettings::default());
    assert_eq!(r.solver.first_status, SolveStatus::PrimalInfeasible);
    assert_eq!(r.solver.attempts, 2);
    assert_eq!(r.solver.status, SolveStatus::Solved);
    for f in &r.feet {
        assert_eq!(f.active_points, 0);
        assert_eq!(f.force, [0.0; 3]);
    }
    let bw = subject(&m).body_weight();
    assert!(
        (r.residual_force_n[2] / bw - 1.0).abs() < 1e-4,
        "{:?}",
        r.residual_force_n
    );
    assert!(r.eom_residual_rel < 1e-6);
}

/// The floor CoP of a solved frame's [`validate::demanded_wrench`], lab `(x, y)`.
fn demanded_cop(frame: &FrameResult, pelvis_origin: &Vector3<f64>) -> [f64; 2] {
    let (f, m) = validate::demanded_wrench(frame, pelvis_origin);
    assert!(f.z > 0.0, "no upward net force: {f}");
    let c = inverse::cop_at_height(&f, &m, &Vector3::zeros(), 0.0);
    [c.x, c.y]
}

/// The demanded CoP: standing, under the centre of mass (contacts alone); in the air and
/// displaced, the same point from the residual actuators alone (their force acts at the
/// pelvis origin, here 0.3 m and 0.2 m off the lab's), to rounding.
#[test]
fn the_demanded_cop_lies_under_the_centre_of_mass_when_static() {
    let (m, ms) = setup();
    let q = standing_pose(&m).unwrap();
    let s = crate::dynamics::DynamicsSettings::default();
    let stand = solve_static(&m, &ms, q.clone(), &s);
    let poses = m.forward(&q);
    let pelvis = poses.body[m.body_id("pelvis").unwrap()].translation.vector;
    let com = m.com(&poses);
    let c = demanded_cop(&stand, &pelvis);
    assert!((c[0] - com.x).hypot(c[1] - com.y) < 1e-4, "{c:?} vs {com}");

    let mut up = q;
    up[0] += 0.3;
    up[1] += 0.2;
    up[2] += 0.5;
    let air = solve_static(&m, &ms, up.clone(), &s);
    assert_eq!(air.solver.attempts, 2);
    let poses = m.forward(&up);
    let pelvis = poses.body[m.body_id("pelvis").unwrap()].translation.vector;
    assert!(pelvis.x > 0.25 && pelvis.y > 0.15, "{pelvis}");
    let com = m.com(&poses);
    let c = demanded_cop(&air, &pelvis);
    assert!((c[0] - com.x).hypot(c[1] - com.y) < 1e-6, "{c:?} vs {com}");
    // Without the residual force's arm the point would be off by the pelvis' offset.
    let wrong = demanded_cop(&air, &Vector3::zeros());
    assert!(
        (wrong[0] - com.x).hypot(wrong[1] - com.y) > 0.1,
        "{wrong:?}"
    );
}

/// `new_residual_frames` counts the frames that need residuals only in the prediction,
/// and calls them off the soles exactly when forces on the loaded feet's points cannot
/// produce the demanded wrench: a CoP 2 cm forward (under the feet) is on them; 10 cm
/// beyond the foremost point is off by 10 cm (less the shear at the points' heights); a
/// horizontal force beyond friction is off; a CoP under a foot without active points
/// is off.
#[test]
fn new_residual_frames_tell_a_wrench_off_the_soles_from_one_on_them() {
    let (m, ms) = setup();
    let q = standing_pose(&m).unwrap();
    let s = crate::dynamics::DynamicsSettings::default();
    let base = solve_static(&m, &ms, q.clone(), &s);
    assert_eq!(base.solver.attempts, 1);
    let fz: f64 = base.feet.iter().map(|f| f.force_world_n[2]).sum();
    let set = ContactSet::myoleg(&m, 25).unwrap();
    let poses = m.forward(&q);
    let world: Vec<Vector3<f64>> = (0..set.points.len())
        .map(|i| set.world(&m, &poses, i))
        .collect();
    let front = world
        .iter()
        .fold(Vector3::repeat(f64::NEG_INFINITY), |a, p| {
            if p.x > a.x {
                *p
            } else {
                a
            }
        });
    let z_max = world.iter().map(|p| p.z.abs()).fold(0.0, f64::max);
    let com = m.com(&poses);
    let mu = 0.5;
    // A residual moment (−M_y, M_x) = Fz·(dx, dy) moves the demanded CoP by (dx, dy).
    let shifted = |dx: f64, dy: f64| {
        let mut f = base.clone();
        f.solver.attempts = 2;
        f.residual_moment_nm = [fz * dy, -fz * dx, 0.0];
        f
    };
    let left_y = {
        let l: Vec<f64> = (0..set.points.len())
            .filter(|&i| set.points[i].foot.index() == 1)
            .map(|i| world[i].y)
            .collect();
        l.iter().sum::<f64>() / l.len() as f64
    };
    let mut sliding = shifted(0.0, 0.0);
    sliding.residual_force_n = [fz, 0.0, 0.0];
    let mut base_right_only = base.clone();
    base_right_only.feet[1].active_points = 0;
    let mut on_left = shifted(0.0, left_y - com.y);
    on_left.feet[1].active_points = 0;
    let result = |frames: Vec<FrameResult>| DynamicsResult {
        frames_with_residuals: frames.iter().filter(|f| f.solver.attempts > 1).count(),
        frames,
        progression: [1.0, 0.0, 0.0],
        body_weight_n: fz,
        height_m: 1.77,
        muscle_names: Vec::new(),
        frames_failed: 0,
        solver_time_s: 0.0,
        structure_reused: 0,
        native_solved: 0,
        native_fallbacks: 0,
        certified_infeasible: 0,
    };
    let beyond = front.x - com.x + 0.10;
    let b = result(vec![
        base.clone(),
        base.clone(),
        base.clone(),
        base.clone(),
        base_right_only,
    ]);
    let o = result(vec![
        base.clone(),
        shifted(0.02, 0.0),
        shifted(beyond, 0.0),
        sliding,
        on_left,
    ]);
    let qs = vec![q.clone(); 5];
    let n = validate::new_residual_frames(&m, &set, &b, &o, &qs, mu).unwrap();
    assert_eq!((n.frames, n.outside_sole), (4, 3), "{n:?}");
    let on = validate::off_soles(&m, &set, &o.frames[1], &b.frames[1], &q, mu).unwrap();
    assert!(on.unwrap() < 1e-4, "{on:?}");
    let slide = validate::off_soles(&m, &set, &o.frames[3], &b.frames[3], &q, mu).unwrap();
    assert_eq!(slide, Some(f64::INFINITY));
    // 10 cm ahead of the foremost point: at least that less what shear at the points'
    // heights (≤ √2 μ |z|) can move the CoP, at most the distance to that point.
    let cop = demanded_cop(&o.frames[2], &Vector3::zeros());
    let to_front = (cop[0] - front.x).hypot(cop[1] - front.y) * 1000.0;
    let least = (0.10 - 2f64.sqrt() * mu * z_max) * 1000.0;
    assert!(
        n.max_outside_mm >= least - 0.01 && n.max_outside_mm <= to_front + 0.01,
        "{n:?}: between {least} and {to_front} mm"
    );
    // Where the reference needed residuals too, the frame is not new; series of other
    // lengths are refused.
    let both = validate::new_residual_frames(&m, &set, &o, &o, &qs, mu).unwrap();
    assert_eq!((both.frames, both.outside_sole), (0, 0));
    assert!(validate::new_residual_frames(&m, &set, &b, &o, &qs[..4], mu).is_err());
}

#[test]
fn swaying_trial_is_solved_with_reused_structure() {
    // A slow synthetic sway (pelvis ±2 mm anterior at 0.5 Hz), 50 frames at 100 Hz:
    // every frame solves without residuals, EoM residual < 1e-6, and Fz = BW within 0.5 %.
    let (m, ms) = setup();
    let q0 = standing_pose(&m).unwrap();
    let samples: Vec<Vec<f64>> = (0..50)
        .map(|i| {
            let t = i as f64 / 100.0;
            let mut q = q0.clone();
            q[0] += 0.002 * (std::f64::consts::PI * t).sin();
            q
        })
        .collect();
    // Clarabel (the structure reuse is Clarabel's); the native solver must agree.
    let s = crate::dynamics::DynamicsSettings {
        recruit: crate::dynamics::RecruitSettings {
            solver: crate::dynamics::RecruitmentSolver::Clarabel,
            ..Default::default()
        },
        ..Default::default()
    };
    let res = solve_trial(&m, &ms, &samples, 100.0, subject(&m), &s).unwrap();
    let native = solve_trial(&m, &ms, &samples, 100.0, subject(&m), &Default::default()).unwrap();
    assert_eq!((native.native_solved, native.native_fallbacks), (50, 0));
    for (a, b) in res.frames.iter().zip(&native.frames) {
        for k in 0..2 {
            for c in 0..3 {
                let d = (a.feet[k].force[c] - b.feet[k].force[c]).abs();
                assert!(d < 1e-4, "frame {} foot {k} F{c}: {d}", a.frame);
            }
        }
    }
    assert_eq!(res.frames.len(), 50);
    assert!(solve_trial(&m, &ms, &samples, 0.0, subject(&m), &s).is_err());
    assert!(solve_trial(&m, &ms, &[vec![0.0; 3]], 100.0, subject(&m), &s).is_err());
    assert_eq!(res.frames_failed, 0);
    assert_eq!(res.frames_with_residuals, 0);
    assert!(res.structure_reused > 0, "structure never reused");
    for f in &res.frames {
        assert!(
            f.eom_residual_rel < 1e-6,
            "frame {}: {}",
            f.frame,
            f.eom_residual_rel
        );
        let fz: f64 = f.feet.iter().map(|x| x.force[2]).sum();
        assert!((fz - 1.0).abs() < 0.005, "frame {}: {fz}", f.frame);
    }
}

// ---------------------------------------------------------------------------------------
// Real data: the bundled over-ground trial (Plug-in-Gait full body, 4 force plates).

/// The bundled trial's context ([`crate::pipeline::bundled_context`]) seen as dynamics
/// inputs.
struct RealTrial {
    /// The dynamics model (arms moved by their markers are out of the HAT).
    model: &'static Model,
    arms: Option<&'static super::arms::ArmLoads>,
    muscles: &'static MuscleSet,
    q: &'static [Vec<f64>],
    rate: f64,
    subject: SubjectScale,
    measured: &'static [Vec<validate::MeasuredFoot>; 2],
}

fn real_trial() -> RealTrial {
    // The pipeline's context: reference kinematics per the default settings and the
    // measured per-foot reactions with the pipeline's clean-frame rules.
    let ctx = crate::testdata::bundled();
    RealTrial {
        model: &ctx.dynamics_model,
        arms: ctx.arms.as_ref(),
        muscles: &ctx.muscles,
        q: &ctx.reference.ik.q_filtered,
        rate: ctx.trial.marker_rate_hz,
        subject: ctx.subject,
        measured: &ctx.measured,
    }
}

fn real_table(friction: FrictionModel, p: u32) -> (DynamicsResult, validate::ValidationTable) {
    let r = real_trial();
    let s = crate::dynamics::DynamicsSettings::recruitment(friction, p);
    let res = super::solve_trial_with_arms(r.model, r.muscles, r.q, r.rate, r.subject, &s, r.arms)
        .unwrap();
    let table = validate::compare(&res, [&r.measured[0], &r.measured[1]]);
    eprintln!(
        "{}frames {} with residuals {} failed {} solver {:.3} s (reused {})",
        table.render(&format!("GRF validation, {friction:?} p={p}")),
        res.frames.len(),
        res.frames_with_residuals,
        res.frames_failed,
        res.solver_time_s,
        res.structure_reused
    );
    (res, table)
}

#[test]
fn real_trial_clean_frames_need_the_whole_sole_on_the_plate() {
    let r = real_trial();
    let clean = |fi: usize, range: std::ops::Range<usize>| {
        range.filter(|&k| r.measured[fi][k].clean).count()
    };
    // Right foot on plate 4 (frames 150–212): the toe row of the contact grid reaches
    // x ≈ 1.003–1.009 m past the plate's front edge at 1.006 m; the plate reads 0.75 BW
    // in single support where Vicon's CentreOfMass gives ≈ 1.0 BW, so the toes are on
    // the floor: hardly a frame of that step stays clean.
    assert!(clean(0, 160..213) <= 2, "{}", clean(0, 160..213));
    // Plates 1 and 2 hold their steps: right single support (left swinging over the
    // plates) and the left step's single support stay clean.
    assert_eq!(clean(0, 60..88), 28);
    assert!(clean(1, 106..145) >= 35, "{}", clean(1, 106..145));
}

/// Thesis table 4.1 (Fx Fy Fz Mx My Mz).
const THESIS_R: [f64; 6] = [0.95, 0.74, 0.99, 0.73, 0.97, 0.78];
const THESIS_ER: [f64; 6] = [0.07, 0.27, 0.05, 0.22, 0.06, 0.18];
/// Reached on the bundled trial by all four variants (minimum r, maximum e_R, with a
/// margin of ≈ 0.01–0.03), over the 114 clean frames (whole stances on plates 1 and 2;
/// the other foot neither on the floor off the plates — contact model or the file's
/// gait events — nor merely swinging over them; the sole inside the plate with a 1 cm
/// margin, [`crate::measured`]), arms moved by their markers, the recorded body mass.
/// Below the thesis: Fx (r .95–.96, e_R .09–.10), Fz (r .97, e_R .06), Mx (r .57–.59,
/// e_R .26–.27), My (r .93, e_R .12), Mz (r .81–.83, e_R .42–.48); Fy is met (e_R
/// .15–.16 with the contact defaults of issue 13, .14–.15 before).
const REACHED_R: [f64; 6] = [0.93, 0.76, 0.965, 0.55, 0.91, 0.77];
const REACHED_ER: [f64; 6] = [0.125, 0.17, 0.068, 0.275, 0.135, 0.52];

#[test]
fn real_trial_grf_validation_all_variants() {
    let mut met = Vec::new();
    for friction in [
        FrictionModel::Cone,
        FrictionModel::Pyramid,
        FrictionModel::Actuators,
    ] {
        for p in [3, 2] {
            let (res, table) = real_table(friction, p);
            assert_eq!(res.frames_failed, 0, "{friction:?} p={p}: unsolved frames");
            // Residual actuators around the trial ends and at foot-contact transitions
            // (29 of 337 frames above 1 % BW); with the arms prescribed, 16–18 more
            // frames of late single stance on the forefoot need < 0.5 N. Never hidden.
            assert!(
                res.frames_with_residuals <= 65,
                "{}",
                res.frames_with_residuals
            );
            let big = res
                .frames
                .iter()
                .filter(|f| Vector3::from(f.residual_force_n).norm() > 0.01 * res.body_weight_n)
                .count();
            assert!(big <= 32, "{big} frames with residuals > 1 % BW");
            // The native solver (default) solves every program except the infeasible
            // first attempts and a few residual retries, which go to Clarabel.
            assert!(
                res.native_fallbacks <= res.frames_with_residuals + res.frames.len() / 20,
                "native {} fallbacks {} residual frames {}",
                res.native_solved,
                res.native_fallbacks,
                res.frames_with_residuals
            );
            for f in &res.frames {
                if f.solver.status.ok() {
                    assert!(
                        f.eom_residual_rel < 1e-6,
                        "frame {}: {}",
                        f.frame,
                        f.eom_residual_rel
                    );
                }
            }
            let mean = table.mean.expect("clean single-foot frames");
            let ok: Vec<bool> = (0..6)
                .map(|c| mean.r[c] >= THESIS_R[c] && mean.e_r[c] <= THESIS_ER[c])
                .collect();
            met.push(((friction, p), ok, mean));
        }
    }
    for (v, ok, mean) in &met {
        eprintln!(
            "{v:?}: thesis level (r and e_R) met per component {ok:?}; r {:.3?} e_R {:.3?}",
            mean.r, mean.e_r
        );
        // What this implementation reaches on the bundled trial (not the thesis level on
        // every component; see the module report): asserted with a small margin so a
        // regression fails.
        for c in 0..6 {
            assert!(
                mean.r[c] >= REACHED_R[c] && mean.e_r[c] <= REACHED_ER[c],
                "{v:?} {}: r {:.3} (≥ {}), e_R {:.3} (≤ {})",
                validate::COMPONENTS[c],
                mean.r[c],
                REACHED_R[c],
                mean.e_r[c],
                REACHED_ER[c]
            );
        }
        // Thesis table 4.1 levels that are met by every variant.
        assert!(mean.e_r[1] <= THESIS_ER[1], "Fy e_R");
    }
    // In single support the equations of motion alone fix the foot's wrench: that part of
    // e_R is the same for every friction model and exponent (to the solvers' tolerance),
    // never more than the whole, and (bundled walk) already above the thesis' e_R for My
    // and Mz — no recruitment setting can reach those two targets here.
    let first = &met[0].2;
    assert!(
        first.n_single >= 60,
        "{} single-support frames",
        first.n_single
    );
    for (v, _, mean) in &met {
        assert_eq!(mean.n_single, first.n_single, "{v:?}");
        for c in 0..6 {
            assert!(
                (mean.e_r_single[c] - first.e_r_single[c]).abs() < 1e-4,
                "{v:?} {}: single-support e_R {:.5} vs {:.5}",
                validate::COMPONENTS[c],
                mean.e_r_single[c],
                first.e_r_single[c]
            );
        }
    }
    assert!(first.e_r_single[4] > THESIS_ER[4] && first.e_r_single[5] > THESIS_ER[5]);
}

#[test]
#[ignore = "diagnostic print of the real trial"]
fn real_trial_diagnostics() {
    let r = real_trial();
    let (res, _) = real_table(FrictionModel::Cone, 3);
    let bw = r.subject.body_weight();
    let ex = Vector3::from(res.progression);
    eprintln!(
        "progression {:?} bw {bw:.1} h {}",
        res.progression, r.subject.height_m
    );
    for f in res
        .frames
        .iter()
        .filter(|f| f.solver.attempts > 1 || !f.solver.status.ok())
    {
        eprintln!(
            "frame {} first {:?} final {:?} iters {} residual F {:.1?} N M {:.1?} N·m active {} {}",
            f.frame,
            f.solver.first_status,
            f.solver.status,
            f.solver.iterations,
            f.residual_force_n,
            f.residual_moment_nm,
            f.feet[0].active_points,
            f.feet[1].active_points
        );
    }
    let set = ContactSet::myoleg(r.model, 25).unwrap();
    let spl = TrajectorySpline::new(r.q, r.rate);
    for f in res.frames.iter().step_by(3) {
        let poses = r.model.forward(&spl.state(f.frame).q);
        let z: Vec<f64> = (0..50).map(|i| set.world(r.model, &poses, i).z).collect();
        let mm = |a: &[f64]| {
            (
                a.iter().cloned().fold(f64::INFINITY, f64::min),
                a.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
            )
        };
        let (r0, r1) = mm(&z[..25]);
        let (l0, l1) = mm(&z[25..]);
        eprintln!("    sole z right [{r0:.3}, {r1:.3}] left [{l0:.3}, {l1:.3}]");
        let mut line = format!(
            "{:3} att {} res [{:6.0} {:6.0} {:6.0}] |",
            f.frame,
            f.solver.attempts,
            f.residual_force_n[0],
            f.residual_force_n[1],
            f.residual_force_n[2]
        );
        for k in 0..2 {
            let m = &r.measured[k][f.frame];
            let p = &f.feet[k];
            let o = Vector3::from(p.origin_world);
            let fm = Vector3::from(m.force);
            let mom = (Vector3::from(m.cop) - o).cross(&fm) + Vector3::new(0.0, 0.0, m.free_moment);
            let mo = foot_frame_output(&fm, &mom, &o, &ex, bw, r.subject.height_m, 0);
            line += &format!(
                " {} n{:2} Fz {:5.2}/{:5.2} Fx {:5.2}/{:5.2} cop {:6.3},{:6.3}/{:6.3},{:6.3} Mz {:6.3}/{:6.3} |",
                if m.clean { 'c' } else { ' ' },
                p.active_points,
                p.force[2],
                mo.force[2],
                p.force[0],
                mo.force[0],
                p.cop[0],
                p.cop[1],
                mo.cop[0],
                mo.cop[1],
                p.moment[2] * 1000.0,
                mo.moment[2] * 1000.0
            );
        }
        eprintln!("{line}");
    }
}

/// One contact point whose Jacobian is the identity on coordinates 0..3 (a point mass
/// world), no muscles; lumbar actuators on coordinates 3..6 with zero demand.
fn single_point_problem(
    demand: [f64; 3],
    friction: FrictionModel,
    p: u32,
) -> recruit::RecruitSolution {
    let nq = 6;
    let mut d = DVector::zeros(nq);
    for k in 0..3 {
        d[k] = demand[k];
    }
    let mut jac = crate::model::Jacobian::zeros(nq);
    for k in 0..3 {
        jac[(k, k)] = 1.0;
    }
    let arms = DMatrix::zeros(0, nq);
    let contacts = [ContactInput {
        strength: 200.0,
        jacobian: jac,
        cols: vec![0, 1, 2],
    }];
    let pr = FrameProblem {
        d: &d,
        moment_arms: &arms,
        muscle_cols: &[],
        f0: &[],
        lumbar: [3, 4, 5],
        lumbar_strength: 100.0,
        contacts: &contacts,
        residual: None,
        friction,
        mu: 0.5,
        exponent: p,
        contact_upper_bound: true,
    };
    Recruiter::new().solve(&pr)
}

#[test]
fn friction_cone_is_exact_and_pyramid_is_its_linearisation() {
    use clarabel::solver::SolverStatus as S;
    for p in [2, 3] {
        // Inside both: ‖(40, 0)‖ ≤ 0.5·100.
        for fr in [FrictionModel::Cone, FrictionModel::Pyramid] {
            let s = single_point_problem([40.0, 0.0, 100.0], fr, p);
            assert_eq!(s.status, S::Solved, "{fr:?} p={p}");
            let f = s.contact_force[0];
            assert!((f - Vector3::new(40.0, 0.0, 100.0)).norm() < 1e-5, "{f}");
        }
        // (40, 40): ‖·‖ = 56.6 > 50 violates the cone but not the pyramid |f_x|, |f_y| ≤ 50.
        let c = single_point_problem([40.0, 40.0, 100.0], FrictionModel::Cone, p);
        assert_eq!(c.status, S::PrimalInfeasible, "cone p={p}");
        let y = single_point_problem([40.0, 40.0, 100.0], FrictionModel::Pyramid, p);
        assert_eq!(y.status, S::Solved, "pyramid p={p}");
        // Beyond the strength (n ≤ 1 ⇔ f_n ≤ 200 N).
        let s = single_point_problem([0.0, 0.0, 250.0], FrictionModel::Cone, p);
        assert_eq!(s.status, S::PrimalInfeasible, "strength p={p}");
        // Pulling (f_n < 0) is impossible.
        let s = single_point_problem([0.0, 0.0, -10.0], FrictionModel::Pyramid, p);
        assert_eq!(s.status, S::PrimalInfeasible, "pull p={p}");
    }
}

/// The five-actuator model (AnyBody's, thesis §3.1.2): one normal actuator and four along
/// `n̂ ± μ t̂`, each `0 ≤ f ≤ N`, cost `Σ (f/N)^p`.
#[test]
fn five_actuator_contact_is_the_thesis_linearisation() {
    use clarabel::solver::SolverStatus as S;
    let fr = FrictionModel::Actuators;
    for p in [2, 3] {
        // A pure normal load is shared equally by all five actuators (the symmetric
        // optimum of Σ a^p with Σ a fixed): 100 N → 20 N each, cost 5·(20/200)^p.
        let s = single_point_problem([0.0, 0.0, 100.0], fr, p);
        assert_eq!(s.status, S::Solved, "p={p}");
        assert!((s.contact_force[0] - Vector3::new(0.0, 0.0, 100.0)).norm() < 1e-5);
        let want = 5.0 * 0.1f64.powi(p as i32);
        assert!(
            (s.objective - want).abs() < 1e-6 * want.max(1e-9) + 1e-9,
            "p={p}: {}",
            s.objective
        );
        // Friction comes with normal force: |f_x| + |f_y| ≤ μ f_n (a diamond, inside the
        // cone's circle): (30, 15) at 100 N: 45 ≤ 50 solves, (30, 25): 55 > 50 does not,
        // although it lies inside the exact cone (‖·‖ = 39 ≤ 50).
        let s = single_point_problem([30.0, 15.0, 100.0], fr, p);
        assert_eq!(s.status, S::Solved, "p={p}");
        assert!((s.contact_force[0] - Vector3::new(30.0, 15.0, 100.0)).norm() < 1e-5);
        let s = single_point_problem([30.0, 25.0, 100.0], fr, p);
        assert_eq!(s.status, S::PrimalInfeasible, "p={p}");
        let c = single_point_problem([30.0, 25.0, 100.0], FrictionModel::Cone, p);
        assert_eq!(c.status, S::Solved, "cone p={p}");
        // Five actuators of 200 N carry up to 1000 N, not more; pulling is impossible.
        let s = single_point_problem([0.0, 0.0, 990.0], fr, p);
        assert_eq!(s.status, S::Solved, "p={p}");
        let s = single_point_problem([0.0, 0.0, 1010.0], fr, p);
        assert_eq!(s.status, S::PrimalInfeasible, "p={p}");
        let s = single_point_problem([0.0, 0.0, -10.0], fr, p);
        assert_eq!(s.status, S::PrimalInfeasible, "p={p}");
    }
}

#[test]
fn newton_euler_reactions_close_at_the_root_and_vanish_at_free_joints() {
    // Root (pelvis) "reaction" = residual actuators (zero in stance, the weight in the
    // air); the hip has 3 free rotations at the femur origin, so its reaction moment must
    // vanish (muscles carry it all): both within 1e-5 BW (·m).
    let (m, ms) = setup();
    let bw = subject(&m).body_weight();
    let q = standing_pose(&m).unwrap();
    let femur = m.body_id("femur_r").unwrap();
    let mut seed = 17;
    let nq = m.nq();
    let stance_dyn = State {
        q: q.clone(),
        qd: (0..nq).map(|_| 0.2 * lcg(&mut seed)).collect(),
        qdd: (0..nq).map(|_| 0.5 * lcg(&mut seed)).collect(),
    };
    let mut air = static_state(q.clone());
    air.q[2] += 0.5;
    for (name, st) in [
        ("standing", static_state(q.clone())),
        ("moving", stance_dyn),
        ("air", air),
    ] {
        let mut fs = FrameSolver::new(
            &m,
            &ms,
            subject(&m),
            &crate::dynamics::DynamicsSettings::default(),
        )
        .unwrap();
        fs.compute_reactions = true;
        let r = fs.solve_state(0, 0.0, &st, &Vector3::x());
        assert!(r.solver.status.ok(), "{name}");
        let re = r.reactions.as_ref().unwrap();
        let root_f = Vector3::from(re[0].force) - Vector3::from(r.residual_force_n);
        let root_m = Vector3::from(re[0].moment) - Vector3::from(r.residual_moment_nm);
        assert!(root_f.norm() < 1e-5 * bw, "{name}: root force {root_f}");
        assert!(root_m.norm() < 1e-5 * bw, "{name}: root moment {root_m}");
        let hip_m = Vector3::from(re[femur].moment);
        assert!(hip_m.norm() < 1e-5 * bw, "{name}: hip moment {hip_m}");
        let hip_f = Vector3::from(re[femur].force).norm() / bw;
        eprintln!(
            "{name}: hip reaction {hip_f:.3} BW, residual {:?}",
            r.residual_force_n
        );
        if name == "standing" {
            // Half the weight above the hip plus muscle forces pressing the joint.
            assert!(hip_f > 0.3, "{hip_f}");
        }
    }
}

/// With the arms moved by their markers, the Newton–Euler pass still closes at the root:
/// the arms' wrench on the HAT is part of the pass (a dynamic walking frame, single
/// stance, no residuals).
#[test]
fn reactions_close_at_the_root_with_prescribed_arms() {
    let r = real_trial();
    let arms = r.arms.cloned().expect("arms prescribed");
    let mut fs = FrameSolver::new(
        r.model,
        r.muscles,
        r.subject,
        &crate::dynamics::DynamicsSettings::default(),
    )
    .unwrap();
    fs.compute_reactions = true;
    fs.arm_loads = Some(arms);
    let spline = TrajectorySpline::new(r.q, r.rate);
    let bw = r.subject.body_weight();
    for k in [75usize, 120, 180] {
        let res = fs.solve_state(k, 0.0, &spline.state(k), &Vector3::x());
        assert!(
            res.solver.status.ok() && res.solver.attempts == 1,
            "frame {k}"
        );
        let re = res.reactions.as_ref().unwrap();
        let (f, m) = (Vector3::from(re[0].force), Vector3::from(re[0].moment));
        assert!(f.norm() < 1e-5 * bw, "frame {k}: root force {f}");
        assert!(m.norm() < 1e-5 * bw, "frame {k}: root moment {m}");
    }
}

/// The predicted ground reaction summed over the feet is the whole body's m·(a_CoM − g),
/// with the CoM acceleration taken independently by central differences of the model's
/// forward-kinematics CoM (arms rigid in the HAT, so the model carries every mass); the
/// whole-body comparison with the plates then measures the kinematics, not the
/// recruitment.
#[test]
fn real_trial_sum_of_feet_is_the_com_acceleration() {
    let ctx = crate::testdata::bundled();
    let model = &ctx.reference.model;
    let q = &ctx.reference.ik.q_filtered;
    let rate = ctx.trial.marker_rate_hz;
    let s = crate::dynamics::DynamicsSettings::default();
    let res =
        super::solve_trial_with_arms(model, &ctx.muscles, q, rate, ctx.subject, &s, None).unwrap();
    let com: Vec<Vector3<f64>> = q.iter().map(|q| model.com(&model.forward(q))).collect();
    let mass: f64 = model.inertia.iter().map(|b| b.mass).sum();
    let bw = res.body_weight_n;
    assert!((mass * inverse::GRAVITY - bw).abs() < 1e-6 * bw);
    let h = 1.0 / rate;
    let mut checked = 0;
    let mut worst: f64 = 0.0;
    for k in 2..q.len() - 2 {
        let f = &res.frames[k];
        if !f.residual_free() {
            continue;
        }
        let a = (com[k + 1] - 2.0 * com[k] + com[k - 1]) / (h * h);
        let expect = mass * (a + Vector3::new(0.0, 0.0, inverse::GRAVITY));
        let pred: Vector3<f64> = f.feet.iter().map(|x| Vector3::from(x.force_world_n)).sum();
        worst = worst.max((pred - expect).norm() / bw);
        checked += 1;
    }
    assert!(checked > 200, "{checked} frames");
    assert!(worst < 0.01, "sum of feet vs m(a_CoM − g): {worst:.4} BW");
    // Against the plates' sum where they measure the whole reaction.
    let w = validate::compare_whole_body(&res, &ctx.whole_body).expect("whole-body frames");
    eprintln!("whole body vs plates: {w:?}");
    assert!(w.n >= 60, "{}", w.n);
    assert!(w.r.iter().all(|r| *r > 0.8), "{:?}", w.r);
}

/// Issue 13: a foot dorsiflexed by 15° through a whole stance keeps its vertical force.
/// The offset ramps in (raised cosine) during the swing before the stance, holds through
/// it and ramps out in the swing after, so only the stance foot's posture changes. With
/// the thesis' printed window (`z_hi` 0.03 m, 0.5 m/s) the disturbed push-off has no
/// point in the window and the residual actuators carry the body (r well below .97).
#[test]
fn dorsiflexed_stance_keeps_the_vertical_force() {
    let r = real_trial();
    let s = crate::dynamics::DynamicsSettings::recruitment(FrictionModel::Actuators, 3);
    let solve = |q: &[Vec<f64>], s: &crate::dynamics::DynamicsSettings| {
        super::solve_trial_with_arms(r.model, r.muscles, q, r.rate, r.subject, s, r.arms).unwrap()
    };
    let base = solve(r.q, &s);
    let loaded = |k: usize| base.frames[k].feet[0].force[2] >= validate::STANCE_MIN_FZ_BW;
    // The first whole right stance with 20 unloaded frames before and after it.
    let n = base.frames.len();
    let ramp = 20;
    let start = (ramp..n)
        .find(|&k| loaded(k) && (k - ramp..k).all(|j| !loaded(j)))
        .expect("a right stance after a swing");
    let end = (start..n).find(|&k| !loaded(k)).expect("the stance ends");
    assert!(end + ramp <= n && (end..end + ramp).all(|k| !loaded(k)));
    assert!(end - start > 40, "a whole stance: frames {start}..{end}");
    let ia = r.model.coord_id("ankle_angle_r").unwrap();
    let offset = |k: usize| {
        let w = |u: f64| 0.5 - 0.5 * (std::f64::consts::PI * u.clamp(0.0, 1.0)).cos();
        let up = w((k as f64 - (start - ramp) as f64) / ramp as f64);
        let down = w(((end + ramp) as f64 - k as f64) / ramp as f64);
        15f64.to_radians() * up.min(down)
    };
    // MyoLeg's ankle angle is dorsiflexion positive.
    let q: Vec<Vec<f64>> =
        r.q.iter()
            .enumerate()
            .map(|(k, row)| {
                let mut row = row.clone();
                row[ia] += offset(k);
                row
            })
            .collect();
    // r of the right foot's Fz over the stance, disturbed against undisturbed.
    let fz_r = |base: &DynamicsResult, d: &DynamicsResult| -> f64 {
        let (a, b): (Vec<f64>, Vec<f64>) = (start..end)
            .map(|k| {
                (
                    base.frames[k].feet[0].force[2],
                    d.frames[k].feet[0].force[2],
                )
            })
            .unzip();
        crate::numeric::stats::pearson(&a, &b)
    };
    let r_new = fz_r(&base, &solve(&q, &s));
    let mut old = s;
    old.contact.height_window_m = [-0.10, 0.03];
    old.contact.velocity_limit = 0.5;
    old.contact.transition_ratios = [0.5, 0.5];
    let r_old = fz_r(&solve(r.q, &old), &solve(&q, &old));
    eprintln!(
        "right stance frames {start}..{end}: r(Fz) {r_new:.3} (thesis' printed window: {r_old:.3})"
    );
    assert!(r_new >= 0.97, "r(Fz) {r_new:.3}");
    assert!(r_old < 0.9, "the old window should fail this: r {r_old:.3}");
}

/// The root-row infeasibility certificate changes nothing but the work: on the bundled
/// walk, every frame's forces, activations, residuals and statuses equal those of the
/// same solver without it, bit for bit, while it skips the solvers on most residual
/// frames (cone and five actuators, p = 3).
#[test]
fn certified_frames_are_solved_exactly_as_without_the_certificate() {
    let r = real_trial();
    // The muscles at their strength, and at a fifth of it: then most residual frames lack
    // muscle, not contact, and only the whole program's certificate (from its p = 2
    // twin) proves them (the first 150 frames).
    for (friction, weak) in [
        (FrictionModel::Cone, false),
        (FrictionModel::Actuators, false),
        (FrictionModel::Cone, true),
    ] {
        let s = crate::dynamics::DynamicsSettings::recruitment(friction, 3);
        let spline = TrajectorySpline::new(r.q, r.rate);
        let ex = super::progression_direction(r.model, r.q);
        let mut with = FrameSolver::new(r.model, r.muscles, r.subject, &s).unwrap();
        let mut without = FrameSolver::new(r.model, r.muscles, r.subject, &s).unwrap();
        with.arm_loads = r.arms.cloned();
        without.arm_loads = r.arms.cloned();
        without.recruiter.root.clear();
        without.recruiter.scales.clear();
        if weak {
            for f in with.f0.iter_mut().chain(without.f0.iter_mut()) {
                *f *= 0.2;
            }
        }
        let frames = if weak { 150 } else { r.q.len() };
        let mut residual_frames = 0;
        for i in 0..frames {
            let st = spline.state(i);
            let a = with.solve_state(i, 0.0, &st, &ex);
            let b = without.solve_state(i, 0.0, &st, &ex);
            residual_frames += usize::from(b.solver.attempts > 1);
            // Debug strings: exact (shortest round-trip digits), and NaN (an unloaded
            // foot's CoP) equals NaN.
            let out = |f: &FrameResult| {
                format!(
                    "{:?} {:?} {:?} {:?}",
                    f.feet, f.activation, f.residual_force_n, f.residual_moment_nm
                )
            };
            assert_eq!(out(&a), out(&b), "{friction:?} frame {i}");
            assert_eq!(
                (a.solver.status, a.solver.first_status, a.solver.attempts),
                (b.solver.status, b.solver.first_status, b.solver.attempts),
                "{friction:?} frame {i}"
            );
        }
        let certified = with.certified_infeasible();
        let twin = with.recruiter.certified_by_twin;
        println!(
            "{friction:?}{}: {certified} of {residual_frames} residual frames certified, \
             {twin} by the p = 2 twin",
            if weak { ", muscles at 20 %" } else { "" }
        );
        assert_eq!(without.certified_infeasible(), 0);
        assert!(
            certified * 2 > residual_frames,
            "{certified} of {residual_frames}"
        );
        assert!(with.native_counts().1 < without.native_counts().1);
        if weak {
            assert!(twin * 4 > residual_frames, "{twin} of {residual_frames}");
        }
    }
}
