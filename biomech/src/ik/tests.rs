//! Tests of the IK stage.

#![allow(unused_imports)]

use super::registration;
use super::solver::*;
use super::*;
use crate::model::scaling::{Anthropometry, JointCentres, Landmarks, MarkerTable, ScaleReport};
use crate::model::{Model, ModelError, HAT};
use crate::numeric::stats::{centered_rmse, pearson};
use nalgebra::{DMatrix, DVector, Isometry3, Matrix3, Rotation3, UnitQuaternion, Vector3};

mod cases {
    use super::*;

    fn synthetic_markers(m: &Model) -> Vec<ModelMarker> {
        let mut v = Vec::new();
        let pts = [
            Vector3::new(0.05, 0.02, 0.03),
            Vector3::new(-0.03, -0.1, -0.04),
            Vector3::new(0.02, -0.2, 0.05),
            Vector3::new(0.1, 0.05, -0.02),
        ];
        for (bi, b) in m.bodies.iter().enumerate() {
            if b.name.starts_with("patella") || b.name.starts_with("toes") {
                continue;
            }
            for (k, p) in pts.iter().enumerate() {
                v.push(ModelMarker {
                    name: format!("{}_{k}", b.name),
                    body: bi,
                    local: *p,
                    weight: if b.name.starts_with("calcn") {
                        3.0
                    } else {
                        1.0
                    },
                    foot: b.name.starts_with("calcn"),
                });
            }
        }
        v
    }

    fn targets(m: &Model, mk: &[ModelMarker], q: &[f64]) -> Vec<Vector3<f64>> {
        let p = m.forward(q);
        mk.iter()
            .map(|x| m.point_world(&p, x.body, &x.local))
            .collect()
    }

    fn true_q(m: &Model) -> Vec<f64> {
        let mut q = vec![0.0; m.nq()];
        let set = |q: &mut Vec<f64>, n: &str, v: f64| q[m.coord_id(n).unwrap()] = v;
        set(&mut q, "pelvis_tx", 0.4);
        set(&mut q, "pelvis_ty", 0.2);
        set(&mut q, "pelvis_tz", 0.93);
        set(&mut q, "pelvis_rotation", 0.3);
        set(&mut q, "pelvis_tilt", -0.1);
        set(&mut q, "pelvis_list", 0.05);
        set(&mut q, "lumbar_extension", 0.1);
        set(&mut q, "lumbar_bending", -0.05);
        set(&mut q, "lumbar_rotation", 0.08);
        set(&mut q, "hip_flexion_r", 0.5);
        set(&mut q, "hip_adduction_r", 0.05);
        set(&mut q, "hip_rotation_r", -0.1);
        set(&mut q, "knee_angle_r", 0.8);
        set(&mut q, "ankle_angle_r", 0.15);
        set(&mut q, "subtalar_angle_r", 0.05);
        set(&mut q, "hip_flexion_l", -0.2);
        set(&mut q, "hip_adduction_l", -0.03);
        set(&mut q, "hip_rotation_l", 0.1);
        set(&mut q, "knee_angle_l", 0.2);
        set(&mut q, "ankle_angle_l", -0.2);
        set(&mut q, "subtalar_angle_l", -0.08);
        q
    }

    #[test]
    fn ik_recovers_known_q() {
        let m = Model::myoleg();
        let mk = synthetic_markers(&m);
        let qt = true_q(&m);
        let tg = targets(&m, &mk, &qt);
        // Cold start from the Kabsch pelvis guess.
        let mut q = initial_guess(&m, &mk, &tg);
        let (lo, hi) = m.bounds();
        let locked = vec![false; m.nq()];
        let sol = solve_frame(
            &m,
            &mk,
            &tg,
            &mut q,
            &lo,
            &hi,
            &locked,
            &SolverSettings::default(),
        );
        for k in 0..m.nq() {
            assert!(
                (q[k] - qt[k]).abs() <= 1e-6,
                "{}: {} vs {} ({sol:?})",
                m.coords[k].name,
                q[k],
                qt[k]
            );
        }
        assert!(sol.cost < 1e-12);
    }

    #[test]
    fn ik_respects_joint_limits() {
        let m = Model::myoleg();
        let mk = synthetic_markers(&m);
        let mut qt = true_q(&m);
        let k = m.coord_id("knee_angle_r").unwrap();
        let a = m.coord_id("ankle_angle_l").unwrap();
        qt[k] = -0.3; // hyperextension beyond the 0 bound
        qt[a] = 0.9; // dorsiflexion beyond 0.5236
        let tg = targets(&m, &mk, &qt);
        let mut q = qt.clone();
        q[k] = 0.5;
        q[a] = 0.0;
        let (lo, hi) = m.bounds();
        let sol = solve_frame(
            &m,
            &mk,
            &tg,
            &mut q,
            &lo,
            &hi,
            &vec![false; m.nq()],
            &SolverSettings::default(),
        );
        for i in 0..m.nq() {
            assert!(
                q[i] >= lo[i] && q[i] <= hi[i],
                "{} out of range",
                m.coords[i].name
            );
        }
        assert_eq!(q[k], 0.0);
        assert!((q[a] - hi[a]).abs() < 1e-12);
        assert!(
            sol.cost > 1e-6,
            "targets are unreachable, cost must stay positive"
        );
    }

    #[test]
    fn locked_coordinates_stay() {
        let m = Model::myoleg();
        let mk = synthetic_markers(&m);
        let qt = true_q(&m);
        let tg = targets(&m, &mk, &qt);
        let mut q = qt.clone();
        let lumbar = m.coord_id("lumbar_extension").unwrap();
        q[lumbar] = 0.0;
        let locked: Vec<bool> = m
            .coords
            .iter()
            .map(|c| c.name.starts_with("lumbar"))
            .collect();
        let (lo, hi) = m.bounds();
        solve_frame(
            &m,
            &mk,
            &tg,
            &mut q,
            &lo,
            &hi,
            &locked,
            &SolverSettings::default(),
        );
        assert_eq!(q[lumbar], 0.0);
    }

    #[test]
    fn pelvis_pose_roundtrip() {
        let m = Model::myoleg();
        let qt = true_q(&m);
        let h = m.forward(&qt).body[0];
        let mut q = vec![0.0; m.nq()];
        set_pelvis_pose(&m, &mut q, &h);
        for k in 0..6 {
            assert!((q[k] - qt[k]).abs() < 1e-9, "{k}");
        }
    }

    #[test]
    fn stats_helpers() {
        let a = [1.0, 2.0, 3.0, 4.0];
        let b = [2.0, 4.0, 6.0, 8.0];
        assert!((pearson(&a, &b) - 1.0).abs() < 1e-12);
        let (r, off) = centered_rmse(&a, &[0.0, 1.0, 2.0, 3.0]);
        assert!(r.abs() < 1e-12 && (off - 1.0).abs() < 1e-12);
    }

    pub(crate) const BUNDLED: &str = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../data/gait/overground_pig_fullbody.c3d"
    );

    /// The bundled trial via [`crate::trial::Trial`] and the knee/ankle widths of its
    /// parameter table.
    pub(crate) fn load_bundled() -> (crate::trial::Trial, Anthropometry) {
        let bytes = std::fs::read(BUNDLED).expect("bundled c3d");
        let t = crate::trial::Trial::from_c3d_bytes(&bytes, BUNDLED, &Default::default())
            .expect("bundled trial");
        let p = crate::trial::c3d::ParamTable::parse(&bytes).unwrap();
        let a = anthropometry_from_trial(&t, Some(&p));
        (t, a)
    }

    pub(crate) fn run_bundled(offset_iterations: usize) -> (Reference, IkReport) {
        run_bundled_with(&IkSettings {
            offset_iterations,
            ..IkSettings::default()
        })
    }

    pub(crate) fn run_bundled_with(s: &IkSettings) -> (Reference, IkReport) {
        let (t, a) = load_bundled();
        let ms = crate::trial::MarkerSet::builtin("plug_in_gait_full_body").unwrap();
        let r = reference_from_trial_with(&Model::myoleg(), &t, &ms, &a, s).unwrap();
        let rep = ik_report_for_trial(&t, &r).unwrap();
        (r, rep)
    }

    #[test]
    fn mass_convention_setting() {
        let s: IkSettings = serde_json::from_str(r#"{"mass_convention":"plug_in_gait"}"#).unwrap();
        assert_eq!(
            s.mass_convention,
            crate::model::bsip::MassConvention::PlugInGait
        );
        assert_eq!(
            IkSettings::default().mass_convention,
            crate::model::bsip::MassConvention::Dumas2007
        );
    }

    #[test]
    fn trial_adapters() {
        let (t, a) = load_bundled();
        assert!((a.body_mass - 63.6).abs() < 1e-3 && (a.stature - 1.58).abs() < 1e-9);
        let ms = crate::trial::MarkerSet::builtin("plug_in_gait_full_body").unwrap();
        let specs = specs_from_markerset(&ms);
        let rk = specs.iter().find(|s| s.name == "RTOE").unwrap();
        assert!(rk.foot && rk.segment == "calcn_r");
        assert!(specs.iter().any(|s| s.name == "C7" && s.segment == "torso"));
        let table = table_from_tracks(&t.markers).unwrap();
        assert_eq!(table.n_frames, t.n_frames);
        let rasi = table.get("RASI").unwrap();
        assert_eq!(rasi[10].x, t.marker("RASI").unwrap().positions[10][0]);
        let lm = landmarks_from_markerset(&ms);
        assert_eq!(lm.asis, ["RASI".to_string(), "LASI".to_string()]);
        assert_eq!(vicon_angle_references(&t).len(), 6);
        let com = vicon_com(&t).unwrap();
        assert!(
            com[0][2] > 0.5 && com[0][2] < 1.5,
            "CoM height in m: {:?}",
            com[0]
        );
        // The convenience entry point (default widths) runs and reports.
        let r = reference_from_trial(&t, &ms, &IkSettings::default()).unwrap();
        let rep = ik_report_for_trial(&t, &r).unwrap();
        assert_eq!(rep.joints.len(), 6);
        assert!(rep.com_rmse_m.is_some() && r.scale.hat_from_markers);
    }

    #[test]
    fn bundled_trial_meets_targets() {
        let (r, rep) = run_bundled(0);
        eprintln!("{}", serde_json::to_string_pretty(&rep).unwrap());
        assert_eq!(rep.frames, 337);
        assert!(
            rep.residuals.mean_rms < 0.015,
            "mean RMS {}",
            rep.residuals.mean_rms
        );
        assert!(
            rep.residuals.max_rms < 0.03,
            "max RMS {}",
            rep.residuals.max_rms
        );
        assert_eq!(rep.joints.len(), 6);
        for j in &rep.joints {
            let rmin = if j.coordinate.starts_with("ankle") {
                0.90
            } else {
                0.95
            };
            assert!(j.pearson_r >= rmin, "{j:?}");
            assert!(j.rmse_centered_deg <= 5.0, "{j:?}");
        }
        // Default (Dumas) convention: ≈ 6 cm vs Vicon's PiG CoM; the 2 cm target with the
        // PiG convention is `bundled_trial_com`.
        assert!(
            rep.com_rmse_m.unwrap() <= 0.10,
            "CoM RMSE {:?}",
            rep.com_rmse_xyz_m
        );
        assert_eq!(r.ik.trunk, crate::model::trunk::TrunkSource::Measured);
        let csv = kinematics_csv(&r.model, &r.ik, true);
        assert!(csv.starts_with("time_s,pelvis_tx_m"));
        assert_eq!(csv.lines().count(), 338);
        let rc = residuals_csv(&r.ik);
        assert!(rc.lines().next().unwrap().contains("RKNE_mm"));
    }

    /// Target: whole-body CoM vs Vicon `CentreOfMass` RMSE ≤ 2 cm, with the Plug-in-Gait
    /// mass convention (`IkSettings::mass_convention = PlugInGait`): 1.89 cm (x 1.49, y
    /// 0.32, z 1.11 cm; mean bias 1.6 cm posterior, 1.0 cm low). With the default Dumas
    /// convention it is 5.96 cm, almost all antero-posterior: a convention difference, not a
    /// placement bug (see `scratch_diag::hat_diag`). Our knee/ankle centres match PiG's
    /// within 3 mm; Plug-in-Gait puts the thorax (35.5 % of mass) on an axis through its
    /// origin at CLAV (jugular notch) parallel to mid(T10,STRN)→mid(C7,CLAV), i.e. at the
    /// front of the trunk, and the pelvis CoM near the hips, whereas Dumas puts the thorax
    /// on the L5/S1→C7/T1 axis.
    #[test]
    fn bundled_trial_com() {
        let (r, rep) = run_bundled_with(&IkSettings {
            mass_convention: crate::model::bsip::MassConvention::PlugInGait,
            ..IkSettings::default()
        });
        eprintln!(
            "PiG CoM RMSE {:?} xyz {:?} convention {:?}",
            rep.com_rmse_m, rep.com_rmse_xyz_m, r.scale.mass_convention
        );
        let tot: f64 = r.model.inertia.iter().map(|b| b.mass).sum();
        assert!((tot - 63.6).abs() < 1e-4, "{tot}");
        {
            let c = vicon_com(&load_bundled().0).unwrap();
            let mut b = Vector3::zeros();
            for (f, q) in r.ik.q_filtered.iter().enumerate() {
                let p = r.model.forward(q);
                let d = r.model.com(&p) - Vector3::new(c[f][0], c[f][1], c[f][2]);
                b += p.body[0].rotation.inverse() * d / c.len() as f64;
            }
            eprintln!("mean bias (pelvis axes) {b:?}");
        }
        assert!(
            rep.com_rmse_m.unwrap() <= 0.02,
            "CoM RMSE {:?}",
            rep.com_rmse_xyz_m
        );
    }

    #[test]
    #[ignore = "diagnostic printout"]
    fn debug_com() {
        let (r, _) = run_bundled(0);
        let (t, _) = load_bundled();
        let c: Vec<[f64; 3]> = t.model_output("CentreOfMass").unwrap().values.clone();
        let mut mean = Vector3::zeros();
        for (f, q) in r.ik.q_filtered.iter().enumerate() {
            let p = r.model.forward(q);
            let d = r.model.com(&p) - Vector3::new(c[f][0], c[f][1], c[f][2]) / 1000.0;
            mean += d / 337.0;
            if f % 60 == 0 {
                let pr = p.body[0].rotation;
                eprintln!("f{f} d {:?} local {:?}", d, pr.inverse() * d);
            }
        }
        eprintln!("mean {mean:?}");
        // Antero-posterior position (pelvis x axis) of both CoMs relative to the T10–STRN
        // midpoint and to STRN.
        let mm = |n: &str| -> Vec<[f64; 3]> {
            t.marker(n)
                .unwrap()
                .positions
                .iter()
                .map(|p| [p[0] * 1e3, p[1] * 1e3, p[2] * 1e3])
                .collect()
        };
        let (t10, strn) = (mm("T10"), mm("STRN"));
        let (mut ours, mut vic, mut st) = (0.0, 0.0, 0.0);
        for (f, q) in r.ik.q_filtered.iter().enumerate() {
            let p = r.model.forward(q);
            let ax = p.body[0].rotation * Vector3::x();
            let v = |a: [f64; 3]| Vector3::new(a[0], a[1], a[2]) / 1000.0;
            let mid = 0.5 * (v(t10[f]) + v(strn[f]));
            ours += (r.model.com(&p) - mid).dot(&ax) / 337.0;
            vic += (v(c[f]) - mid).dot(&ax) / 337.0;
            st += (v(strn[f]) - mid).dot(&ax) / 337.0;
        }
        eprintln!("AP vs mid(T10,STRN): ours {ours:.4} vicon {vic:.4} strn {st:.4}");
        for (i, b) in r.model.bodies.iter().enumerate() {
            eprintln!(
                "{} m {:.2} com {:?}",
                b.name, r.model.inertia[i].mass, r.model.inertia[i].com
            );
        }
    }

    #[test]
    fn bundled_trial_with_offset_optimisation() {
        let (_, rep) = run_bundled(3);
        eprintln!(
            "offsets: mean {} max {}",
            rep.residuals.mean_rms, rep.residuals.max_rms
        );
        assert!(
            rep.residuals.mean_rms < 0.01,
            "mean RMS {}",
            rep.residuals.mean_rms
        );
        for j in &rep.joints {
            let rmin = if j.coordinate.starts_with("ankle") {
                0.90
            } else {
                0.95
            };
            assert!(j.pearson_r >= rmin && j.rmse_centered_deg <= 5.0, "{j:?}");
        }
    }
}
mod scratch_diag {
    use nalgebra::{Matrix3, Vector3};
    #[test]
    #[ignore]
    fn hat_diag() {
        let (r, _) = super::cases::run_bundled(0);
        let p = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../data/gait/overground_pig_fullbody.c3d"
        );
        let t = crate::trial::Trial::from_c3d_file(p, &Default::default()).unwrap();
        let mk = |n: &str, f: usize| {
            let a = t.marker(n).unwrap().positions[f];
            Vector3::new(a[0], a[1], a[2])
        };
        let out = |n: &str, f: usize| {
            let a = t.model_output(n).unwrap().values[f];
            Vector3::new(a[0], a[1], a[2]) / 1000.0
        };
        let m = &r.model;
        let hat = m.body_id("torso").unwrap();
        let n = t.n_frames;
        let mut acc = std::collections::BTreeMap::<String, Vector3<f64>>::new();
        let mut add = |k: &str, v: Vector3<f64>| {
            *acc.entry(k.to_string()).or_insert(Vector3::zeros()) += v / n as f64
        };
        let mut dist = std::collections::BTreeMap::<String, f64>::new();
        let mut addd = |k: &str, v: f64| *dist.entry(k.to_string()).or_insert(0.0) += v / n as f64;
        for f in 0..n {
            let q = &r.ik.q_filtered[f];
            let ps = m.forward(q);
            let pel = ps.body[0];
            let rot = pel.rotation.inverse();
            let ljc = ps.body[hat].translation.vector;
            // local (pelvis axes) coords relative to LJC
            let loc = |v: Vector3<f64>| rot * (v - ljc);
            let com = m.com(&ps);
            add("com_ours", loc(com));
            add("com_vicon", loc(out("CentreOfMass", f)));
            add(
                "hat_com_ours",
                loc(m.point_world(&ps, hat, &m.inertia[hat].com)),
            );
            add(
                "pelvis_com_ours",
                loc(m.point_world(&ps, 0, &m.inertia[0].com)),
            );
            for (i, b) in m.bodies.iter().enumerate() {
                if m.inertia[i].mass > 0.0 && i != 0 && i != hat {
                    add(
                        &format!("seg_{}", b.name),
                        loc(m.point_world(&ps, i, &m.inertia[i].com)),
                    );
                }
            }
            let c7 = mk("C7", f);
            let clav = mk("CLAV", f);
            add("C7", loc(c7));
            add("CLAV", loc(clav));
            add("T10", loc(mk("T10", f)));
            add("STRN", loc(mk("STRN", f)));
            let head = (mk("LFHD", f) + mk("RFHD", f) + mk("LBHD", f) + mk("RBHD", f)) / 4.0;
            add("head_c", loc(head));
            add("RSHO", loc(mk("RSHO", f)));
            add("LSHO", loc(mk("LSHO", f)));
            add("RELB", loc(mk("RELB", f)));
            add("RWR", loc(0.5 * (mk("RWRA", f) + mk("RWRB", f))));
            add("RFIN", loc(mk("RFIN", f)));
            for o in [
                "PELO", "TRXO", "HEDO", "RCLO", "LCLO", "RHUO", "RRAO", "RHNO", "RFEO", "RTIO",
                "RFOO",
            ] {
                add(&format!("pig_{o}"), loc(out(o, f)));
            }
            addd("|C7-CLAV|", (c7 - clav).norm());
            addd("|LJC-midC7CLAV|", (ljc - 0.5 * (c7 + clav)).norm());
            addd("|head_c - midC7CLAV|", (head - 0.5 * (c7 + clav)).norm());
            addd("|RSHO-RCLO|", (mk("RSHO", f) - out("RCLO", f)).norm());
            addd("|RELB-RHUO|", (mk("RELB", f) - out("RHUO", f)).norm());
            addd(
                "|RWR-RRAO|",
                (0.5 * (mk("RWRA", f) + mk("RWRB", f)) - out("RRAO", f)).norm(),
            );
            addd("|RFIN-RHNO|", (mk("RFIN", f) - out("RHNO", f)).norm());
            addd("|PELO-LJC|", (out("PELO", f) - ljc).norm());
            // PiG-like reconstruction (Dempster, PiG joint centres).
            let jc = &r.joint_centres;
            let mid_hip = 0.5 * (jc.hip[0][f] + jc.hip[1][f]);
            let pz = pel.rotation * Vector3::y();
            let l5 = mid_hip + pz * (jc.hip[0][f] - jc.hip[1][f]).norm() * 0.925;
            add("pig_L5", loc(l5));
            add("midHJC", loc(mid_hip));
            let upper = 0.5 * (c7 + clav);
            let lower = 0.5 * (mk("STRN", f) + mk("T10", f));
            let u = (upper - lower).normalize();
            let base_pt = if std::env::var("TRX").is_ok() {
                out("TRXO", f)
            } else {
                lower
            };
            let proj = |p: Vector3<f64>| base_pt + u * (p - base_pt).dot(&u);
            add(
                "knee_ours_minus_pig",
                loc(jc.knee[0][f]) - loc(out("RFEO", f)),
            );
            add(
                "ankle_ours_minus_pig",
                loc(jc.ankle[0][f]) - loc(out("RTIO", f)),
            );
            let (c7p, l5p) = (proj(c7), proj(l5));
            let fh = 0.5 * (mk("LFHD", f) + mk("RFHD", f));
            let bh = 0.5 * (mk("LBHD", f) + mk("RBHD", f));
            let mut variants = Vec::new();
            for (tv, tf) in [("t.63", 0.63), ("t.37", 0.37)] {
                for (pv, pf) in [("p.105", 0.105), ("p.895", 0.895)] {
                    let mut s = Vector3::zeros();
                    let mut w = 0.0;
                    let mut seg = |m: f64, c: Vector3<f64>| {
                        s += c * m;
                        w += m;
                    };
                    seg(0.355, c7p + (l5p - c7p) * tf);
                    seg(0.142, l5 + (mid_hip - l5) * pf);
                    seg(0.081, 0.5 * (fh + bh));
                    for (k, sd) in ["R", "L"].iter().enumerate() {
                        let pj = std::env::var("PJ").is_ok();
                        let kj = if pj {
                            out(&format!("{sd}FEO"), f)
                        } else {
                            jc.knee[k][f]
                        };
                        let aj = if pj {
                            out(&format!("{sd}TIO"), f)
                        } else {
                            jc.ankle[k][f]
                        };
                        seg(0.1, jc.hip[k][f] + (kj - jc.hip[k][f]) * 0.433);
                        seg(0.0465, kj + (aj - kj) * 0.433);
                        seg(0.0145, 0.5 * (aj + mk(&format!("{sd}TOE"), f)));
                        let sj = out(&format!("{sd}CLO"), f);
                        let ej = out(&format!("{sd}HUO"), f);
                        let wj = out(&format!("{sd}RAO"), f);
                        let hj = out(&format!("{sd}HNO"), f);
                        seg(0.028, sj + (ej - sj) * 0.436);
                        seg(0.016, ej + (wj - ej) * 0.43);
                        seg(0.006, wj + (hj - wj) * 0.506);
                    }
                    variants.push((format!("pigcom_{tv}_{pv}"), s / w));
                }
            }
            for (k, v) in variants {
                add(
                    &format!("{k}_minus_vicon"),
                    rot * (v - out("CentreOfMass", f)),
                );
            }
            let _ = Matrix3::<f64>::identity();
        }
        for (k, v) in &acc {
            eprintln!("{k:24} x {:+.4} y {:+.4} z {:+.4}", v.x, v.y, v.z);
        }
        for (k, v) in &dist {
            eprintln!("D {k:24} {v:.4}");
        }
        eprintln!("scale {:?}", r.scale.scales);
    }
}
