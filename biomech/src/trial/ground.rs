//! Ground-plane and foot-marker plane correction (thesis §3.2.4).
//!
//! # Ground plane
//! Contact candidates are foot-marker samples that are *slow* (speed by central
//! differences below [`GroundOptions::max_speed_m_s`]) and *locally lowest* (within
//! [`GroundOptions::height_band_m`] of the marker's minimum height over
//! `± local_window_s`) — the thesis' "local minima" plus zero-velocity filter. A
//! swinging foot is neither; being local, the test works on a sloped walkway. With the centroid `c` of the `n` candidates and the `3 × n` matrix `M`
//! of mean-corrected candidates, `M = U Σ Vᵀ`; the plane normal `n̂` is the left
//! singular vector of the smallest singular value (oriented so `n̂_z > 0`), the
//! support point is `c` (Gander 2008). Because heel and toe markers (and left and
//! right feet) sit at different heights above the sole, pooling them can tilt the
//! fitted normal when they are separated laterally; the option
//! [`GroundOptions::centre_per_marker`] centres each marker's candidates on its own
//! mean first (the normal then comes from within-marker variation only).
//!
//! The correction rotates the whole capture volume by the shortest-arc rotation from
//! `n̂` to `ẑ`, eq. (3.10): `q_R = (‖v₁‖‖v₂‖ + v₁ᵀv₂, v₁ × v₂)` (normalised), then shifts
//! vertically so the rotated plane is `z = 0`:
//! `p' = R p + t`, `t = (0, 0, −(R c)_z)`. Directions (forces) transform with `R` only.
//!
//! # Foot-marker plane
//! After the ground correction, during trusted flat-foot frames (caller's choice, e.g.
//! [`flat_foot_frames`]), each contact marker `m` of a foot is projected onto the
//! ground: its lab offset there is `d = (0, 0, −z_m)`. The offset is stored in a
//! foot-fixed frame `R_f` (built from three foot markers, e.g. heel, toe, ankle:
//! `e₁ = (toe − heel)/‖·‖`, `e₂` = the ankle direction orthogonalised against `e₁`,
//! `e₃ = e₁ × e₂`), `δ_m = mean_t R_f(t)ᵀ d_m(t)`, and applied at every frame as the
//! constant rigid transformation `p_m'(t) = p_m(t) + R_f(t) δ_m`. The corrected
//! contact markers span a plane that coincides with the ground during flat contact.

use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Settings of the ground-plane fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GroundOptions {
    /// A foot-marker sample is a contact candidate only if slower than this (m/s).
    pub max_speed_m_s: f64,
    /// … and within this height of the marker's lowest value in the surrounding
    /// `± local_window_s` (a local minimum of the trajectory) (m).
    pub height_band_m: f64,
    /// Half-width of the local-minimum window (s); keep it shorter than a swing phase
    /// so the window started in one stance never reaches the previous one.
    pub local_window_s: f64,
    /// Minimum number of candidates for a fit.
    pub min_candidates: usize,
    /// Centre each marker's candidates on their own mean before the SVD (removes the
    /// bias from markers mounted at different heights); `false` = thesis method.
    pub centre_per_marker: bool,
}

impl Default for GroundOptions {
    fn default() -> Self {
        GroundOptions {
            max_speed_m_s: 0.15,
            height_band_m: 0.01,
            local_window_s: 0.25,
            min_candidates: 20,
            centre_per_marker: false,
        }
    }
}

/// A fitted ground plane and the rigid transformation that makes it `z = 0`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct GroundCorrection {
    /// Unit plane normal in the original lab frame (`n_z > 0`).
    pub normal: [f64; 3],
    /// Centroid of the candidates (m).
    pub centroid: [f64; 3],
    /// Angle between the normal and the lab vertical (deg).
    pub tilt_deg: f64,
    /// Candidates used.
    pub n_candidates: usize,
    /// RMS distance of the candidates from the plane (m).
    pub rms_residual_m: f64,
    /// Rotation (row-major 3×3) `R` of `p' = R p + t`.
    pub rotation: [[f64; 3]; 3],
    /// Translation `t` (m).
    pub translation: [f64; 3],
}

impl GroundCorrection {
    /// Fits a plane to points by SVD (thesis §3.2.4); `None` if fewer than 3 finite
    /// points or they are collinear.
    pub fn fit(points: &[[f64; 3]]) -> Option<GroundCorrection> {
        Self::fit_grouped(&[points.to_vec()])
    }

    /// SVD plane fit where each group (one marker's candidates) is centred on its own
    /// centroid before pooling, so markers mounted at different heights above the
    /// sole (heel vs toe, left vs right) do not tilt the normal; the support point is
    /// the centroid of all points. With a single group this is [`Self::fit`].
    pub fn fit_grouped(groups: &[Vec<[f64; 3]>]) -> Option<GroundCorrection> {
        let mut scatter = Matrix3::zeros();
        let mut all = Vector3::zeros();
        let mut centred: Vec<Vector3<f64>> = Vec::new();
        for g in groups {
            let pts: Vec<Vector3<f64>> = g
                .iter()
                .filter(|p| p.iter().all(|v| v.is_finite()))
                .map(|p| Vector3::from(*p))
                .collect();
            if pts.is_empty() {
                continue;
            }
            let c = pts.iter().sum::<Vector3<f64>>() / pts.len() as f64;
            for p in &pts {
                let d = p - c;
                scatter += d * d.transpose();
                centred.push(d);
                all += p;
            }
        }
        if centred.len() < 3 {
            return None;
        }
        let c = all / centred.len() as f64;
        // U of the 3×n matrix M of centred points equals the singular vectors of the
        // 3×3 scatter M Mᵀ; decomposing that avoids an n-column matrix.
        let svd = scatter.svd(true, false);
        let u = svd.u?;
        let (imin, _) = svd
            .singular_values
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))?;
        let mut sorted: Vec<f64> = svd.singular_values.iter().copied().collect();
        sorted.sort_by(f64::total_cmp);
        if sorted[1] <= 1e-12 * sorted[2].max(1e-300) {
            return None; // collinear
        }
        let mut n: Vector3<f64> = u.column(imin).into();
        if n.z < 0.0 {
            n = -n;
        }
        let rms =
            (centred.iter().map(|d| d.dot(&n).powi(2)).sum::<f64>() / centred.len() as f64).sqrt();
        Some(Self::from_plane(n, c, centred.len(), rms))
    }

    /// The correction for a given plane (normal, support point).
    pub fn from_plane(normal: Vector3<f64>, centroid: Vector3<f64>, n: usize, rms: f64) -> Self {
        let n1 = normal.normalize();
        let r = shortest_arc(n1, Vector3::z());
        let rc = r * centroid;
        let rm = r.to_rotation_matrix();
        let m = rm.matrix();
        GroundCorrection {
            normal: [n1.x, n1.y, n1.z],
            centroid: [centroid.x, centroid.y, centroid.z],
            tilt_deg: n1.z.clamp(-1.0, 1.0).acos().to_degrees(),
            n_candidates: n,
            rms_residual_m: rms,
            rotation: [
                [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
                [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
                [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
            ],
            translation: [0.0, 0.0, -rc.z],
        }
    }

    fn r(&self) -> Matrix3<f64> {
        Matrix3::from_fn(|i, j| self.rotation[i][j])
    }

    /// Transforms a point (NaN stays NaN).
    pub fn apply_point(&self, p: [f64; 3]) -> [f64; 3] {
        let q = self.r() * Vector3::from(p) + Vector3::from(self.translation);
        [q.x, q.y, q.z]
    }

    /// Rotates a direction/force vector.
    pub fn apply_vector(&self, v: [f64; 3]) -> [f64; 3] {
        let q = self.r() * Vector3::from(v);
        [q.x, q.y, q.z]
    }

    /// Transforms a whole trajectory.
    pub fn apply_track(&self, track: &[[f64; 3]]) -> Vec<[f64; 3]> {
        track.iter().map(|p| self.apply_point(*p)).collect()
    }
}

/// Shortest-arc rotation taking `v1` to the direction of `v2` (eq. 3.10).
pub fn shortest_arc(v1: Vector3<f64>, v2: Vector3<f64>) -> UnitQuaternion<f64> {
    let w = (v1.norm_squared() * v2.norm_squared()).sqrt() + v1.dot(&v2);
    let xyz = v1.cross(&v2);
    if w <= 1e-12 * (v1.norm() * v2.norm()).max(1e-300) {
        // opposite vectors: rotate by π about any axis orthogonal to v1
        let axis = if v1.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        let a = v1.cross(&axis).normalize();
        return UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(0.0, a.x, a.y, a.z));
    }
    UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, xyz.x, xyz.y, xyz.z))
}

/// Speed per frame by central differences (one-sided at the ends), NaN where unknown.
pub fn speeds(track: &[[f64; 3]], rate_hz: f64) -> Vec<f64> {
    let n = track.len();
    (0..n)
        .map(|i| {
            let (a, b) = (i.saturating_sub(1), (i + 1).min(n.saturating_sub(1)));
            if b == a {
                return f64::NAN;
            }
            let dt = (b - a) as f64 / rate_hz;
            let d: f64 = (0..3).map(|k| (track[b][k] - track[a][k]).powi(2)).sum();
            d.sqrt() / dt
        })
        .collect()
}

/// Foot-marker samples that are slow and locally lowest (ground-contact candidates),
/// per track.
pub fn contact_candidates_per_track(
    tracks: &[&[[f64; 3]]],
    rate_hz: f64,
    opts: &GroundOptions,
) -> Vec<Vec<[f64; 3]>> {
    let half = (opts.local_window_s * rate_hz).round().max(0.0) as usize;
    tracks
        .iter()
        .map(|t| {
            let v = speeds(t, rate_hz);
            let mut out = Vec::new();
            for (i, (p, s)) in t.iter().zip(v).enumerate() {
                if !(s.is_finite() && s < opts.max_speed_m_s) {
                    continue;
                }
                let lo = i.saturating_sub(half);
                let hi = (i + half + 1).min(t.len());
                let local_min = t[lo..hi]
                    .iter()
                    .map(|q| q[2])
                    .filter(|z| z.is_finite())
                    .fold(f64::INFINITY, f64::min);
                if p[2] <= local_min + opts.height_band_m {
                    out.push(*p);
                }
            }
            out
        })
        .collect()
}

/// All candidates pooled (see [`contact_candidates_per_track`]).
pub fn contact_candidates(
    tracks: &[&[[f64; 3]]],
    rate_hz: f64,
    opts: &GroundOptions,
) -> Vec<[f64; 3]> {
    contact_candidates_per_track(tracks, rate_hz, opts).concat()
}

/// Candidates + fit (thesis SVD, or per-marker centred when
/// [`GroundOptions::centre_per_marker`]); `None` if too few candidates or degenerate.
pub fn estimate_ground(
    tracks: &[&[[f64; 3]]],
    rate_hz: f64,
    opts: &GroundOptions,
) -> Option<GroundCorrection> {
    let groups = contact_candidates_per_track(tracks, rate_hz, opts);
    let n: usize = groups.iter().map(|g| g.len()).sum();
    if n < opts.min_candidates.max(3) {
        return None;
    }
    if opts.centre_per_marker {
        GroundCorrection::fit_grouped(&groups)
    } else {
        GroundCorrection::fit(&groups.concat())
    }
}

/// Frames where every given marker is slower than `max_speed` (flat-foot contact).
pub fn flat_foot_frames(tracks: &[&[[f64; 3]]], rate_hz: f64, max_speed: f64) -> Vec<usize> {
    let sp: Vec<Vec<f64>> = tracks.iter().map(|t| speeds(t, rate_hz)).collect();
    let n = tracks.iter().map(|t| t.len()).min().unwrap_or(0);
    (0..n)
        .filter(|&i| sp.iter().all(|s| s[i].is_finite() && s[i] < max_speed))
        .collect()
}

/// Constant foot-fixed offsets of one foot's contact markers (see module docs).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FootPlaneCorrection {
    /// Offset of each contact marker in the foot frame (m).
    pub local_offsets: Vec<[f64; 3]>,
    /// Mean height of each contact marker over the reference frames (m).
    pub heights: Vec<f64>,
    /// Reference frames used.
    pub n_reference_frames: usize,
}

fn foot_frame(heel: [f64; 3], toe: [f64; 3], ankle: [f64; 3]) -> Option<Matrix3<f64>> {
    let (h, t, a) = (
        Vector3::from(heel),
        Vector3::from(toe),
        Vector3::from(ankle),
    );
    let e1 = t - h;
    if e1.norm().is_nan() || e1.norm() <= 1e-9 {
        return None;
    }
    let e1 = e1.normalize();
    let w = a - h;
    let e2 = w - e1 * e1.dot(&w);
    if e2.norm().is_nan() || e2.norm() <= 1e-9 {
        return None;
    }
    let e2 = e2.normalize();
    Some(Matrix3::from_columns(&[e1, e2, e1.cross(&e2)]))
}

impl FootPlaneCorrection {
    /// Computes the offsets. `frame_markers` = (heel, toe, ankle) tracks defining the
    /// foot frame, `contact` = markers to project, `reference` = trusted flat-contact
    /// frames. Markers must already be ground-corrected (ground = `z = 0`).
    pub fn compute(
        frame_markers: [&[[f64; 3]]; 3],
        contact: &[&[[f64; 3]]],
        reference: &[usize],
    ) -> Option<FootPlaneCorrection> {
        let mut sums = vec![Vector3::zeros(); contact.len()];
        let mut hsum = vec![0.0; contact.len()];
        let mut n = 0usize;
        for &f in reference {
            let Some(r) = foot_frame(
                frame_markers[0][f],
                frame_markers[1][f],
                frame_markers[2][f],
            ) else {
                continue;
            };
            if contact.iter().any(|c| !c[f][2].is_finite()) {
                continue;
            }
            for (k, c) in contact.iter().enumerate() {
                let d = Vector3::new(0.0, 0.0, -c[f][2]);
                sums[k] += r.transpose() * d;
                hsum[k] += c[f][2];
            }
            n += 1;
        }
        if n == 0 {
            return None;
        }
        Some(FootPlaneCorrection {
            local_offsets: sums
                .iter()
                .map(|s| {
                    let v = s / n as f64;
                    [v.x, v.y, v.z]
                })
                .collect(),
            heights: hsum.iter().map(|h| h / n as f64).collect(),
            n_reference_frames: n,
        })
    }

    /// Applies the offsets to contact marker `k` over a trajectory.
    pub fn apply(
        &self,
        k: usize,
        frame_markers: [&[[f64; 3]]; 3],
        track: &[[f64; 3]],
    ) -> Vec<[f64; 3]> {
        let d = Vector3::from(self.local_offsets[k]);
        track
            .iter()
            .enumerate()
            .map(|(f, p)| {
                match foot_frame(
                    frame_markers[0][f],
                    frame_markers[1][f],
                    frame_markers[2][f],
                ) {
                    Some(r) => {
                        let q = Vector3::from(*p) + r * d;
                        [q.x, q.y, q.z]
                    }
                    None => [f64::NAN; 3],
                }
            })
            .collect()
    }
}

impl super::gaps::PreparedMarkers {
    /// Applies a ground correction to every track in place.
    pub fn apply_ground(&mut self, g: &GroundCorrection) {
        for t in &mut self.tracks {
            t.positions = g.apply_track(&t.positions);
        }
    }

    /// Foot-marker plane correction (module docs) for both feet, in place. Call after
    /// [`Self::apply_ground`]. The foot frame comes from the set's heel, toe and
    /// ankle landmarks; reference frames are those where all of a foot's contact
    /// markers are slower than `max_speed_m_s` ([`flat_foot_frames`]).
    pub fn correct_foot_marker_planes(
        &mut self,
        set: &super::MarkerSet,
        rate_hz: f64,
        max_speed_m_s: f64,
    ) -> Result<Vec<(super::Side, Vec<String>, FootPlaneCorrection)>, super::TrialError> {
        use super::Side;
        let mut out = Vec::new();
        for side in Side::BOTH {
            let l = &set.landmarks;
            let (heel, toe, ankle) = match side {
                Side::Left => (&l.l_heel, &l.l_toe, &l.l_ankle),
                Side::Right => (&l.r_heel, &l.r_toe, &l.r_ankle),
            };
            let get = |name: &str| -> Result<Vec<[f64; 3]>, super::TrialError> {
                self.track(name)
                    .map(|t| t.positions.clone())
                    .ok_or_else(|| super::TrialError::Data {
                        file: set.name.clone(),
                        message: format!("foot-marker plane correction needs marker {name}"),
                    })
            };
            let (h, t, a) = (get(heel)?, get(toe)?, get(ankle)?);
            let names: Vec<String> = set
                .foot_markers(side)
                .into_iter()
                .filter(|m| self.track(m).is_some())
                .map(String::from)
                .collect();
            let contact: Vec<Vec<[f64; 3]>> =
                names.iter().map(|m| get(m)).collect::<Result<_, _>>()?;
            let refs: Vec<&[[f64; 3]]> = contact.iter().map(|c| c.as_slice()).collect();
            let reference = flat_foot_frames(&refs, rate_hz, max_speed_m_s);
            let fm = [h.as_slice(), t.as_slice(), a.as_slice()];
            let Some(c) = FootPlaneCorrection::compute(fm, &refs, &reference) else {
                return Err(super::TrialError::Data {
                    file: set.name.clone(),
                    message: format!(
                        "no flat-foot frames for the {side:?} foot (speed < {max_speed_m_s} m/s)"
                    ),
                });
            };
            for (k, name) in names.iter().enumerate() {
                let corrected = c.apply(k, fm, &contact[k]);
                if let Some(tr) = self.tracks.iter_mut().find(|tr| &tr.name == name) {
                    tr.positions = corrected;
                }
            }
            out.push((side, names, c));
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tilted_plane_points(a: f64, b: f64, c: f64) -> Vec<[f64; 3]> {
        // z = a x + b y + c on a 5 m × 1 m walkway, deterministic scatter
        let mut out = Vec::new();
        for i in 0..50 {
            for j in 0..5 {
                let x = i as f64 * 0.1;
                let y = j as f64 * 0.2 - 0.4 + 0.013 * (i % 7) as f64;
                out.push([x, y, a * x + b * y + c]);
            }
        }
        out
    }

    #[test]
    fn fit_recovers_known_tilted_plane() {
        let (a, b, c) = (0.03, -0.02, 0.05);
        let pts = tilted_plane_points(a, b, c);
        let g = GroundCorrection::fit(&pts).unwrap();
        let n_true = Vector3::new(-a, -b, 1.0).normalize();
        let n = Vector3::from(g.normal);
        assert!((n - n_true).norm() < 1e-10, "normal {n:?} vs {n_true:?}");
        let tilt = (1.0 / (1.0 + a * a + b * b).sqrt()).acos().to_degrees();
        assert!(
            (g.tilt_deg - tilt).abs() < 1e-8,
            "tilt {} vs {tilt}",
            g.tilt_deg
        );
        assert!(g.rms_residual_m < 1e-12);
        for p in &pts {
            let q = g.apply_point(*p);
            assert!(q[2].abs() < 1e-10, "corrected z {}", q[2]);
        }
        // rotation is proper and rigid: distances preserved
        let (p0, p1) = (pts[0], pts[77]);
        let d0 = (Vector3::from(p0) - Vector3::from(p1)).norm();
        let d1 = (Vector3::from(g.apply_point(p0)) - Vector3::from(g.apply_point(p1))).norm();
        assert!((d0 - d1).abs() < 1e-12);
        // the normal maps to +z
        let nz = g.apply_vector(g.normal);
        assert!((nz[2] - 1.0).abs() < 1e-12);
    }

    #[test]
    fn per_marker_centring_removes_marker_height_bias() {
        // Level floor; a left marker 5 cm and a right marker 2 cm above it, 20 cm
        // apart laterally: the pooled fit sees a spurious lateral tilt of
        // atan(0.03/0.2) ≈ 8.5° (bounded by the x extent), the grouped fit none.
        let mut left = Vec::new();
        let mut right = Vec::new();
        for i in 0..40 {
            let x = i as f64 * 0.1;
            left.push([x, 0.1 + 0.01 * (i % 3) as f64, 0.05]);
            right.push([x + 0.05, -0.1 - 0.01 * (i % 4) as f64, 0.02]);
        }
        let pooled = GroundCorrection::fit(&[left.clone(), right.clone()].concat()).unwrap();
        let grouped = GroundCorrection::fit_grouped(&[left, right]).unwrap();
        assert!(pooled.tilt_deg > 5.0, "pooled tilt {}", pooled.tilt_deg);
        assert!(grouped.tilt_deg < 1e-9, "grouped tilt {}", grouped.tilt_deg);
    }

    #[test]
    fn level_ground_is_identity() {
        let pts = tilted_plane_points(0.0, 0.0, 0.0);
        let g = GroundCorrection::fit(&pts).unwrap();
        assert!(g.tilt_deg < 1e-9);
        let q = g.apply_point([1.0, 2.0, 3.0]);
        assert!(
            (q[0] - 1.0).abs() < 1e-12 && (q[1] - 2.0).abs() < 1e-12 && (q[2] - 3.0).abs() < 1e-12
        );
        assert!(GroundCorrection::fit(&[[0.0; 3], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]]).is_none());
    }

    #[test]
    fn shortest_arc_matches_eq_3_10() {
        let v1 = Vector3::new(0.1, -0.2, 1.0);
        let q = shortest_arc(v1, Vector3::z());
        let r = q * v1.normalize();
        assert!((r - Vector3::z()).norm() < 1e-12);
        // rotation axis orthogonal to both vectors
        let axis = q.axis().unwrap().into_inner();
        assert!(axis.dot(&v1).abs() < 1e-12 && axis.z.abs() < 1e-12);
        let q = shortest_arc(Vector3::new(0.0, 0.0, -1.0), Vector3::z());
        assert!((q * Vector3::new(0.0, 0.0, -1.0) - Vector3::z()).norm() < 1e-12);
    }

    #[test]
    fn candidates_from_synthetic_gait_on_a_slope() {
        // A heel marker alternating stance (0.6 s still, on a 2° slope, 3 cm high) and
        // swing (0.4 s, 1.2 m stride, up to 13 cm high) at 100 Hz.
        let slope = 2f64.to_radians().tan();
        let mut track = Vec::new();
        let mut x = 0.0;
        for step in 0..6 {
            for _ in 0..60 {
                track.push([x, 0.1 * (step % 2) as f64, x * slope + 0.03]);
            }
            for k in 0..40 {
                x += 1.2 / 40.0;
                let h = 0.03 + 0.1 * (std::f64::consts::PI * k as f64 / 40.0).sin();
                track.push([x, 0.1 * (step % 2) as f64, x * slope + h]);
            }
        }
        let opts = GroundOptions::default();
        let cand = contact_candidates(&[&track], 100.0, &opts);
        // all stance samples but the first/last of each stance (their central
        // difference sees the swing)
        assert!(
            cand.len() >= 6 * 57 && cand.len() <= 6 * 60,
            "{} candidates",
            cand.len()
        );
        let g = estimate_ground(&[&track], 100.0, &opts).unwrap();
        assert!((g.tilt_deg - 2.0).abs() < 0.05, "tilt {}", g.tilt_deg);
        for p in &cand {
            assert!(g.apply_point(*p)[2].abs() < 2e-3);
        }
    }

    #[test]
    fn foot_plane_correction_projects_contact_markers_rigidly() {
        // Foot flat for frames 0..10 (heel 5 cm, toe 3 cm above ground), then pitched
        // 30° about the toe (heel rise) for frames 10..20.
        let mut heel = Vec::new();
        let mut toe = Vec::new();
        let mut ankle = Vec::new();
        for f in 0..20 {
            let th: f64 = if f < 10 { 0.0 } else { 30f64.to_radians() };
            let toe_p = Vector3::new(0.2, 0.0, 0.03);
            // rotation about +y by +θ lifts a point behind the toe (x < 0)
            let rot = nalgebra::Rotation3::from_axis_angle(&Vector3::y_axis(), th);
            let heel_rel = rot * Vector3::new(-0.2, 0.0, 0.02);
            let ankle_rel = rot * Vector3::new(-0.15, 0.03, 0.09);
            let h = toe_p + heel_rel;
            let a = toe_p + ankle_rel;
            heel.push([h.x, h.y, h.z]);
            toe.push([toe_p.x, toe_p.y, toe_p.z]);
            ankle.push([a.x, a.y, a.z]);
        }
        let fm = [heel.as_slice(), toe.as_slice(), ankle.as_slice()];
        let refs: Vec<usize> = (0..10).collect();
        let c = FootPlaneCorrection::compute(fm, &[&heel, &toe], &refs).unwrap();
        assert!((c.heights[0] - 0.05).abs() < 1e-12 && (c.heights[1] - 0.03).abs() < 1e-12);
        let h2 = c.apply(0, fm, &heel);
        let t2 = c.apply(1, fm, &toe);
        for f in 0..10 {
            assert!(h2[f][2].abs() < 1e-12 && t2[f][2].abs() < 1e-12);
        }
        // rigid: the corrected heel–toe distance is constant over all frames
        let d = |f: usize| (Vector3::from(h2[f]) - Vector3::from(t2[f])).norm();
        for f in 0..20 {
            assert!((d(f) - d(0)).abs() < 1e-12);
        }
        // in the pitched frames the corrected heel is raised, not at ground level
        assert!(h2[15][2] > 0.05);
    }
}
