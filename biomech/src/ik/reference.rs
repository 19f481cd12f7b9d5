//! Reference kinematics of a trial: marker table, anthropometry and landmarks from the
//! marker set, scaling, registration and the IK over all frames.

use nalgebra::Vector3;

use super::registration;
use super::settings::IkSettings;
use super::solver::*;
use crate::model::scaling::{Anthropometry, JointCentres, Landmarks, MarkerTable, ScaleReport};
use crate::model::{Model, ModelError, HAT};

/// The subject model and its IK.
#[derive(Debug, Clone)]
pub struct Reference {
    pub model: Model,
    pub joint_centres: JointCentres,
    pub scale: ScaleReport,
    pub ik: IkResult,
    /// HAT landmarks from the upper-body markers (calibration frames), if the trial has
    /// them: what placed the HAT's parts ([`crate::model::bsip::hat_inertia`]).
    pub upper_body: Option<crate::model::bsip::UpperBody>,
    /// The subject measurements the model was scaled with.
    pub anthropometry: Anthropometry,
    /// The landmark marker names used.
    pub landmarks: Landmarks,
    /// The trial's markers outside the marker set (head, arms) in the frame of the IK
    /// (same ground correction), not gap-filled; filled by
    /// [`crate::assemble::load_reference`], empty otherwise.
    pub upper_markers: Vec<crate::trial::MarkerTrack>,
}

impl Reference {
    /// The same reference for body mass `mass_kg`: every segment mass and inertia scales
    /// with the body mass (Dumas 2007 and the Plug-in-Gait fractions are fractions of it,
    /// on unchanged segment lengths), and nothing else depends on it — no new IK.
    pub fn rescale_body_mass(&mut self, mass_kg: f64) {
        let k = mass_kg / self.anthropometry.body_mass;
        for b in &mut self.model.inertia {
            b.mass *= k;
            b.inertia *= k;
        }
        self.anthropometry.body_mass = mass_kg;
    }
}

/// Full reference-kinematics pipeline on marker data: scale, register markers, IK (with
/// optional offset optimisation), residuals, filtering.
#[allow(clippy::too_many_arguments)]
pub fn reference_kinematics(
    base: &Model,
    table: &MarkerTable,
    specs: &[MarkerSpec],
    landmarks: &Landmarks,
    anthro: &Anthropometry,
    rate_hz: f64,
    first_frame_time: f64,
    s: &IkSettings,
) -> Result<Reference, ModelError> {
    s.validate()?;
    if table.n_frames == 0 {
        return Err(ModelError::Input("no frames".into()));
    }
    // The trunk: measured when the set puts markers on it that the trial has, else a
    // model. A modelled trunk uses no upper-body marker at all (not for the IK, not to
    // place the HAT's parts, not for the arms): the HAT is the neutral default, its frame
    // the pelvis' at zero lumbar angles, as on a lower-body trial.
    let trunk_data = specs
        .iter()
        .any(|sp| is_trunk_segment(&sp.segment) && table.index(&sp.name).is_some());
    let trunk = s.trunk.resolve(trunk_data)?;
    let (specs, landmarks) = if trunk.is_measured() {
        (specs.to_vec(), landmarks.clone())
    } else {
        (
            specs
                .iter()
                .filter(|sp| !is_trunk_segment(&sp.segment))
                .cloned()
                .collect(),
            without_upper_body(landmarks),
        )
    };
    let (specs, landmarks) = (specs.as_slice(), &landmarks);
    let frames = s.registration.frames(table.n_frames);
    let mut anthro = anthro.clone();
    anthro.mass_fractions = s.mass_convention.fractions();
    let anthro = &anthro;
    let (model, jc, mut scale) =
        crate::model::scaling::scale_to_subject(base, table, landmarks, anthro, &frames)?;
    if s.mass_convention == crate::model::bsip::MassConvention::Winter2009 {
        scale.mass_convention = s.mass_convention;
    }
    // Upper-body markers that are not IK markers are registered on the HAT too, only to
    // place its segments (mass distribution of the HAT, [`crate::model::bsip::hat_inertia`]).
    let mut all_specs = specs.to_vec();
    if s.hat_from_markers {
        for n in registration::upper_body_names(landmarks) {
            if table.index(&n).is_some() && !all_specs.iter().any(|x| x.name == n) {
                all_specs.push(MarkerSpec {
                    name: n,
                    segment: HAT.into(),
                    foot: false,
                });
            }
        }
    }
    let registered = registration::register_markers(
        &model, table, &all_specs, &jc, landmarks, anthro, &frames, s,
    )?;
    let mut model = model;
    let mut upper_body = None;
    if s.hat_from_markers {
        if let Some(ub) = registration::upper_body(&model, &registered, landmarks, anthro) {
            upper_body = Some(ub.clone());
            let hat = model.body_id(HAT)?;
            let bo = anthro.bsip();
            model.inertia[hat] = crate::model::bsip::hat_inertia(&bo, Some(&ub));
            scale.hat_from_markers = true;
            if s.mass_convention == crate::model::bsip::MassConvention::PlugInGait {
                if let Some(v) =
                    crate::model::bsip::plug_in_gait_inertias(&model, &bo, &model.inertia, &ub)
                {
                    model.inertia = v;
                    scale.mass_convention = crate::model::bsip::MassConvention::PlugInGait;
                }
            }
        }
    }
    scale.hat_com = {
        let h = model.inertia[model.body_id(HAT)?];
        [h.com.x, h.com.y, h.com.z]
    };
    let mut markers: Vec<ModelMarker> = registered
        .into_iter()
        .filter(|m| specs.iter().any(|x| x.name == m.name))
        .collect();
    let locked = locked_coords(&model, trunk);
    let (mut q, mut iters) = ik_frames(&model, &markers, table, &locked, &s.solver);
    let calib: Vec<Vector3<f64>> = markers.iter().map(|m| m.local).collect();
    for _ in 0..s.offset_iterations {
        update_offsets(&model, &mut markers, &calib, table, &q, s.max_offset_change);
        (q, iters) = ik_frames(&model, &markers, table, &locked, &s.solver);
    }
    let (res, rms) = residuals(&model, &markers, table, &q);
    use crate::model::trunk::TrunkSource;
    let trunk_pitch_rad = if matches!(trunk, TrunkSource::Upright | TrunkSource::Balanced) {
        crate::model::trunk::apply_upright(
            &model,
            &mut q,
            rate_hz,
            s.trunk_smoothing_s,
            s.trunk_pitch,
            s.trunk_counter_rotation,
        )?
    } else {
        0.0
    };
    let q_filtered = filter_coords(&q, s.filter_cutoff_hz, rate_hz)?;
    let poses = poses_of(&model, &q);
    let ik = IkResult {
        time: (0..table.n_frames)
            .map(|f| first_frame_time + f as f64 / rate_hz)
            .collect(),
        coord_names: model.coords.iter().map(|c| c.name.clone()).collect(),
        q,
        q_filtered,
        segment_names: model.bodies.iter().map(|b| b.name.clone()).collect(),
        poses,
        marker_names: markers.iter().map(|m| m.name.clone()).collect(),
        residuals: res,
        rms,
        iterations: iters,
        // A balanced trunk is upright until the assembly adds the balance (it needs the
        // mass model): the label says what these kinematics are.
        trunk: if trunk == TrunkSource::Balanced {
            TrunkSource::Upright
        } else {
            trunk
        },
        trunk_pitch_rad,
        markers,
    };
    Ok(Reference {
        model,
        joint_centres: jc,
        scale,
        ik,
        upper_body,
        anthropometry: anthro.clone(),
        landmarks: landmarks.clone(),
        upper_markers: Vec::new(),
    })
}

/// Whether a marker-set segment name is the trunk (the HAT).
fn is_trunk_segment(segment: &str) -> bool {
    segment == HAT || segment == "hat"
}

/// Landmarks without the upper body (trunk, head, arms).
fn without_upper_body(l: &Landmarks) -> Landmarks {
    Landmarks {
        c7: None,
        clav: None,
        t10: None,
        strn: None,
        head: Vec::new(),
        shoulder: None,
        elbow: None,
        wrist: None,
        finger: None,
        ..l.clone()
    }
}

/// Marker specs from a [`crate::trial::MarkerSet`] (segment and foot flag per marker).
/// The set's per-marker `weight` and `foot_weight` are not used here: IK weights come from
/// [`IkSettings`].
pub fn specs_from_markerset(ms: &crate::trial::MarkerSet) -> Vec<MarkerSpec> {
    ms.markers
        .iter()
        .map(|(name, d)| MarkerSpec {
            name: name.clone(),
            segment: d.segment.clone(),
            foot: d.foot,
        })
        .collect()
}

/// Marker table from trial marker tracks (m, NaN = missing).
pub fn table_from_tracks(tracks: &[crate::trial::MarkerTrack]) -> Result<MarkerTable, ModelError> {
    MarkerTable::from_tracks(
        tracks
            .iter()
            .map(|t| (t.name.as_str(), t.positions.as_slice())),
    )
}

/// Anthropometry from a trial's subject data (mass, height from `PROCESSING`). Knee and
/// ankle widths are not kept by [`crate::trial::Trial`]; pass the file's parameter table
/// (`trial::c3d::ParamTable::parse(bytes)`) to read `PROCESSING:{R,L}KneeWidth` /
/// `{R,L}AnkleWidth` (mm), else they stay `None` and [`Anthropometry`]'s defaults apply.
/// Sex is not recorded in C3D: the default (male) table is used.
pub fn anthropometry_from_trial(
    trial: &crate::trial::Trial,
    params: Option<&crate::trial::c3d::ParamTable>,
) -> Anthropometry {
    let d = Anthropometry::default();
    let w = |n: &str| {
        params
            .and_then(|p| p.float("PROCESSING", n))
            .filter(|v| v.is_finite() && *v > 0.0)
            .map(|v| v / 1000.0)
    };
    Anthropometry {
        body_mass: trial.subject.mass_kg.unwrap_or(d.body_mass),
        stature: trial.subject.height_m.unwrap_or(d.stature),
        knee_width: [w("RKneeWidth"), w("LKneeWidth")],
        ankle_width: [w("RAnkleWidth"), w("LAnkleWidth")],
        ..d
    }
}

/// Scaling landmarks from a marker set's `[landmarks]` (thigh/shank markers as the set
/// names them, else Plug-in-Gait's THI/TIB; the upper-body names keep the Plug-in-Gait
/// defaults of [`Landmarks`]).
pub fn landmarks_from_markerset(ms: &crate::trial::MarkerSet) -> Landmarks {
    let l = &ms.landmarks;
    let pair = |r: &str, l: &str| [r.to_string(), l.to_string()];
    let d = Landmarks::default();
    let or = |v: &Option<String>, default: &String| v.clone().unwrap_or_else(|| default.clone());
    Landmarks {
        thigh: [or(&l.r_thigh, &d.thigh[0]), or(&l.l_thigh, &d.thigh[1])],
        tibia: [or(&l.r_tibia, &d.tibia[0]), or(&l.l_tibia, &d.tibia[1])],
        asis: pair(&l.r_asis, &l.l_asis),
        psis: match (&l.r_psis, &l.l_psis) {
            (Some(r), Some(lp)) => Some(pair(r, lp)),
            _ => None,
        },
        sacrum: l.sacrum.clone(),
        knee: pair(&l.r_knee, &l.l_knee),
        ankle: pair(&l.r_ankle, &l.l_ankle),
        heel: pair(&l.r_heel, &l.l_heel),
        toe: pair(&l.r_toe, &l.l_toe),
        ..Landmarks::default()
    }
}

/// The reference pipeline on a loaded trial (pure): markers via [`table_from_tracks`],
/// specs via [`specs_from_markerset`], landmarks via [`landmarks_from_markerset`],
/// anthropometry via [`anthropometry_from_trial`] without widths (defaults), bundled
/// MyoLeg model. Use [`reference_from_trial_with`] to pass measured widths or another model.
pub fn reference_from_trial(
    trial: &crate::trial::Trial,
    markerset: &crate::trial::MarkerSet,
    settings: &IkSettings,
) -> Result<Reference, ModelError> {
    reference_from_trial_with(
        &Model::myoleg(),
        trial,
        markerset,
        &anthropometry_from_trial(trial, None),
        settings,
    )
}

/// [`reference_from_trial`] with an explicit base model and anthropometry.
pub fn reference_from_trial_with(
    base: &Model,
    trial: &crate::trial::Trial,
    markerset: &crate::trial::MarkerSet,
    anthro: &Anthropometry,
    settings: &IkSettings,
) -> Result<Reference, ModelError> {
    let table = table_from_tracks(&trial.markers)?;
    reference_kinematics(
        base,
        &table,
        &specs_from_markerset(markerset),
        &landmarks_from_markerset(markerset),
        anthro,
        trial.marker_rate_hz,
        trial.first_frame_time_s,
        settings,
    )
}
