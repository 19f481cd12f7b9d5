//! Marker registration: where each trial marker sits on its segment (MyoLeg has no
//! Plug-in-Gait markers).
//!
//! Over the calibration frames ([`super::RegistrationOptions`], default: all frames):
//! 1. Place the scaled model by a *landmark IK* (the same solver as eq. 2.23) whose targets
//!    are the marker-derived joint centres and bony landmarks ([`crate::model::scaling`]):
//!    femur origin ↔ HJC, knee point (tibia offset in the femur) ↔ KJC, talus offset in the
//!    tibia ↔ AJC (weight [`JOINT_CENTRE_WEIGHT`]); KJC + d_knee·lateral ↔ KNE,
//!    AJC + d_ankle·lateral ↔ ANK, MyoLeg sites RASI/LASI ↔ ASIS markers, mid(RPSI, LPSI)
//!    sites ↔ mid-PSIS or SACR, RCAL/LCAL ↔ HEE, model toe point ↔ TOE (weight 1). The
//!    lumbar joint is held at 0.
//! 2. Torso orientation: the pelvis orientation turned by the shortest-arc rotation
//!    (eq. 3.10) that takes the pelvis +y axis onto the direction lumbar joint →
//!    mid(C7, CLAV) (≈ C7/T1 joint centre); if those markers are absent, the pelvis
//!    orientation.
//! 3. Each marker's local position `p_m = H_b⁻¹ r_m` is averaged over the frames where
//!    it is visible.

use super::settings::IkSettings;
use super::solver::{self as ik, MarkerSpec, ModelMarker};
use crate::model::scaling::{
    model_heel_point, model_toe_point, Anthropometry, JointCentres, Landmarks, MarkerTable,
};
use crate::model::{bsip, Model, ModelError, Result, HAT};
use nalgebra::{Isometry3, UnitQuaternion, Vector3};

/// Weight of joint-centre targets in the landmark IK.
pub const JOINT_CENTRE_WEIGHT: f64 = 10.0;

/// Virtual markers and, per marker, its target in every frame.
pub type LandmarkSet = (Vec<ModelMarker>, Vec<Vec<Vector3<f64>>>);

/// Virtual markers for the landmark IK and their per-frame targets.
pub fn landmark_markers(
    m: &Model,
    t: &MarkerTable,
    jc: &JointCentres,
    lm: &Landmarks,
    a: &Anthropometry,
) -> Result<LandmarkSet> {
    landmark_markers_with(m, t, jc, lm, a, false)
}

/// [`landmark_markers`], with the heel and toe points on the sole when `on_sole`.
pub fn landmark_markers_with(
    m: &Model,
    t: &MarkerTable,
    jc: &JointCentres,
    lm: &Landmarks,
    a: &Anthropometry,
    on_sole: bool,
) -> Result<LandmarkSet> {
    let foot_point = |p: Vector3<f64>, s: usize| -> Result<Vector3<f64>> {
        if on_sole {
            crate::model::sole_point(m, s, p)
        } else {
            Ok(p)
        }
    };
    let get = |n: &str| -> Result<Vec<Vector3<f64>>> {
        t.get(n)
            .map(|v| v.to_vec())
            .ok_or_else(|| ModelError::Input(format!("landmark marker {n} missing")))
    };
    let mut mk = Vec::new();
    let mut tg = Vec::new();
    let mut add =
        |name: &str, body: usize, local: Vector3<f64>, w: f64, target: Vec<Vector3<f64>>| {
            mk.push(ModelMarker {
                name: name.to_string(),
                body,
                local,
                weight: w,
                foot: false,
            });
            tg.push(target);
        };
    let pelvis = m.body_id("pelvis")?;
    add(
        "lm_rasi",
        pelvis,
        m.site("RASI")?.pos,
        1.0,
        get(&lm.asis[0])?,
    );
    add(
        "lm_lasi",
        pelvis,
        m.site("LASI")?.pos,
        1.0,
        get(&lm.asis[1])?,
    );
    let psis_model = 0.5 * (m.site("RPSI")?.pos + m.site("LPSI")?.pos);
    let post = match &lm.psis {
        Some([r, l]) if t.get(r).is_some() && t.get(l).is_some() => {
            let (r, l) = (get(r)?, get(l)?);
            r.iter().zip(&l).map(|(a, b)| 0.5 * (a + b)).collect()
        }
        _ => match &lm.sacrum {
            Some(s) => get(s)?,
            None => return Err(ModelError::Input("no PSIS pair or sacrum marker".into())),
        },
    };
    add("lm_post", pelvis, psis_model, 1.0, post);
    for s in 0..2 {
        let side = ["r", "l"][s];
        let lat = Vector3::z() * if s == 0 { 1.0 } else { -1.0 };
        let femur = m.body_id(&format!("femur_{side}"))?;
        let tibia = m.body_id(&format!("tibia_{side}"))?;
        let calcn = m.body_id(&format!("calcn_{side}"))?;
        let knee_pt = m.bodies[tibia].pos;
        let ankle_pt = m.bodies[m.body_id(&format!("talus_{side}"))?].pos;
        add(
            "lm_hjc",
            femur,
            Vector3::zeros(),
            JOINT_CENTRE_WEIGHT,
            jc.hip[s].clone(),
        );
        add(
            "lm_kjc",
            femur,
            knee_pt,
            JOINT_CENTRE_WEIGHT,
            jc.knee[s].clone(),
        );
        add(
            "lm_kne",
            femur,
            knee_pt + lat * a.knee_offset(s),
            1.0,
            get(&lm.knee[s])?,
        );
        add(
            "lm_ajc",
            tibia,
            ankle_pt,
            JOINT_CENTRE_WEIGHT,
            jc.ankle[s].clone(),
        );
        add(
            "lm_ank",
            tibia,
            ankle_pt + lat * a.ankle_offset(s),
            1.0,
            get(&lm.ankle[s])?,
        );
        add(
            "lm_hee",
            calcn,
            foot_point(model_heel_point(m, s)?, s)?,
            1.0,
            get(&lm.heel[s])?,
        );
        add(
            "lm_toe",
            calcn,
            foot_point(model_toe_point(m, s)?, s)?,
            1.0,
            get(&lm.toe[s])?,
        );
    }
    Ok((mk, tg))
}

/// Register the markers of `specs` present in `t` (see module docs).
#[allow(clippy::too_many_arguments)]
pub fn register_markers(
    m: &Model,
    t: &MarkerTable,
    specs: &[MarkerSpec],
    jc: &JointCentres,
    lm: &Landmarks,
    a: &Anthropometry,
    frames: &[usize],
    s: &IkSettings,
) -> Result<Vec<ModelMarker>> {
    let (vm, vt) = landmark_markers_with(m, t, jc, lm, a, s.registration.foot_points_on_sole)?;
    let (lo, hi) = m.bounds();
    let locked: Vec<bool> = m
        .coords
        .iter()
        .map(|c| c.name.starts_with("lumbar_"))
        .collect();
    let torso = m.body_id(HAT)?;
    let c7 = lm.c7.as_deref().and_then(|n| t.get(n));
    let clav = lm.clav.as_deref().and_then(|n| t.get(n));
    let present: Vec<(usize, &MarkerSpec, usize)> = specs
        .iter()
        .filter_map(|sp| t.index(&sp.name).map(|i| (i, sp)))
        .map(|(i, sp)| m.body_id(&sp.segment).map(|b| (i, sp, b)))
        .collect::<Result<_>>()?;
    let mut sum = vec![Vector3::zeros(); present.len()];
    let mut cnt = vec![0usize; present.len()];
    let mut q: Option<Vec<f64>> = None;
    let mut targets = vec![Vector3::zeros(); vm.len()];
    for &f in frames {
        for (k, tr) in vt.iter().enumerate() {
            targets[k] = tr[f];
        }
        let mut qf = match &q {
            Some(p) => p.clone(),
            None => ik::initial_guess(m, &vm, &targets),
        };
        let sol = ik::solve_frame(m, &vm, &targets, &mut qf, &lo, &hi, &locked, &s.solver);
        if sol.n_markers < 6 {
            continue;
        }
        q = Some(qf.clone());
        let poses = m.forward(&qf);
        let mut torso_pose = poses.body[torso];
        if let (Some(c7), Some(clav)) = (c7, clav) {
            let top = 0.5 * (c7[f] + clav[f]);
            let dir = top - torso_pose.translation.vector;
            let up = poses.body[0].rotation * Vector3::y();
            if let Some(r) = UnitQuaternion::rotation_between(&up, &dir) {
                torso_pose =
                    Isometry3::from_parts(torso_pose.translation, r * poses.body[0].rotation);
            }
        }
        for (k, (i, _, b)) in present.iter().enumerate() {
            let x = t.data[*i][f];
            if !x.iter().all(|v| v.is_finite()) {
                continue;
            }
            let h = if *b == torso {
                torso_pose
            } else {
                poses.body[*b]
            };
            sum[k] += h.inverse_transform_point(&x.into()).coords;
            cnt[k] += 1;
        }
    }
    let mut out = Vec::new();
    for (k, (_, sp, b)) in present.iter().enumerate() {
        if cnt[k] == 0 {
            continue;
        }
        out.push(ModelMarker {
            name: sp.name.clone(),
            body: *b,
            local: sum[k] / cnt[k] as f64,
            weight: if sp.foot {
                s.foot_weight
            } else {
                s.marker_weight
            },
            foot: sp.foot,
        });
    }
    if out.len() < 6 {
        return Err(ModelError::Input(format!(
            "only {} markers could be registered (need ≥ 6)",
            out.len()
        )));
    }
    Ok(out)
}

/// Depth of the gleno-humeral centre below the acromion (SHO) marker centre, m, for a
/// reference-stature subject (scaled by S/S_ref); close to Plug-in-Gait's default shoulder
/// offset plus marker radius.
pub const SHOULDER_DEPTH: f64 = 0.05;
/// Half the elbow width (lateral epicondyle → elbow centre, before the marker radius), m.
pub const ELBOW_HALF_WIDTH: f64 = 0.035;

/// Upper-body marker names of `lm` that are not already IK markers: they are registered on
/// the HAT only to place its segments ([`upper_body`]).
pub fn upper_body_names(lm: &Landmarks) -> Vec<String> {
    let mut v: Vec<String> = lm.head.clone();
    for p in [&lm.shoulder, &lm.elbow, &lm.finger].into_iter().flatten() {
        v.extend(p.iter().cloned());
    }
    if let Some(w) = &lm.wrist {
        for s in w {
            v.extend(s.iter().cloned());
        }
    }
    v.extend(lm.c7.iter().cloned());
    v.extend(lm.clav.iter().cloned());
    v.extend(lm.t10.iter().cloned());
    v.extend(lm.strn.iter().cloned());
    v
}

/// HAT landmarks ([`bsip::UpperBody`], HAT frame) from markers registered on the torso
/// (calibration-frame means). `None` if C7 or CLAV is not registered on the torso (then
/// the HAT keeps the default neutral posture). Joint centres: CJC by
/// [`bsip::cervical_joint_centre`]; gleno-humeral = SHO − y·(SHOULDER_DEPTH·k + r);
/// elbow = ELB ∓ z·(ELBOW_HALF_WIDTH·k + r) (medial); wrist = mid(WRA, WRB); hand end =
/// FIN; head = centroid of the head markers present (r = marker radius, k = S/S_ref).
/// The raw C7, CLAV, T10 and STRN positions are kept for the Plug-in-Gait thorax
/// ([`bsip::plug_in_gait_inertias`]).
pub fn upper_body(
    m: &Model,
    markers: &[ModelMarker],
    lm: &Landmarks,
    a: &Anthropometry,
) -> Option<bsip::UpperBody> {
    let torso = m.body_id(HAT).ok()?;
    let get = |n: &str| {
        markers
            .iter()
            .find(|x| x.name == n && x.body == torso)
            .map(|x| x.local)
    };
    let c7 = get(lm.c7.as_deref()?)?;
    let clav = get(lm.clav.as_deref()?)?;
    let k = a.stature / bsip::reference_stature(a.sex);
    let r = 0.5 * a.marker_diameter;
    let mut ub = bsip::UpperBody {
        cjc: Some(bsip::cervical_joint_centre(c7, clav, Vector3::z(), a.sex)),
        c7: Some(c7),
        clav: Some(clav),
        t10: lm.t10.as_deref().and_then(get),
        strn: lm.strn.as_deref().and_then(get),
        ..Default::default()
    };
    let heads: Vec<Vector3<f64>> = lm.head.iter().filter_map(|n| get(n)).collect();
    if !heads.is_empty() {
        ub.head = Some(heads.iter().sum::<Vector3<f64>>() / heads.len() as f64);
    }
    for s in 0..2 {
        let side = if s == 0 { 1.0 } else { -1.0 };
        ub.shoulder[s] = lm
            .shoulder
            .as_ref()
            .and_then(|p| get(&p[s]))
            .map(|p| p - Vector3::y() * (SHOULDER_DEPTH * k + r));
        ub.elbow[s] = lm
            .elbow
            .as_ref()
            .and_then(|p| get(&p[s]))
            .map(|p| p - Vector3::z() * side * (ELBOW_HALF_WIDTH * k + r));
        ub.wrist[s] = lm
            .wrist
            .as_ref()
            .and_then(|w| Some(0.5 * (get(&w[s][0])? + get(&w[s][1])?)));
        ub.hand_end[s] = lm.finger.as_ref().and_then(|p| get(&p[s]));
    }
    Some(ub)
}
