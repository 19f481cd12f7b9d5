//! Inverse dynamics with GRF prediction: frames per second per core (single thread).
//!
//! `cargo run -p i2s-biomech --release --example bench_dynamics`
//!
//! Main figures (`dynamics_frames_per_s_per_core p=…`): the bundled over-ground gait trial
//! through the product's `TrialData::solve` (the assembled trial with IK and prescribed
//! arms built once beforehand, not timed), the whole per-frame dynamics — spline state,
//! FK, M(q), h, moment arms, contact model, conic program(s) including retries with
//! residual actuators — with the default exact friction cone. Further lines: the pyramid
//! variant and a synthetic worst case (standing sway, all 50 contact points active in
//! every frame). A breakdown of where the time goes is printed to stderr.
//!
//! Every figure is printed for both recruitment solvers: `solver=clarabel` (the default
//! path) and `solver=native` (the specialised interior-point method of
//! `dynamics::native`, Clarabel as fallback; the pipeline setting
//! `recruitment_solver`, default `native`).

use std::time::Instant;

use i2s_biomech::dynamics::{
    self, DynamicsSettings, FrameSolver, FrictionModel, RecruitmentSolver, SubjectScale,
};
use i2s_biomech::model::Model;
use i2s_biomech::muscle::MuscleSet;
use i2s_biomech::numeric::spline::TrajectorySpline;
use nalgebra::{DVector, Vector3};

fn settings(friction: FrictionModel, p: u32, native: bool) -> DynamicsSettings {
    let mut s = DynamicsSettings::recruitment(friction, p);
    s.recruit.solver = if native {
        RecruitmentSolver::Native
    } else {
        RecruitmentSolver::Clarabel
    };
    s
}

fn main() {
    // The bundled gait trial assembled with the default settings (reference kinematics,
    // arms moved by their markers); its `solve` is what every job runs.
    let ctx = i2s_biomech::testdata::bundled();
    let q = &ctx.reference.ik.q_filtered;
    let reps = 3;
    for (friction, ftag) in [
        (FrictionModel::Cone, ""),
        (FrictionModel::Pyramid, " friction=pyramid"),
        (FrictionModel::Actuators, " friction=actuators"),
    ] {
        for p in [2u32, 3] {
            for native in [false, true] {
                let tag = format!(
                    "{ftag} solver={}",
                    if native { "native" } else { "clarabel" }
                );
                let s = settings(friction, p, native);
                let t = Instant::now();
                let mut res = None;
                for _ in 0..reps {
                    res = Some(ctx.solve(q, &s).expect("dynamics"));
                }
                let el = t.elapsed().as_secs_f64() / reps as f64;
                let res = res.expect("ran");
                let n = res.frames.len() as f64;
                println!("dynamics_frames_per_s_per_core p={p}{tag} {:.0}", n / el);
                let iters: u32 = res.frames.iter().map(|f| f.solver.iterations).sum();
                eprintln!(
                    "  [gait{tag} p={p}] {:.0} µs/frame, solver {:.0}%, {:.1} iterations/frame, {} of {} frames with residual actuators, {} failed",
                    1e6 * el / n,
                    100.0 * res.solver_time_s / el,
                    iters as f64 / n,
                    res.frames_with_residuals,
                    res.frames.len(),
                    res.frames_failed
                );
            }
        }
    }

    // Synthetic worst case: every frame has all 50 points active.
    let model = Model::myoleg();
    let muscles = MuscleSet::myoleg(&model).expect("muscles");
    let q0 = dynamics::standing_pose(&model).expect("standing pose");
    let n = 200;
    let samples: Vec<Vec<f64>> = (0..n)
        .map(|i| {
            let mut q = q0.clone();
            q[0] += 0.005 * (std::f64::consts::PI * i as f64 / 100.0).sin();
            q
        })
        .collect();
    let spline = TrajectorySpline::new(&samples, 100.0);
    let states: Vec<_> = (0..n).map(|i| spline.state(i)).collect();
    let subject = SubjectScale::of_model(&model, 1.77);
    for p in [2u32, 3] {
        for native in [false, true] {
            let mut fs = FrameSolver::new(
                &model,
                &muscles,
                subject,
                &settings(FrictionModel::Cone, p, native),
            )
            .expect("setup");
            let t = Instant::now();
            let mut iters = 0;
            let mut solver_s = 0.0;
            for (i, s) in states.iter().enumerate() {
                let r = std::hint::black_box(fs.solve_state(i, 0.0, s, &Vector3::x()));
                iters += r.solver.iterations;
                solver_s += r.solver.time_s;
            }
            let el = t.elapsed().as_secs_f64();
            let name = if native { "native" } else { "clarabel" };
            println!(
                "dynamics_frames_per_s_per_core p={p} case=double_stance_50_points solver={name} {:.0}",
                n as f64 / el
            );
            eprintln!(
                "  [double stance p={p} solver={name}] solver {:.0}%, {:.1} iterations/frame",
                100.0 * solver_s / el,
                iters as f64 / n as f64
            );
        }
    }

    // Breakdown of the non-solver stages (per frame).
    let reps = 2000;
    let t = Instant::now();
    for i in 0..reps {
        let s = &states[i % n];
        let poses = model.forward(&s.q);
        let e = dynamics::inverse::equations_of_motion(&model, &poses, &s.q, &s.qd);
        std::hint::black_box(&e.mass * DVector::from_column_slice(&s.qdd) + &e.bias);
    }
    let eom = t.elapsed().as_secs_f64() / reps as f64;
    let t = Instant::now();
    for i in 0..reps {
        let s = &states[i % n];
        let poses = model.forward(&s.q);
        std::hint::black_box(muscles.lengths_and_moment_arms(&model, &poses, &s.q));
    }
    let arms = t.elapsed().as_secs_f64() / reps as f64;
    eprintln!(
        "  per frame: FK + M(q) + h {:.1} µs, FK + muscle moment arms {:.1} µs",
        eom * 1e6,
        arms * 1e6
    );
}
