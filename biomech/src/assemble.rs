//! Assembly of a trial for the dynamics: the trial read, its markers gap-filled and
//! corrected (thesis §3.2.4), the reference kinematics, the measured reactions per foot
//! with the clean-frame rules, the arms moved by their markers, the muscles and the
//! subject's scale. Everything a study's jobs on one trial share; pure apart from taking
//! the file's bytes.

use crate::dynamics::validate::MeasuredFoot;
use crate::dynamics::{self, DynamicsResult, SubjectScale};
use crate::ik::{self, Reference};
use crate::measured::{self, DroppedFrames, PlateMass};
use crate::model::Model;
use crate::muscle::MuscleSet;
use crate::trial::{self, FootOptions, GapOptions, MarkerSet, Side, Trial, TrialOptions};
use crate::{Error, Result};

/// Settings of the assembly: how the trial is read and prepared, the IK, and the
/// trial-level choices of the dynamics (arm swing, body mass, clean-frame margin).
#[derive(Debug, Clone)]
pub struct AssembleSettings {
    /// Reading the file: plate threshold and low-pass, vertical axis (subject overrides
    /// are passed separately).
    pub trial: TrialOptions,
    /// Gap filling of the marker set's markers.
    pub gaps: GapOptions,
    /// Analyse only the longest stretch with every required marker.
    pub trim_to_markers: bool,
    /// Level the marker volume by the foot markers' ground plane.
    pub ground_correction: bool,
    /// Move the foot markers onto the ground in flat stance.
    pub foot_marker_plane_correction: bool,
    /// Measure the sole offset from the stance frames, within ± `max_sole_offset_m`.
    pub sole_from_stance: bool,
    pub max_sole_offset_m: f64,
    /// Inverse kinematics.
    pub ik: ik::IkSettings,
    /// Move arms that have their markers as prescribed segments.
    pub arm_swing: bool,
    /// Use the mass the plates weigh for the dynamics.
    pub body_mass_from_plates: bool,
    /// Clean-frame rule: margin of the sole to its plate's edge, m.
    pub sole_plate_margin_m: f64,
    /// The contact model (the dynamics' own): which points are on the floor, for the
    /// clean-frame rules, the plates' mass and the balanced trunk's stance frames.
    pub contact: dynamics::contact::ContactSettings,
}

impl Default for AssembleSettings {
    fn default() -> Self {
        AssembleSettings {
            trial: TrialOptions::default(),
            gaps: GapOptions::default(),
            trim_to_markers: false,
            ground_correction: false,
            foot_marker_plane_correction: false,
            sole_from_stance: false,
            max_sole_offset_m: 0.04,
            ik: ik::IkSettings::default(),
            arm_swing: true,
            body_mass_from_plates: false,
            sole_plate_margin_m: 0.01,
            contact: Default::default(),
        }
    }
}

/// Everything a study's jobs share: the trial, its reference kinematics, the muscles
/// and the measured per-foot reactions.
pub struct TrialData {
    pub trial: Trial,
    pub reference: Reference,
    /// The model the dynamics run on: the reference model, with the HAT rebuilt without
    /// the arms that [`TrialData::arms`] moves by their markers.
    pub dynamics_model: crate::model::Model,
    /// Arm segments moved by their markers (setting `arm_swing`), if the trial has them.
    pub arms: Option<dynamics::arms::ArmLoads>,
    pub muscles: MuscleSet,
    pub subject: SubjectScale,
    /// Measured reaction per frame, `[right, left]`.
    pub measured: [Vec<MeasuredFoot>; 2],
    /// The whole ground reaction force per frame where the plates measure all of it
    /// ([`measured::whole_body_force`]).
    pub whole_body: Vec<Option<[f64; 3]>>,
    /// Frames that the plate assignment found clean but the model-based rules dropped.
    pub dropped: DroppedFrames,
    /// What the balanced trunk did, when the trunk is `balanced`.
    pub trunk_balance: Option<dynamics::balance::BalanceReport>,
    /// What the force plates weigh, when the trial allows it ([`measured::plate_mass`]).
    pub plate_mass: Option<PlateMass>,
    /// The subject's mass before any `body_mass = "force_plates"` (study, else file), kg.
    pub subject_mass_kg: Option<f64>,
}

impl TrialData {
    /// Assembles a trial from its file's bytes with the marker set `set`.
    pub fn build(
        bytes: &[u8],
        source: &str,
        set: &MarkerSet,
        settings: &AssembleSettings,
        mass_kg: Option<f64>,
        height_m: Option<f64>,
    ) -> Result<Self> {
        let (mut trial, mut reference) =
            load_reference(bytes, source, set, settings, mass_kg, height_m)?;
        // The balanced trunk's lateral bending needs the mass model: applied here, before
        // anything reads the kinematics. The IK left such a trunk upright (no trunk data,
        // `auto` or `balanced`).
        use crate::model::trunk::{TrunkModel, TrunkSource};
        let wants_balance = matches!(settings.ik.trunk, TrunkModel::Auto | TrunkModel::Balanced);
        let trunk_balance = if reference.ik.trunk == TrunkSource::Upright && wants_balance {
            let ik = &mut reference.ik;
            let r = dynamics::balance::balance_trunk(
                &reference.model,
                &mut ik.q_filtered,
                Some(&mut ik.q),
                trial.marker_rate_hz,
                settings.ik.trunk_balance_band,
                settings.ik.trunk_balance_sagittal,
                &settings.contact,
            )
            .map_err(|e| Error::Input(format!("{source}: balanced trunk: {e}")))?;
            ik.poses = crate::ik::poses_of(&reference.model, &ik.q);
            ik.trunk = TrunkSource::Balanced;
            Some(r)
        } else {
            None
        };
        let gaps = settings.gaps.clone();
        let prepared = trial.prepare_markers(set, &gaps)?;
        let feet = trial.foot_forces(set, &prepared, &FootOptions::default())?;
        let conv = |side: Side| -> Vec<MeasuredFoot> {
            feet.side(side)
                .iter()
                .map(|f| MeasuredFoot {
                    force: f.force,
                    cop: f.cop,
                    free_moment: f.free_moment,
                    clean: f.clean,
                })
                .collect()
        };
        let grid =
            measured::ReferenceGrid::new(&reference, trial.marker_rate_hz, &settings.contact)?;
        let plate_mass = measured::plate_mass(&trial, &feet, &reference, &grid);
        let whole_body = measured::whole_body_force(&trial, &feet, &grid);
        let subject_mass_kg = trial.subject.mass_kg;
        if settings.body_mass_from_plates {
            // The plates' mass for the dynamics: the same reference with the segment
            // masses of that body mass (IK, the grid and the forces do not depend on it).
            let m = measured::require_plate_mass(&trial, plate_mass)?.mass_kg;
            reference.rescale_body_mass(m);
            trial.subject.mass_kg = Some(m);
            trial.subject.mass_source = trial::ValueSource::Override;
        }
        let mut measured = [conv(Side::Right), conv(Side::Left)];
        let dropped = measured::clean_rules(
            &mut measured,
            &trial,
            &feet,
            &grid,
            settings.sole_plate_margin_m,
        );
        let arms = if settings.arm_swing {
            dynamics::arms::arm_loads(
                &trial,
                &reference,
                settings.ik.filter_cutoff_hz,
                settings.gaps.max_gap_frames,
            )?
        } else {
            None
        };
        let dynamics_model = match &arms {
            Some(a) => dynamics::arms::model_without_arms(&reference, a.sides)?,
            None => reference.model.clone(),
        };
        let muscles = MuscleSet::myoleg(&reference.model)?;
        let height = height_m
            .or(trial.subject.height_m)
            .ok_or_else(|| Error::Input(format!("{source}: subject height unknown")))?;
        let subject = SubjectScale::of_model(&reference.model, height);
        Ok(TrialData {
            trunk_balance,
            dynamics_model,
            arms,
            measured,
            whole_body,
            dropped,
            plate_mass,
            subject_mass_kg,
            trial,
            reference,
            muscles,
            subject,
        })
    }

    /// Inverse dynamics with GRF prediction on (possibly modified) filtered kinematics.
    pub fn solve(
        &self,
        q: &[Vec<f64>],
        settings: &dynamics::DynamicsSettings,
    ) -> Result<DynamicsResult> {
        dynamics::solve_trial_with_arms(
            &self.dynamics_model,
            &self.muscles,
            q,
            self.trial.marker_rate_hz,
            self.subject,
            settings,
            self.arms.as_ref(),
        )
        .map_err(|e| Error::Input(format!("{}: inverse dynamics: {e}", self.trial.source)))
    }

    /// Classic inverse dynamics with the measured reactions, compared with the file's
    /// Plug-in-Gait sagittal moments where it has them.
    pub fn measured_force_moments(&self) -> Result<Vec<crate::classic_id::MomentAgreement>> {
        let meas = [&self.measured[0][..], &self.measured[1][..]];
        let model = &self.reference.model;
        let tau = crate::classic_id::joint_torques(
            model,
            &self.reference.ik.q_filtered,
            self.trial.marker_rate_hz,
            meas,
        )?;
        // Normalised like the file's own moments: by the recorded mass, also when the
        // dynamics use the plates' mass.
        let mass = self
            .subject_mass_kg
            .or(self.trial.subject.mass_kg)
            .unwrap_or_else(|| model.total_mass());
        crate::classic_id::compare_with_vicon(model, &self.trial, &tau, meas, mass)
    }
}

/// Ground-plane and foot-marker plane corrections of the gap-filled markers before IK
/// (thesis §3.2.4), as enabled in `settings`:
/// - ground: the per-marker-centred SVD plane of the foot markers' contact candidates
///   ([`trial::ground::estimate_ground`] with `centre_per_marker`; heel and toe markers sit at
///   different heights above the sole, so pooling them would tilt the normal) is levelled
///   by rotating the whole marker volume about the candidates' centroid. The vertical
///   offset is kept: the force plates (and the contact model's ground `z = 0`) stay
///   where the lab calibration puts them; only the slope of the marker volume goes.
/// - foot-marker plane: each foot's contact markers are moved by constant foot-fixed
///   offsets onto `z = 0` in its flat-foot frames
///   ([`trial::PreparedMarkers::correct_foot_marker_planes`]).
///
/// Returns whether the foot-marker plane correction was applied (then the model's heel
/// and toe registration points go onto the sole,
/// [`crate::ik::RegistrationOptions::foot_points_on_sole`]).
pub fn correct_markers(
    prepared: &mut trial::PreparedMarkers,
    set: &MarkerSet,
    rate_hz: f64,
    settings: &AssembleSettings,
) -> (bool, Option<trial::ground::GroundCorrection>) {
    let opts = trial::GroundOptions {
        centre_per_marker: true,
        ..trial::GroundOptions::default()
    };
    let mut applied = None;
    if settings.ground_correction {
        let tracks: Vec<&[[f64; 3]]> = set
            .all_foot_markers()
            .iter()
            .filter_map(|m| prepared.track(m).map(|t| t.positions.as_slice()))
            .collect();
        if let Some(mut g) = trial::ground::estimate_ground(&tracks, rate_hz, &opts) {
            // Rotate about the centroid: t = c − R c.
            let c = g.centroid;
            let rc = g.apply_vector(c);
            g.translation = [c[0] - rc[0], c[1] - rc[1], c[2] - rc[2]];
            prepared.apply_ground(&g);
            applied = Some(g);
        }
    }
    let on_sole = settings.foot_marker_plane_correction
        && prepared
            .correct_foot_marker_planes(set, rate_hz, opts.max_speed_m_s)
            .is_ok();
    (on_sole, applied)
}

/// Loads a trial and builds its reference kinematics: gap filling per the marker set
/// (a required marker missing too long is an error naming marker and frames), subject
/// anthropometry from PROCESSING (knee/ankle widths when present), scaling, IK, filter.
pub fn load_reference(
    bytes: &[u8],
    source: &str,
    set: &MarkerSet,
    settings: &AssembleSettings,
    mass_kg: Option<f64>,
    height_m: Option<f64>,
) -> Result<(Trial, Reference)> {
    let opts = TrialOptions {
        mass_kg,
        height_m,
        ..settings.trial.clone()
    };
    let mut trial = Trial::from_c3d_bytes(bytes, source, &opts)?;
    let gaps = settings.gaps.clone();
    if settings.trim_to_markers {
        let (a, b) = trial.usable_frames(set, &gaps).ok_or_else(|| {
            Error::Input(format!(
                "{source}: no frame has every required marker of {}",
                set.name
            ))
        })?;
        trial.trim(a, b);
    }
    let mut prepared = trial.prepare_markers(set, &gaps)?;
    let (on_sole, ground) = correct_markers(&mut prepared, set, trial.marker_rate_hz, settings);
    let mut filled = trial.clone();
    // The set's markers gap-filled (and corrected); the trial's other markers (head,
    // arms: they place the HAT's mass and move the prescribed arms) with the same ground
    // correction, not gap-filled.
    let extra: Vec<trial::MarkerTrack> = trial
        .markers
        .iter()
        .filter(|m| !prepared.tracks.iter().any(|p| p.name == m.name))
        .map(|m| trial::MarkerTrack {
            name: m.name.clone(),
            positions: match &ground {
                Some(g) => g.apply_track(&m.positions),
                None => m.positions.clone(),
            },
        })
        .collect();
    filled.markers = prepared.tracks.clone();
    filled.markers.extend(extra.iter().cloned());
    let params = trial::c3d::ParamTable::parse(bytes).ok();
    let mut anthro = ik::anthropometry_from_trial(&trial, params.as_ref());
    if anthro.body_mass.is_nan()
        || anthro.body_mass <= 0.0
        || anthro.stature.is_nan()
        || anthro.stature <= 0.0
    {
        return Err(Error::Input(format!(
            "{source}: subject mass and height are needed (PROCESSING:Bodymass/Height, or [subject] mass_kg/height_m in the study)"
        )));
    }
    if let Some(m) = mass_kg {
        anthro.body_mass = m;
    }
    if let Some(h) = height_m {
        anthro.stature = h;
    }
    let mut iks = settings.ik.clone();
    iks.registration.foot_points_on_sole = on_sole;
    let reference = ik::reference_from_trial_with(&Model::myoleg(), &filled, set, &anthro, &iks)
        .map_err(|e| Error::Input(format!("{source}: reference kinematics: {e}")))?;
    let mut reference = reference;
    reference.upper_markers = extra;
    if settings.sole_from_stance {
        for (k, side) in [trial::Side::Right, trial::Side::Left]
            .into_iter()
            .enumerate()
        {
            let tracks: Vec<&[[f64; 3]]> = set
                .foot_markers(side)
                .iter()
                .filter_map(|m| prepared.track(m).map(|t| t.positions.as_slice()))
                .collect();
            let frames = trial::ground::flat_foot_frames(
                &tracks,
                trial.marker_rate_hz,
                trial::GroundOptions::default().max_speed_m_s,
            );
            if let Some(h) = stance_sole_height(&reference, k, &frames) {
                reference.model.sole_offset_m[k] =
                    h.clamp(-settings.max_sole_offset_m, settings.max_sole_offset_m);
            }
        }
    }
    Ok((trial, reference))
}

/// Median over `frames` of the mean height of foot `k`'s contact grid (25 points) in the
/// filtered reference kinematics; `None` without frames.
fn stance_sole_height(reference: &Reference, k: usize, frames: &[usize]) -> Option<f64> {
    use crate::dynamics::contact::ContactSet;
    let model = &reference.model;
    let set = ContactSet::myoleg(model, 25).ok()?;
    let q = &reference.ik.q_filtered;
    let mut h: Vec<f64> = frames
        .iter()
        .filter_map(|&f| q.get(f))
        .map(|qf| {
            let poses = model.forward(qf);
            let pts: Vec<f64> = (25 * k..25 * (k + 1))
                .map(|i| set.world(model, &poses, i).z)
                .collect();
            pts.iter().sum::<f64>() / pts.len() as f64
        })
        .filter(|v| v.is_finite())
        .collect();
    if h.is_empty() {
        return None;
    }
    h.sort_by(f64::total_cmp);
    Some(h[h.len() / 2])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testdata::{bundled, bundled_marker_set, bytes, PATH};

    /// The other-foot rule on its own: hide plate 2 (the left foot's plate) from the
    /// assignment, so that in the double stance after left foot strike (frames 94–106)
    /// the left foot stands on "the floor"; every right-foot frame there that the marker
    /// rules would keep must be dropped by the model's contact points, and none of the
    /// right foot's single-stance frames (60–88, left swinging).
    #[test]
    fn other_foot_on_unmeasured_ground_spoils_the_frame() {
        let ctx = bundled();
        let (trial, reference) = (&ctx.trial, &ctx.reference);
        let set = bundled_marker_set();
        let prepared = trial.prepare_markers(&set, &GapOptions::default()).unwrap();
        let mut feet = trial
            .foot_forces(&set, &prepared, &FootOptions::default())
            .unwrap();
        let plate2 = trial.plates.iter().position(|p| p.number == 2).unwrap();
        for a in &mut feet.assignment[plate2] {
            *a = None;
        }
        let n = trial.n_frames;
        let all_clean = || {
            vec![
                MeasuredFoot {
                    force: [0.0, 0.0, 500.0],
                    cop: [0.0; 3],
                    free_moment: 0.0,
                    clean: true,
                };
                n
            ]
        };
        let mut measured = [all_clean(), all_clean()];
        let grid =
            measured::ReferenceGrid::new(reference, trial.marker_rate_hz, &Default::default())
                .unwrap();
        let d = measured::clean_rules(&mut measured, trial, &feet, &grid, 0.0);
        let right = &measured[0];
        let kept_in_double = (96..104).filter(|&k| right[k].clean).count();
        assert_eq!(kept_in_double, 0, "{d:?}");
        assert!((60..88).all(|k| right[k].clean), "{d:?}");
        assert!(d.other_foot_on_floor[0] >= 8, "{d:?}");
    }

    /// `body_mass = "force_plates"` rescales the reference instead of rebuilding it: the
    /// same segment masses and inertias as a reference built for that mass, same IK.
    #[test]
    fn rescaled_reference_equals_one_built_for_that_mass() {
        let s = AssembleSettings::default();
        let set = bundled_marker_set();
        let (_, mut a) = load_reference(bytes(), PATH, &set, &s, None, None).unwrap();
        let (_, b) = load_reference(bytes(), PATH, &set, &s, Some(60.0), None).unwrap();
        a.rescale_body_mass(60.0);
        assert!(
            (a.model.total_mass() - 60.0).abs() < 1e-9,
            "{}",
            a.model.total_mass()
        );
        for (x, y) in a.model.inertia.iter().zip(&b.model.inertia) {
            assert!(
                (x.mass - y.mass).abs() < 1e-9 * y.mass.max(1.0),
                "{x:?} {y:?}"
            );
            assert!((x.com - y.com).norm() < 1e-12);
            assert!((x.inertia - y.inertia).norm() < 1e-9 * y.inertia.norm().max(1e-3));
        }
        assert_eq!(a.ik.q_filtered, b.ik.q_filtered);
        assert_eq!(a.anthropometry.body_mass, 60.0);
    }
}
