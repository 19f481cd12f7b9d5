//! Foot contact points and the conditional contact strength (thesis §3.1.2, §3.2.3,
//! eq. 3.1–3.4; Fluit 2014, Skals 2016).
//!
//! # Points
//! `n` points per foot (default 25 = a 5×5 grid) on the sole of the MyoLeg foot, in the
//! `calcn` frame (x anterior, y superior, z lateral for the right foot, medial for the
//! left; MyoLeg mirrors z). The sole is the plane `y = −0.02 m` (the bottom of the foot
//! collision capsules and of the `*_foot_touch` box), the grid runs from the heel
//! (`x = 0.0`) to the toe tip (`x = 0.235`) in 5 rows; across, it spans from the medial
//! to the lateral border, narrower at the heel (`[−0.020, +0.030]` lateral-positive) than
//! at the forefoot (`[−0.030, +0.055]`), linearly in between (MyoLeg's RMT5 marker is at
//! `z = +0.059`, the first-metatarsal side at `z ≈ −0.03`). Points anterior of the MTP
//! joint (`x > 0.1788`, the `toes` origin) are attached to the `toes` body. Any other
//! count: a near-square `rows × cols` grid over the same outline (rows along the foot).
//! These lengths are the unscaled MyoLeg foot's also on a scaled model (scaling the grid
//! by [`foot_scale`] shortens it and, with the fixed MTP joint, ends push-off contact
//! earlier, with more frames needing the residual actuators). The
//! grid is lowered by [`Model::sole_offset_m`] (the shoe sole measured in flat stance).
//!
//! # Strength (eq. 3.1–3.4)
//! With `z` the point height above the ground plane (`z = 0`, lab z up) and `‖v‖` its
//! speed, the strength is `N = s_bw · BW · w_z(z) · w_v(‖v‖)` where `s_bw` is
//! `contact_strength_bw` (0.3). The height window `[z_lo, z_hi]` (AnyBody
//! `LimitDistLow/High`) and the velocity limit `v_lim` get cosine transition zones of
//! relative width `1 − ratio` (eq. 3.1's `z_ratio`, `v_ratio`: setting
//! `contact_transition_ratios`): full strength for `z_lo + (1−ratio)·z_hi ≤ z ≤
//! ratio·z_hi` and `‖v‖ ≤ ratio·v_lim`, zero outside the window or above `v_lim`, and in
//! the transitions `w(u) = ½(1 + cos πu)` with `u ∈ [0, 1]` the relative position inside
//! the zone (eq. 3.3–3.4, written with the cosine argument the way Skals 2016 intends it:
//! `w(0) = 1`, `w(1) = 0`). The lower transition has the same width `(1−ratio)·z_hi` as
//! the upper one. Zero strength ⇒ the point gets no variables.
//!
//! # Defaults, and why (issue 13: tolerate foot posture as the thesis' model did)
//! `[z_lo, z_hi] = [−0.10, 0.055]` m, `v_lim = 0.65` m/s, ratios `[0.8, 0.15]` (full
//! strength to 4.4 cm and to 0.0975 m/s). The thesis prints `[−0.10, 0.03]` and 0.5 m/s
//! for its AnyBody model; the ratios are AnyBody's own (`Tools/GRFPrediction`, whose
//! class defaults are `LimitDistHigh` 0.04 m and `LimitVelHigh` 0.8 m/s). Measured with
//! the foot-posture grid (ankle plantarflexion × subtalar eversion offsets of ±15°) and the
//! validation against the plates on the bundled walk and the thesis' three walks:
//! - A 15° dorsiflexion of MyoLeg's rigid foot (the MTP joint is fixed) about the ankle
//!   lifts the forefoot row 3.6 cm and the toe row 5 cm. During push-off (the real foot
//!   rolls over its forefoot, which sits at −1…0 cm) the whole disturbed sole then lies
//!   2.5–4 cm above the floor: with `z_hi = 0.03` no point is active, residual actuators
//!   carry up to 1.2 BW and `r_fz` falls to .51. With `z_hi = 0.05` every frame keeps
//!   active points, and the grid's mean and min r hardly change above it (0.055, 0.06,
//!   0.08 measured).
//! - What the top still decides is late single support on a dorsiflexed sole, whose
//!   forefoot hangs 4–5 cm up while the demanded CoP moves forward under it: on the
//!   thesis' walk 1 the most newly residual frames that forces on the soles could
//!   balance ([`super::validate::NewResiduals`]) are 31 with `z_hi = 0.05` (apf −15°,
//!   sev +15°), 16 with 0.055 and 8 with 0.06 (the bundled walk's 16 at 0.05 and
//!   0.055), and walk 1's mean e_R of Fx falls from .0155 to .0148.
//!   0.055 leaves every validation figure within .001 of 0.05's and the frames compared
//!   unchanged; 0.06 moves the bundled walk's (Fx r +.015, e_R of Fy +.008, cone Mx r
//!   −.007), which is why the default stops at 0.055.
//! - The window's top barely moves the validation (r within .015, e_R within .009 on
//!   the bundled walk, within .002 on the thesis' walks, 0.03 → 0.08): at heel strike and
//!   toe-off the velocity condition decides, not the height.
//! - A displaced sole also moves faster than the real one (it is off the real pivot), so
//!   during pre-swing its points fall into the velocity transition. `v_lim = 0.65` with
//!   AnyBody's ratios keeps them; 0.8 (AnyBody's default) or 0.7 costs the validation
//!   more than the issue allows (My r −.024, e_R +.045 on the bundled walk at 0.8).
//! - The cap `f ≤ N` ([`super::RecruitSettings::contact_upper_bound`]; AnyBody runs its
//!   GRF prediction with `UpperBoundOnOff = Off`) changes little either way and stays
//!   on by default.
//!
//! What no window changes: a subtalar offset rolls the sole about the oblique subtalar
//! axis, which shifts it 1–4 cm medio-laterally against the centre of pressure the
//! whole-body dynamics demand. Where that point falls outside the disturbed sole, only a
//! residual *moment* balances the frame (its residual force stays below 5 % BW; frames
//! with a larger one are counted apart, `frames_residual_force`). Where no forces at the
//! loaded feet's grid points — at any height and speed, of any strength — produce the
//! demanded wrench, no contact model on these soles can balance the frame: the
//! foot-posture report counts those frames ([`super::validate::new_residual_frames`]).
//! They are 53 of the bundled walk's worst 68 newly residual frames (up to 33 mm of CoP
//! off) and 56 of walk 1's worst 63 (up to 60 mm). AnyBody's model hides such frames in
//! its always-on weak residuals.

use nalgebra::Vector3;

use super::inverse::BodyMotion;
use crate::model::{Model, Poses};

/// Default ratios of the full-contact zone to the window, `[z_ratio, v_ratio]` (eq. 3.1;
/// setting `contact_transition_ratios`): AnyBody's GRF prediction's.
pub const TRANSITION_RATIOS: [f64; 2] = [0.8, 0.15];

/// Default height window `[z_lo, z_hi]`, m (module docs).
pub const HEIGHT_WINDOW_M: [f64; 2] = [-0.10, 0.055];

/// Default velocity limit, m/s (module docs).
pub const VELOCITY_LIMIT: f64 = 0.65;

/// Settings of the contact stage (thesis eq. 3.1–3.4).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactSettings {
    /// Contact points under each foot.
    pub points_per_foot: usize,
    /// Strength of one point as a fraction of body weight.
    pub strength_bw: f64,
    /// Lower and upper end of the height window, m.
    pub height_window_m: [f64; 2],
    /// Velocity limit, m/s.
    pub velocity_limit: f64,
    /// `[z_ratio, v_ratio]`: full strength below `z_ratio · z_hi` and `v_ratio · v_limit`.
    pub transition_ratios: [f64; 2],
}

impl Default for ContactSettings {
    fn default() -> Self {
        ContactSettings {
            points_per_foot: 25,
            strength_bw: 0.3,
            height_window_m: HEIGHT_WINDOW_M,
            velocity_limit: VELOCITY_LIMIT,
            transition_ratios: TRANSITION_RATIOS,
        }
    }
}

impl ContactSettings {
    /// Strength factor in `[0, 1]` of a point at height `z` moving at speed `v`.
    pub fn factor(&self, z: f64, v: f64) -> f64 {
        let [zr, vr] = self.transition_ratios;
        height_factor(z, self.height_window_m, zr) * velocity_factor(v, self.velocity_limit, vr)
    }
}

pub use crate::model::{sole_point, SOLE_Y};

/// MTP joint (toes origin) position along the calcn x axis (m).
const TOES_X: f64 = 0.1788;

/// Scale factor of foot `s` (0 right, 1 left): the scaled MTP offset (calcn → toes) along
/// the foot over MyoLeg's 0.1788 m.
pub fn foot_scale(model: &Model, s: usize) -> crate::model::Result<f64> {
    let toes = model.body_id(&format!("toes_{}", ["r", "l"][s]))?;
    Ok(model.bodies[toes].pos.x / TOES_X)
}

/// Foot side.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum Foot {
    Right,
    Left,
}

impl Foot {
    /// Both, in the order used in results (right, left).
    pub const BOTH: [Foot; 2] = [Foot::Right, Foot::Left];

    /// MyoLeg body suffix.
    pub fn suffix(self) -> &'static str {
        match self {
            Foot::Right => "r",
            Foot::Left => "l",
        }
    }

    /// Index in `[right, left]` arrays.
    pub fn index(self) -> usize {
        match self {
            Foot::Right => 0,
            Foot::Left => 1,
        }
    }
}

/// One contact point fixed on a foot body.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ContactPoint {
    pub foot: Foot,
    /// Body it is attached to (calcn or toes).
    pub body: usize,
    /// Position in that body's frame (m).
    pub local: Vector3<f64>,
}

/// The contact points of both feet plus the bodies needed for outputs.
#[derive(Debug, Clone)]
pub struct ContactSet {
    /// Right-foot points first, then left.
    pub points: Vec<ContactPoint>,
    /// Talus body per foot (`[right, left]`): its origin is the ankle joint centre.
    pub talus: [usize; 2],
}

impl ContactSet {
    /// `per_foot` points per foot on the MyoLeg sole (module docs).
    pub fn myoleg(model: &Model, per_foot: usize) -> crate::model::Result<Self> {
        let mut points = Vec::with_capacity(2 * per_foot);
        let mut talus = [0; 2];
        for foot in Foot::BOTH {
            let s = foot.suffix();
            let calcn = model.body_id(&format!("calcn_{s}"))?;
            let toes = model.body_id(&format!("toes_{s}"))?;
            talus[foot.index()] = model.body_id(&format!("talus_{s}"))?;
            let toes_off = model.bodies[toes].pos;
            let mirror = if foot == Foot::Left { -1.0 } else { 1.0 };
            for (x, zl) in grid(per_foot) {
                let p_calcn = Vector3::new(x, SOLE_Y, zl * mirror)
                    - Vector3::new(0.0, model.sole_offset_m[foot.index()], 0.0);
                let (body, local) = if x > TOES_X {
                    // toes frame: same orientation as calcn (no quat in the file).
                    (toes, p_calcn - toes_off)
                } else {
                    (calcn, p_calcn)
                };
                points.push(ContactPoint { foot, body, local });
            }
        }
        Ok(ContactSet { points, talus })
    }

    /// World position of point `i`.
    pub fn world(&self, model: &Model, poses: &Poses, i: usize) -> Vector3<f64> {
        let c = &self.points[i];
        model.point_world(poses, c.body, &c.local)
    }
}

/// Grid over the sole outline: `(x, z_lateral)` pairs, `n` of them.
fn grid(n: usize) -> Vec<(f64, f64)> {
    let rows = ((n as f64).sqrt().round() as usize).clamp(1, n);
    let cols_base = n / rows;
    let extra = n % rows;
    let (x0, x1) = (0.0, 0.235);
    let mut out = Vec::with_capacity(n);
    for r in 0..rows {
        let cols = cols_base + usize::from(r >= rows - extra);
        let fr = if rows == 1 {
            0.5
        } else {
            r as f64 / (rows - 1) as f64
        };
        let x = x0 + (x1 - x0) * fr;
        // Outline: heel [−0.020, 0.030] → forefoot [−0.030, 0.055] (full width from the
        // middle of the foot on).
        let g = (fr * 2.0).min(1.0);
        let zmed = -0.020 + (-0.030 + 0.020) * g;
        let zlat = 0.030 + (0.055 - 0.030) * g;
        for c in 0..cols {
            let fc = if cols == 1 {
                0.5
            } else {
                c as f64 / (cols - 1) as f64
            };
            out.push((x, zmed + (zlat - zmed) * fc));
        }
    }
    out
}

/// Cosine window `½(1 + cos πu)`, clamped to `u ∈ [0, 1]`.
pub fn cosine_window(u: f64) -> f64 {
    let u = u.clamp(0.0, 1.0);
    0.5 * (1.0 + (std::f64::consts::PI * u).cos())
}

/// Height factor `w_z` (module docs) with the transition ratio `z_ratio`.
pub fn height_factor(z: f64, window: [f64; 2], z_ratio: f64) -> f64 {
    let [lo, hi] = window;
    let width = (1.0 - z_ratio) * hi.abs().max(1e-9);
    if z > hi || z < lo {
        return 0.0;
    }
    if z > hi - width {
        cosine_window((z - (hi - width)) / width)
    } else if z < lo + width {
        cosine_window(((lo + width) - z) / width)
    } else {
        1.0
    }
}

/// Velocity factor `w_v` (module docs) with the transition ratio `v_ratio`.
pub fn velocity_factor(speed: f64, v_limit: f64, v_ratio: f64) -> f64 {
    let full = v_ratio * v_limit;
    if speed <= full {
        1.0
    } else if speed >= v_limit {
        0.0
    } else {
        cosine_window((speed - full) / (v_limit - full))
    }
}

/// Per-point contact state of one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PointState {
    /// World position (m).
    pub position: Vector3<f64>,
    /// World velocity (m/s).
    pub velocity: Vector3<f64>,
    /// Strength N (N); 0 = inactive.
    pub strength: f64,
}

/// Positions, velocities and strengths of all contact points (eq. 3.1–3.4).
pub fn point_states(
    model: &Model,
    set: &ContactSet,
    poses: &Poses,
    motion: &[BodyMotion],
    body_weight: f64,
    settings: &ContactSettings,
) -> Vec<PointState> {
    set.points
        .iter()
        .map(|c| {
            let p = model.point_world(poses, c.body, &c.local);
            let (v, _) = motion[c.body].point(&poses.body[c.body].translation.vector, &p);
            let w = settings.factor(p.z, v.norm());
            PointState {
                position: p,
                velocity: v,
                strength: settings.strength_bw * body_weight * w,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn windows_are_continuous_and_bounded() {
        let win = [-0.10, 0.03];
        let r = 0.5;
        assert_eq!(height_factor(0.0, win, r), 1.0);
        assert_eq!(height_factor(0.031, win, r), 0.0);
        assert_eq!(height_factor(-0.101, win, r), 0.0);
        assert!((height_factor(0.0225, win, r) - 0.5).abs() < 1e-12);
        assert!((height_factor(0.015, win, r) - 1.0).abs() < 1e-12);
        assert!(height_factor(0.0299999, win, r) < 1e-6);
        assert!((velocity_factor(0.375, 0.5, r) - 0.5).abs() < 1e-12);
        assert_eq!(velocity_factor(0.6, 0.5, r), 0.0);
        assert_eq!(velocity_factor(0.2, 0.5, r), 1.0);
        // AnyBody's ratios: full to 0.8 z_hi and 0.15 v_lim, half-way in the middle.
        assert_eq!(height_factor(0.024, win, 0.8), 1.0);
        assert!((height_factor(0.027, win, 0.8) - 0.5).abs() < 1e-12);
        assert_eq!(velocity_factor(0.075, 0.5, 0.15), 1.0);
        assert!((velocity_factor(0.2875, 0.5, 0.15) - 0.5).abs() < 1e-12);
        // Monotone in the transition.
        let mut last = 1.0;
        for k in 0..=100 {
            let w = height_factor(0.015 + 0.015 * k as f64 / 100.0, win, r);
            assert!(w <= last + 1e-15);
            last = w;
        }
    }

    #[test]
    fn grid_has_requested_count_and_spans_the_sole() {
        let m = Model::myoleg();
        for n in [1, 7, 12, 25, 30] {
            let s = ContactSet::myoleg(&m, n).unwrap();
            assert_eq!(s.points.len(), 2 * n);
        }
        let s = ContactSet::myoleg(&m, 25).unwrap();
        let toes = m.body_id("toes_r").unwrap();
        assert_eq!(s.points.iter().filter(|p| p.body == toes).count(), 5);
        // Left is the mirror of the right in the calcn frame.
        let r = s.points[3].local;
        let l = s.points[28].local;
        assert!((r.x - l.x).abs() < 1e-12 && (r.z + l.z).abs() < 1e-12);
    }
}
