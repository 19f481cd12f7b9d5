//! The measured side of a validation: which frames compare a foot's prediction with its
//! plate (model-based rules on top of the marker-based plate assignment of
//! [`crate::trial::feet`]), and the body mass the plates weigh.
//!
//! Both use the GRF prediction's contact grid placed by the reference kinematics, always
//! with the *default* contact settings (grid size, height window, velocity limit), so
//! that studies sweeping those settings compare on the same frames.
//!
//! # Clean frames
//! A frame that the plate assignment found clean stays clean for a foot only if
//! 1. its whole loadable sole is well on the plate that carries it: every point of the
//!    foot's grid below the top of the contact height window lies inside that plate's
//!    outline shrunk by `sole_plate_margin_m` (the shoe reaches past the grid's edge
//!    points). Otherwise part of the load may be on the floor or a neighbouring plate
//!    (toes over the front edge at push-off) and the plate reads less than the foot
//!    carries — in single support clearly less than the m(g + z̈) of the body's CoM;
//! 2. the other foot, when no plate carries it, is not possibly on the floor: it has no
//!    grid point that the contact model would let carry load (non-zero strength by the
//!    height and velocity windows, eq. 3.1–3.4, velocities by central differences), and
//!    the file's gait events (when it has them) do not put it in stance. The foot
//!    markers alone miss the last frames before toe-off, when the foot pivots on its toes
//!    and every marker has left its stance height, and the contact model misses the toes
//!    that the 5 Hz kinematics already lift (then the other foot's plate reads less than
//!    the dynamics need in the frames before the event).
//!
//! # Body mass from the plates
//! Over a stretch `[a, b)` of frames in which every foot is on a plate or certainly in
//! the air (between two of its plate contacts at most [`MAX_SWING_S`] apart — one swing,
//! no step on the floor fits in between — or between a Foot Off and the next Foot Strike
//! event of the file), all the subject's load is measured, and impulse equals momentum
//! change:
//! `Σ_k F_z,k Δt = m (g T + ż_c(b) − ż_c(a))`, with `T = (b − a) Δt` and the
//! whole-body CoM velocity `ż_c` of the reference kinematics (least-squares slope over
//! ±2 frames; the CoM position does not depend on the total mass). In the longest such
//! stretch, every sub-stretch of at least [`MIN_WEIGH_S`] gives an estimate; the result
//! is their median (an end on an impact, where the 5 Hz CoM velocity lags, moves one
//! estimate, not the median), reported with the 10–90 % spread; a spread beyond
//! [`MAX_WEIGH_SPREAD`] of the mass means the plates are not consistent, and the
//! dynamics then refuse to use that mass.

use nalgebra::Vector3;
use serde::Serialize;

use crate::dynamics::contact::{ContactSet, ContactSettings, Foot};
use crate::dynamics::inverse::GRAVITY;
use crate::dynamics::validate::{MeasuredFoot, WholeBodyStats};
use crate::ik::Reference;
use crate::trial::{events, FootForces, Side, Trial};
use crate::{Error, Result};

/// Shortest stretch of fully measured frames accepted for weighing (s).
pub const MIN_WEIGH_S: f64 = 0.5;
/// Largest 10–90 % spread of the sub-stretch estimates, as a fraction of the mass, for
/// the plates' mass to be used in the dynamics: beyond it the plates disagree with each
/// other or with the kinematics (a plate reading low, a foot partly off its plate).
pub const MAX_WEIGH_SPREAD: f64 = 0.05;
/// Longest gap between two plate contacts of a foot that is taken as one swing (s): a
/// walking swing lasts about 0.4 s; a step on the floor in between adds a stance.
pub const MAX_SWING_S: f64 = 0.6;

/// Frames the model-based clean-frame rules dropped, per foot (`[right, left]`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DroppedFrames {
    /// The foot's sole reaches past (or within the margin of) its plate's edge.
    pub sole_off_plate: [usize; 2],
    /// The other foot, on no plate, may be loading the floor.
    pub other_foot_on_floor: [usize; 2],
}

/// The mass the plates weigh.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PlateMass {
    /// Estimated body mass (kg).
    pub mass_kg: f64,
    /// Frames `[start, end)` used.
    pub frames: (usize, usize),
    /// Vertical impulse of all plates over them (N·s).
    pub impulse_ns: f64,
    /// Change of the CoM's vertical velocity over them (m/s).
    pub com_dvz_m_s: f64,
    /// 10–90 % range of the estimates over all sub-stretches (kg).
    pub spread_kg: f64,
}

/// The contact grid, placed per frame by the reference kinematics.
pub struct ReferenceGrid {
    set: ContactSet,
    world: Vec<Vec<Vector3<f64>>>,
    rate_hz: f64,
    rules: ContactSettings,
}

impl ReferenceGrid {
    /// Places the grid of `contact` on every frame of `reference`.
    pub fn new(reference: &Reference, rate_hz: f64, contact: &ContactSettings) -> Result<Self> {
        let model = &reference.model;
        let rules = *contact;
        let set = ContactSet::myoleg(model, rules.points_per_foot)?;
        let world = reference
            .ik
            .q_filtered
            .iter()
            .map(|qf| {
                let poses = model.forward(qf);
                (0..set.points.len())
                    .map(|i| set.world(model, &poses, i))
                    .collect()
            })
            .collect();
        Ok(ReferenceGrid {
            set,
            world,
            rate_hz,
            rules,
        })
    }

    fn points(&self, foot: Foot) -> impl Iterator<Item = usize> + '_ {
        self.set
            .points
            .iter()
            .enumerate()
            .filter(move |(_, c)| c.foot == foot)
            .map(|(i, _)| i)
    }

    /// Point `i` would get a non-zero contact strength in frame `k`.
    fn loadable(&self, k: usize, i: usize) -> bool {
        let n = self.world.len();
        let (a, b) = (k.saturating_sub(1), (k + 1).min(n - 1));
        let v = if b > a {
            (self.world[b][i] - self.world[a][i]) * (self.rate_hz / (b - a) as f64)
        } else {
            Vector3::zeros()
        };
        self.rules.factor(self.world[k][i].z, v.norm()) > 0.0
    }

    /// Some point of `foot` could carry load in frame `k`.
    fn foot_loadable(&self, k: usize, foot: Foot) -> bool {
        self.points(foot).any(|i| self.loadable(k, i))
    }
}

fn side_of(foot: Foot) -> Side {
    match foot {
        Foot::Right => Side::Right,
        Foot::Left => Side::Left,
    }
}

/// Index of the plate carrying `foot` in frame `k`, if one does.
fn plate_of(feet: &FootForces, k: usize, foot: Foot) -> Option<usize> {
    feet.assignment
        .iter()
        .position(|a| a.get(k).copied().flatten() == Some(side_of(foot)))
}

/// `foot`, carried by no plate, may be on the floor in frame `k`: the contact model could
/// load it, or the file's events put it in stance.
fn on_floor_off_plates(
    trial: &Trial,
    feet: &FootForces,
    grid: &ReferenceGrid,
    k: usize,
    foot: Foot,
) -> bool {
    plate_of(feet, k, foot).is_none()
        && (grid.foot_loadable(k, foot)
            || events::in_stance(&trial.events, side_of(foot), k) == Some(true))
}

/// Applies the model-based rules (module docs) to `measured` (`[right, left]`), which
/// the plate assignment filled; returns how many frames each rule dropped.
pub fn clean_rules(
    measured: &mut [Vec<MeasuredFoot>; 2],
    trial: &Trial,
    feet: &FootForces,
    grid: &ReferenceGrid,
    sole_plate_margin_m: f64,
) -> DroppedFrames {
    let z_top = grid.rules.height_window_m[1];
    let mut dropped = DroppedFrames::default();
    for k in 0..grid.world.len() {
        for foot in Foot::BOTH {
            let fi = foot.index();
            if !measured[fi].get(k).is_some_and(|f| f.clean) {
                continue;
            }
            let Some(plate) = plate_of(feet, k, foot).and_then(|pi| trial.plates.get(pi)) else {
                continue;
            };
            let off_plate = grid.points(foot).any(|i| {
                let p = grid.world[k][i];
                p.z < z_top && !plate.contains([p.x, p.y, p.z], -sole_plate_margin_m)
            });
            if off_plate {
                measured[fi][k].clean = false;
                dropped.sole_off_plate[fi] += 1;
                continue;
            }
            if on_floor_off_plates(trial, feet, grid, k, Foot::BOTH[1 - fi]) {
                measured[fi][k].clean = false;
                dropped.other_foot_on_floor[fi] += 1;
            }
        }
    }
    dropped
}

/// Per frame: `foot` is certainly in the air — between two of its plate contacts at most
/// [`MAX_SWING_S`] apart, or between a Foot Off and the next Foot Strike event of the file.
fn in_air(trial: &Trial, feet: &FootForces, foot: Foot) -> Vec<bool> {
    let n = feet.left.len();
    let side = side_of(foot);
    let mut air = vec![false; n];
    let contacts: Vec<_> = feet
        .contact_intervals()
        .into_iter()
        .filter(|c| c.side == side)
        .collect();
    let max_gap = (MAX_SWING_S * trial.marker_rate_hz).round() as usize;
    for w in contacts.windows(2) {
        let (off, on) = (w[0].end, w[1].start);
        if on > off && on - off <= max_gap {
            air[off..on].iter_mut().for_each(|a| *a = true);
        }
    }
    let ev: Vec<_> = trial
        .events
        .iter()
        .filter(|e| e.side == Some(side) && (e.is_strike() || e.is_off()))
        .collect();
    for w in ev.windows(2) {
        if w[0].is_off() && w[1].is_strike() {
            let a = w[0].frame.clamp(0, n as i64) as usize;
            let b = w[1].frame.clamp(0, n as i64) as usize;
            air[a..b.max(a)].iter_mut().for_each(|x| *x = true);
        }
    }
    air
}

/// Per frame: the plates measure the whole ground reaction — every foot is on a plate or
/// certainly in the air ([`in_air`]), and none has a loadable contact point of the
/// reference kinematics outside every plate.
pub fn whole_body_frames(trial: &Trial, feet: &FootForces, grid: &ReferenceGrid) -> Vec<bool> {
    let n = feet.left.len().min(feet.right.len()).min(grid.world.len());
    let air = Foot::BOTH.map(|foot| in_air(trial, feet, foot));
    // A grid point that could carry load where no plate measures it.
    let off_plates = |k: usize, foot: Foot| {
        grid.points(foot).any(|i| {
            let p = grid.world[k][i];
            grid.loadable(k, i)
                && !trial
                    .plates
                    .iter()
                    .any(|pl| pl.contains([p.x, p.y, p.z], 0.0))
        })
    };
    (0..n)
        .map(|k| {
            Foot::BOTH.iter().all(|&foot| {
                (plate_of(feet, k, foot).is_some() || air[foot.index()][k]) && !off_plates(k, foot)
            })
        })
        .collect()
}

/// The whole ground reaction force the plates measure per frame (lab frame, N; the sum
/// over every plate — also a plate below the load threshold or assigned to no foot, as
/// at the edges of a contact), where they measure all of it ([`whole_body_frames`]).
pub fn whole_body_force(
    trial: &Trial,
    feet: &FootForces,
    grid: &ReferenceGrid,
) -> Vec<Option<[f64; 3]>> {
    whole_body_frames(trial, feet, grid)
        .into_iter()
        .enumerate()
        .map(|(k, all)| {
            all.then(|| {
                std::array::from_fn(|c| {
                    feet.plates
                        .iter()
                        .filter_map(|p| p.force.get(k))
                        .map(|f| f[c])
                        .filter(|v| v.is_finite())
                        .sum()
                })
            })
        })
        .collect()
}

/// The whole-body ground reaction the kinematics demand — m·(a_CoM − g), the CoM
/// acceleration by central differences of the reference model's CoM (arms rigid in the
/// HAT) — against the plates' sum ([`whole_body_force`], frames at `rate_hz`): how well a
/// trial's markers and its plates agree before any prediction, in the progression
/// frame, / body weight. `None` with fewer than 10 comparable frames.
pub fn kinematics_vs_plates(
    reference: &Reference,
    rate_hz: f64,
    whole_body: &[Option<[f64; 3]>],
) -> Option<WholeBodyStats> {
    let model = &reference.model;
    let q = &reference.ik.q_filtered;
    if q.len() < 3 || rate_hz.is_nan() || rate_hz <= 0.0 {
        return None;
    }
    let com: Vec<Vector3<f64>> = q.iter().map(|q| model.com(&model.forward(q))).collect();
    let mass = model.total_mass();
    let bw = mass * GRAVITY;
    let ex = crate::dynamics::progression_direction(model, q);
    let axes = [ex, Vector3::z().cross(&ex), Vector3::z()];
    let mut p: [Vec<f64>; 3] = Default::default();
    let mut m: [Vec<f64>; 3] = Default::default();
    for k in 1..q.len() - 1 {
        let Some(Some(meas)) = whole_body.get(k) else {
            continue;
        };
        let a = (com[k + 1] - 2.0 * com[k] + com[k - 1]) * (rate_hz * rate_hz);
        let need = (a + Vector3::new(0.0, 0.0, GRAVITY)) * mass;
        let meas = Vector3::from(*meas);
        for c in 0..3 {
            p[c].push(need.dot(&axes[c]) / bw);
            m[c].push(meas.dot(&axes[c]) / bw);
        }
    }
    let n = p[0].len();
    (n >= 10).then(|| WholeBodyStats {
        r: std::array::from_fn(|c| crate::numeric::stats::pearson(&p[c], &m[c])),
        e_r: std::array::from_fn(|c| crate::numeric::stats::e_r(&p[c], &m[c])),
        n,
    })
}

/// The body mass the plates weigh (module docs: the frames are those where each foot is
/// on a plate — with no loadable contact point off the plates — or certainly in the air,
/// see [`in_air`]); `None` without a long enough
/// stretch of such frames or with a non-physical result.
pub fn plate_mass(
    trial: &Trial,
    feet: &FootForces,
    reference: &Reference,
    grid: &ReferenceGrid,
) -> Option<PlateMass> {
    let n = feet.left.len().min(feet.right.len()).min(grid.world.len());
    if n < 6 {
        return None;
    }
    let measured_all = whole_body_frames(trial, feet, grid);
    // Longest run, kept 2 frames clear of the trial ends for the CoM velocity slope.
    let (mut best, mut start) = ((0, 0), None);
    for k in 2..=n - 3 {
        let ok = k < n - 3 && measured_all.get(k).copied().unwrap_or(false);
        match (ok, start) {
            (true, None) => start = Some(k),
            (false, Some(s)) => {
                if k - s > best.1 - best.0 {
                    best = (s, k);
                }
                start = None;
            }
            _ => {}
        }
    }
    let (a, b) = best;
    if ((b - a) as f64) < MIN_WEIGH_S * trial.marker_rate_hz {
        return None;
    }
    let model = &reference.model;
    let com: Vec<f64> = reference
        .ik
        .q_filtered
        .iter()
        .map(|q| model.com(&model.forward(q)).z)
        .collect();
    let total: Vec<f64> = (0..n)
        .map(|k| feet.left[k].force[2] + feet.right[k].force[2])
        .collect();
    weigh(&total, &com, (a, b), trial.marker_rate_hz)
}

/// The impulse–momentum estimate over `[a, b)` (module docs): `force` the total vertical
/// force per frame (N, sampled at the frame instants), `com_z` the CoM height per frame
/// (m; `a ≥ 2` and `b + 2 ≤ len` for its velocity slope).
fn weigh(force: &[f64], com_z: &[f64], (a, b): (usize, usize), rate: f64) -> Option<PlateMass> {
    let vz = |k: usize| {
        (0..5)
            .map(|i| (i as f64 - 2.0) * com_z[k + i - 2])
            .sum::<f64>()
            / 10.0
            * rate
    };
    // Impulse over [s, e] by the trapezoid rule on the frame samples:
    // J(s, e) = (Σ_{s..=e} F − (F_s + F_e)/2) / rate, from prefix sums.
    let mut cum = vec![0.0; b - a + 1];
    for k in a..b {
        cum[k - a + 1] = cum[k - a] + force[k] / rate;
    }
    let impulse =
        |s0: usize, e0: usize| cum[e0 + 1 - a] - cum[s0 - a] - 0.5 * (force[s0] + force[e0]) / rate;
    // Sub-stretches of at least MIN_WEIGH_S, their ends on a grid of at most ~150 frames
    // each way (the estimate varies slowly with the ends; a long trial stays cheap); the
    // median is robust to the ends that fall on an impact, where the filtered CoM
    // velocity lags the real one.
    let min_len = (MIN_WEIGH_S * rate).ceil() as usize;
    let last = b - 1;
    let stride = ((last - a) / 150).max(1);
    let mut estimates = Vec::new();
    for s0 in (a..last).step_by(stride) {
        for e0 in ((s0 + min_len)..=last).step_by(stride) {
            let m = impulse(s0, e0) / (GRAVITY * (e0 - s0) as f64 / rate + vz(e0) - vz(s0));
            if m.is_finite() && m > 0.0 {
                estimates.push(m);
            }
        }
    }
    if estimates.is_empty() {
        return None;
    }
    estimates.sort_by(f64::total_cmp);
    let mass_kg = estimates[estimates.len() / 2];
    Some(PlateMass {
        mass_kg,
        frames: (a, b),
        impulse_ns: impulse(a, last),
        com_dvz_m_s: vz(last) - vz(a),
        spread_kg: estimates[estimates.len() * 9 / 10] - estimates[estimates.len() / 10],
    })
}

/// The plates' mass for the dynamics, or an error naming the trial: `pm` is
/// [`plate_mass`]'s result, refused when missing or inconsistent ([`MAX_WEIGH_SPREAD`]).
pub fn require_plate_mass(trial: &Trial, pm: Option<PlateMass>) -> Result<PlateMass> {
    let pm = pm.ok_or_else(|| {
        Error::Input(format!(
            "{}: pipeline.body_mass = \"force_plates\" needs at least {MIN_WEIGH_S} s of frames \
             in which every foot is on a force plate or certainly in the air; the trial has none",
            trial.source
        ))
    })?;
    if pm.spread_kg > MAX_WEIGH_SPREAD * pm.mass_kg {
        return Err(Error::Input(format!(
            "{}: pipeline.body_mass = \"force_plates\": the plates do not weigh the subject \
             consistently (median {:.1} kg, but the estimates over sub-stretches of frames \
             {}–{} spread {:.1} kg, more than {:.0} %): a plate may read low or a foot stand \
             partly off its plate; use body_mass = \"subject\"",
            trial.source,
            pm.mass_kg,
            pm.frames.0,
            pm.frames.1,
            pm.spread_kg,
            100.0 * MAX_WEIGH_SPREAD
        )));
    }
    Ok(pm)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testdata::bundled as bundled_context;
    use crate::trial::{FootOptions, GapOptions};

    fn bundled_feet() -> FootForces {
        let ctx = bundled_context();
        let set = crate::testdata::bundled_marker_set();
        let prepared = ctx
            .trial
            .prepare_markers(&set, &GapOptions::default())
            .unwrap();
        ctx.trial
            .foot_forces(&set, &prepared, &FootOptions::default())
            .unwrap()
    }

    /// A body of 61 kg whose CoM bobs 2 cm at 1.8 Hz, weighed by exactly the force that
    /// motion needs, F = m (g + z̈): every sub-stretch gives 61 kg, to the accuracy of the
    /// trapezoid rule and the 5-point velocity slope at 100 Hz (≈ 0.1 %).
    #[test]
    fn weighing_an_analytic_motion() {
        let (m, rate, w, amp) = (61.0, 100.0, 2.0 * std::f64::consts::PI * 1.8, 0.02);
        let t = |k: usize| k as f64 / rate;
        let com: Vec<f64> = (0..200).map(|k| 1.0 + amp * (w * t(k)).sin()).collect();
        let force: Vec<f64> = (0..200)
            .map(|k| m * (GRAVITY - amp * w * w * (w * t(k)).sin()))
            .collect();
        let pm = weigh(&force, &com, (20, 180), rate).unwrap();
        assert!((pm.mass_kg - m).abs() < 0.1, "{pm:?}");
        assert!(pm.spread_kg < 0.2, "{pm:?}");
        // The same motion with the force sampled half a frame late is no longer exact
        // (the rule integrates the samples at their instants).
        let late: Vec<f64> = (0..200)
            .map(|k| m * (GRAVITY - amp * w * w * (w * (t(k) - 0.5 / rate)).sin()))
            .collect();
        let pl = weigh(&late, &com, (20, 180), rate).unwrap();
        assert!(pl.spread_kg > 2.0 * pm.spread_kg, "{pl:?} vs {pm:?}");
    }

    /// The plates' weighing against an independent one over the same frames: Vicon's own
    /// `CentreOfMass` for the velocity change, the whole stretch at once (no median).
    /// Then linearity: plates reading 10 % low weigh 10 % less.
    #[test]
    fn plates_weigh_the_subject_consistently() {
        let ctx = bundled_context();
        let feet = bundled_feet();
        let grid = ReferenceGrid::new(
            &ctx.reference,
            ctx.trial.marker_rate_hz,
            &Default::default(),
        )
        .unwrap();
        let pm = plate_mass(&ctx.trial, &feet, &ctx.reference, &grid).unwrap();
        let (a, b) = pm.frames;
        // Left Foot Off at 55 (event) to the last frame before the right sole reaches
        // past plate 4: about one second.
        assert!(a <= 56 && (140..=170).contains(&b), "{pm:?}");
        let rate = ctx.trial.marker_rate_hz;
        let com = crate::ik::vicon_com(&ctx.trial).unwrap();
        let vz = |k: usize| {
            (0..5)
                .map(|i| (i as f64 - 2.0) * com[k + i - 2][2])
                .sum::<f64>()
                / 10.0
                * rate
        };
        let vicon = pm.impulse_ns / (GRAVITY * (b - 1 - a) as f64 / rate + vz(b - 1) - vz(a));
        assert!((pm.mass_kg - vicon).abs() < 1.0, "{pm:?} vs {vicon}");
        // The recorded 63.6 kg is more than the plates weigh (see the validation note).
        assert!(pm.mass_kg < 63.0 && pm.mass_kg > 60.0, "{pm:?}");
        let mut low = feet.clone();
        for f in low.left.iter_mut().chain(low.right.iter_mut()) {
            f.force[2] *= 0.9;
        }
        let pl = plate_mass(&ctx.trial, &low, &ctx.reference, &grid).unwrap();
        assert!((pl.mass_kg / pm.mass_kg - 0.9).abs() < 1e-9, "{pl:?}");
        // Consistent plates are usable; one plate reading 20 % low through a single
        // stance makes the sub-stretch estimates disagree, and the mass is refused.
        assert!(pm.spread_kg < MAX_WEIGH_SPREAD * pm.mass_kg, "{pm:?}");
        require_plate_mass(&ctx.trial, Some(pm)).unwrap();
        let mut bad = feet.clone();
        for f in &mut bad.right[60..90] {
            f.force[2] *= 0.8;
        }
        let e = require_plate_mass(
            &ctx.trial,
            plate_mass(&ctx.trial, &bad, &ctx.reference, &grid),
        )
        .unwrap_err();
        assert!(
            e.to_string().contains("not weigh the subject consistently"),
            "{e}"
        );
    }

    /// The file's events drop the right foot's first single-stance frames while the left
    /// toes are still on the floor (Left Foot Off at 55); the plate margin drops the one
    /// frame of the last right step whose toe row was a millimetre inside plate 4.
    #[test]
    fn events_and_plate_margin_drop_the_contaminated_frames() {
        let ctx = bundled_context();
        let right = &ctx.measured[0];
        assert!(!right[53].clean && !right[54].clean);
        assert!((60..88).all(|k| right[k].clean));
        assert!((150..213).all(|k| !right[k].clean || k < 154));
        assert!(ctx.dropped.other_foot_on_floor[0] >= 2, "{:?}", ctx.dropped);
    }
}
