//! Benchmark of the IMU tracker (issue must-show 5): tracking frames/s on one core for
//! 7 and 8 sensors, rigid, soft and unconstrained joints, with and without the smoother;
//! simulate + track + dynamics (p = 3) frames/s; and, measured in the same run as a
//! reference for other machines, the IMU simulation and the dynamics alone. Best of
//! `--reps` runs (default 3). One figure a line.
//!
//! `cargo run --release -p i2s-biomech --example bench_tracking [FILE.c3d] [--reps N]
//! [--job]` (a GaitNormal_*.c3d of the thesis gets its subject: 62 kg, 1.73 m, plates at
//! 12 Hz; `--job`: only the reference and the whole job, for timing builds side by side).
use std::time::Instant;

mod common;

use i2s_biomech::dynamics::DynamicsSettings;
use i2s_biomech::imu::Configuration;
use i2s_biomech::tracking::pipeline::{simulate_and_track, ImuSetup};
use i2s_biomech::tracking::{JointModel, TrackerSettings};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let path = args
        .iter()
        .find(|a| a.ends_with(".c3d"))
        .cloned()
        .unwrap_or("data/gait/overground_pig_fullbody.c3d".into());
    let reps: usize = args
        .iter()
        .position(|a| a == "--reps")
        .and_then(|i| args.get(i + 1))
        .and_then(|v| v.parse().ok())
        .unwrap_or(3);
    let job_only = args.iter().any(|a| a == "--job");
    let (s, data) = common::load(&path);
    let ds = DynamicsSettings::default();
    println!(
        "trial {path}: {} frames at {} Hz, best of {reps}",
        data.reference.ik.q_filtered.len(),
        data.trial.marker_rate_hz
    );
    let best = |f: &dyn Fn() -> f64| (0..reps).map(|_| f()).fold(f64::INFINITY, f64::min);
    // Same-run references: the dynamics alone (p = 3) on the marker-based kinematics.
    let n = data.reference.ik.q_filtered.len() as f64;
    let dyn_s = best(&|| {
        let t0 = Instant::now();
        data.solve(&data.reference.ik.q_filtered, &ds).unwrap();
        t0.elapsed().as_secs_f64()
    });
    println!(
        "reference: dynamics alone (p = 3): {:.0} frames/s",
        n / dyn_s
    );
    let knee = TrackerSettings::default().knee_position_sd_m;
    let joints = [
        ("soft", JointModel::Soft { sd_rad: 0.02 }, knee),
        (
            "soft, knee positions exact,",
            JointModel::Soft { sd_rad: 0.02 },
            0.0,
        ),
        ("rigid", JointModel::Rigid, knee),
        ("unconstrained", JointModel::Unconstrained, knee),
    ];
    for trunk in [false, true].into_iter().filter(|_| !job_only) {
        for (jn, jm, kp) in joints {
            for smoother in [false, true] {
                let mut setup = ImuSetup::new(Configuration::Anterior, &s.ik);
                setup.trunk_sensor = trunk;
                setup.tracker.joints = jm;
                setup.tracker.knee_position_sd_m = kp;
                setup.tracker.smoother = smoother;
                let mut sensors = 0;
                let (mut tr, mut sim) = (f64::INFINITY, f64::INFINITY);
                let mut samples = 0;
                for r in 0..reps {
                    let t = simulate_and_track(&data, &setup, &[], 1 + r as u64).unwrap();
                    tr = tr.min(t.track_s);
                    sim = sim.min(t.simulate_s);
                    sensors = t.sensors.len();
                    samples = t.samples;
                }
                println!(
                    "tracking {sensors} sensors, {jn} joints, smoother {}: {:.0} frames/s (simulation {:.0} frames/s)",
                    if smoother { "on " } else { "off" },
                    samples as f64 / tr,
                    samples as f64 / sim
                );
            }
        }
    }
    if !job_only {
        let setup = ImuSetup::new(Configuration::Anterior, &s.ik);
        let t = simulate_and_track(&data, &setup, &[], 1).unwrap();
        let d = data.solve(&t.q_filtered, &ds).unwrap();
        let r = data.solve(&data.reference.ik.q_filtered, &ds).unwrap();
        println!(
            "native solver on the tracked kinematics: {} solved, {} fell back to Clarabel, {} frames with residual actuators (reference kinematics: {} / {} / {})",
            d.native_solved, d.native_fallbacks, d.frames_with_residuals, r.native_solved, r.native_fallbacks, r.frames_with_residuals
        );
    }
    // The whole job: simulate + track (defaults: soft joints, smoother) + dynamics; and,
    // as a same-run reference, with the knee positions exact (the tracker before
    // `knee_position_sd_m`).
    let job = |setup: &ImuSetup| {
        best(&|| {
            let t0 = Instant::now();
            let t = simulate_and_track(&data, setup, &[], 1).unwrap();
            data.solve(&t.q_filtered, &ds).unwrap();
            t0.elapsed().as_secs_f64()
        })
    };
    for trunk in [false, true] {
        let mut setup = ImuSetup::new(Configuration::Anterior, &s.ik);
        setup.trunk_sensor = trunk;
        let mut exact = setup.clone();
        exact.tracker.knee_position_sd_m = 0.0;
        let whole_exact = job(&exact);
        let whole = job(&setup);
        let k = if trunk && data.reference.ik.trunk.is_measured() {
            8
        } else {
            7
        };
        println!(
            "simulate + track + dynamics (p = 3), {k} sensors: {:.0} frames/s (knee positions exact: {:.0})",
            n / whole,
            n / whole_exact
        );
        // Where a job's time goes (one more run, same settings).
        let t0 = Instant::now();
        let t = simulate_and_track(&data, &setup, &[], 1).unwrap();
        let st = t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        let d = data.solve(&t.q_filtered, &ds).unwrap();
        let dy = t1.elapsed().as_secs_f64();
        let res: Vec<_> = d.frames.iter().filter(|f| f.solver.attempts > 1).collect();
        let res_s: f64 = res.iter().map(|f| f.solver.time_s).sum();
        println!(
            "  {k} sensors, one job: simulation {:.0} ms, tracking {:.0} ms, trunk model and filter {:.0} ms, dynamics {:.0} ms ({} frames with residual actuators: {:.0} ms of solver time; {} certified infeasible, {} handed to Clarabel)",
            t.simulate_s * 1e3,
            t.track_s * 1e3,
            (st - t.simulate_s - t.track_s) * 1e3,
            dy * 1e3,
            res.len(),
            res_s * 1e3,
            d.certified_infeasible,
            d.native_fallbacks
        );
    }
}
