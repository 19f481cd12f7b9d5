//! What the tracker's contact rows contradict in a reference motion (module doc of
//! `i2s_biomech::tracking`, "Foot contact" and "Range limits").
//!
//! `cargo run --release -p i2s-biomech --example contact_slip [FILE.c3d]` (default: the
//! bundled walk) simulates the error-free, noise-free sensors (anterior) on the sensors'
//! source motion, detects each foot's rest samples from its own sensor as the tracker
//! does, and prints per foot how fast the heel, the 1st and 5th metatarsal heads, their
//! centroid, the lowest and the slowest of the three move in those samples (rms and mean
//! vector, cm/s, lab axes). It first prints the coordinates whose source motion comes
//! within 0.05 rad of, or passes, the model's range (the IK holds the ranges; its
//! low-passed motion may overshoot them).
mod common;

use i2s_biomech::imu::{self, Configuration, I2sError, SensorNoise};
use i2s_biomech::numeric::spline::TrajectorySpline;
use i2s_biomech::tracking::pipeline::{sensor_source, trial_mounts, ImuSetup};
use i2s_biomech::tracking::{detect_contact, foot_centre, foot_points};
use nalgebra::Vector3;

fn main() {
    let path = std::env::args()
        .nth(1)
        .unwrap_or("data/gait/overground_pig_fullbody.c3d".into());
    let (s, data) = common::load(&path);
    let model = &data.reference.model;
    let setup = ImuSetup::new(Configuration::Anterior, &s.ik);
    let rate = data.trial.marker_rate_hz;
    let mounts = trial_mounts(&data, &setup).unwrap();
    let pl: Vec<_> = mounts
        .iter()
        .map(|m| m.placement(I2sError::default()))
        .collect();
    let source = sensor_source(&data, &setup).unwrap();
    let imu_rate = setup.rate_at(rate);
    let sig = imu::simulate(
        model,
        &source,
        rate,
        &pl,
        imu_rate,
        &SensorNoise::xsens_mti1().scaled(0.0),
        1,
    )
    .unwrap();
    let spline = TrajectorySpline::new(&source, rate);
    let times = imu::sample_times(source.len(), rate, imu_rate);
    for (k, c) in model.coords.iter().enumerate() {
        let lo = source.iter().map(|q| q[k]).fold(f64::INFINITY, f64::min);
        let hi = source
            .iter()
            .map(|q| q[k])
            .fold(f64::NEG_INFINITY, f64::max);
        let close = lo - c.range.0 < 0.05 || c.range.1 - hi < 0.05;
        if close {
            println!(
                "{}: source {:.1}..{:.1}°, range {:.1}..{:.1}°",
                c.name,
                lo.to_degrees(),
                hi.to_degrees(),
                c.range.0.to_degrees(),
                c.range.1.to_degrees()
            );
        }
    }
    for (side, foot, body) in [(0usize, "foot_r", "calcn_r"), (1, "foot_l", "calcn_l")] {
        let i = sig.names.iter().position(|n| n == foot).unwrap();
        let rest = detect_contact(&sig.gyro[i], &sig.acc[i], imu_rate, &setup.tracker);
        let pts = foot_points(model, side).unwrap();
        let c = foot_centre(model, side).unwrap();
        let b = model.body_id(body).unwrap();
        let names = ["heel", "met1", "met5", "centre", "lowest", "slowest"];
        let mut sum = [0.0f64; 6];
        let mut sumv = [Vector3::zeros(); 6];
        let mut n = 0usize;
        for (k, &t) in times.iter().enumerate() {
            if !rest[k] {
                continue;
            }
            let st = spline.state_at(t);
            let poses = model.forward(&st.q);
            let m = model.motion(&poses, &st.q, &st.qd, &st.qdd, None);
            let mut v = Vec::new();
            let mut z = Vec::new();
            for lp in [pts[0], pts[1], pts[2], c] {
                let p = model.point_world(&poses, b, &lp);
                v.push(m[b].point_velocity(&p));
                z.push(p.z);
            }
            let lo = (0..3).min_by(|&a, &bb| z[a].total_cmp(&z[bb])).unwrap();
            let sl = (0..3)
                .min_by(|&a, &bb| v[a].norm().total_cmp(&v[bb].norm()))
                .unwrap();
            v.push(v[lo]);
            v.push(v[sl]);
            for j in 0..6 {
                sum[j] += v[j].norm_squared();
                sumv[j] += v[j];
            }
            n += 1;
        }
        print!("{foot}: {n} of {} samples rest;", times.len());
        for j in 0..6 {
            let mv = sumv[j] / n as f64 * 100.0;
            print!(
                " {} rms {:.1} mean ({:.1} {:.1} {:.1}) cm/s;",
                names[j],
                (sum[j] / n as f64).sqrt() * 100.0,
                mv.x,
                mv.y,
                mv.z
            );
        }
        println!();
    }
}
