//! The lab's vertical axis, and the rotation that brings a trial into the internal lab
//! frame (z up).
//!
//! Everything downstream (ground-plane fit, plates' vertical force, IK, contact heights,
//! gravity `−g ẑ`) works in a z-up frame. Vicon files are z-up; many others are not
//! (AnyBody's and Motion Analysis' example data are y-up, `POINT:Y_SCREEN = +Y`). The
//! file's up axis is found, in this order:
//! 1. a setting ([`VerticalAxis`] other than `Auto`);
//! 2. the force plates: each plate's surface normal (from `FORCE_PLATFORM:CORNERS`) must
//!    lie within [`MAX_PLATE_TILT_DEG`] of one and the same file axis; the sign is the
//!    side the markers are on (the subject walks on the plates, not under them);
//! 3. `POINT:Y_SCREEN` (the axis the file's authoring software draws upwards);
//! 4. `+z`.
//!
//! The rotation `R` (internal = `R` · file − `h ẑ`) is proper: with `u` the up axis, the
//! new x is the first of the file's `+x, +y, +z` that is not `±u`, the new y is `u × x`.
//! With force plates whose corners lie in one plane (every corner within
//! [`MAX_PLATE_LEVEL_SPREAD_M`]), that plane is the floor the forces are measured on: `R`
//! also levels it (a shortest-arc rotation after the axis permutation) and `h` is its
//! height, so the internal `z = 0` (the contact model's ground) is the plates' surface.
//! Without plates, or with plates not in one plane, `R` is the permutation and `h = 0`
//! (the lab origin is taken to be on the floor). For a z-up file with level plates at
//! `z = 0` (the bundled Vicon trial) `R` is the identity and `h = 0`. Positions (markers, plate corners, point
//! model outputs and segment axes) get `R` and `h`; lab-frame vectors (ground reaction
//! force outputs) get `R` — before any of them is used.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use super::c3d::ParamTable;
use super::TrialError;

/// Largest angle between a plate's normal and the file axis taken as vertical (deg).
pub const MAX_PLATE_TILT_DEG: f64 = 10.0;
/// Plates with a corner farther than this (m) from their common plane do not define one
/// floor.
pub const MAX_PLATE_LEVEL_SPREAD_M: f64 = 0.01;

/// The file axis that points up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum VerticalAxis {
    /// Detect it (plates, then `POINT:Y_SCREEN`, then `+z`).
    #[default]
    #[serde(rename = "auto")]
    Auto,
    /// `+x` up.
    #[serde(rename = "+x")]
    PosX,
    /// `−x` up.
    #[serde(rename = "-x")]
    NegX,
    /// `+y` up.
    #[serde(rename = "+y")]
    PosY,
    /// `−y` up.
    #[serde(rename = "-y")]
    NegY,
    /// `+z` up.
    #[serde(rename = "+z")]
    PosZ,
    /// `−z` up.
    #[serde(rename = "-z")]
    NegZ,
}

impl VerticalAxis {
    /// `(axis index, sign)`, `None` for `Auto`.
    fn signed(self) -> Option<(usize, f64)> {
        match self {
            VerticalAxis::Auto => None,
            VerticalAxis::PosX => Some((0, 1.0)),
            VerticalAxis::NegX => Some((0, -1.0)),
            VerticalAxis::PosY => Some((1, 1.0)),
            VerticalAxis::NegY => Some((1, -1.0)),
            VerticalAxis::PosZ => Some((2, 1.0)),
            VerticalAxis::NegZ => Some((2, -1.0)),
        }
    }
}

/// Where the up axis came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum UpSource {
    /// The `vertical_axis` setting.
    Setting,
    /// The force plates' normals (sign from the markers).
    ForcePlates,
    /// `POINT:Y_SCREEN`.
    YScreen,
    /// Nothing said otherwise: `+z`.
    Default,
}

/// The file's up axis and the rotation into the internal z-up frame.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LabFrame {
    /// Up axis of the file, e.g. `+y`.
    pub up: String,
    /// Where that came from.
    pub source: UpSource,
    /// internal = rotation · file − floor ẑ.
    #[serde(skip)]
    pub rotation: Matrix3<f64>,
    /// Floor height along the up axis, in the POINT unit (the plates' surface), moved to
    /// the internal `z = 0`.
    pub floor: f64,
    /// Tilt of the plates' plane from the file's up axis that was levelled (deg).
    pub floor_tilt_deg: f64,
}

impl LabFrame {
    /// The identity (z-up file).
    pub fn identity() -> Self {
        LabFrame {
            up: "+z".into(),
            source: UpSource::Default,
            rotation: Matrix3::identity(),
            floor: 0.0,
            floor_tilt_deg: 0.0,
        }
    }

    fn from_axis(axis: usize, sign: f64, source: UpSource) -> Self {
        let mut u = Vector3::zeros();
        u[axis] = sign;
        let x_axis = (0..3).find(|&a| a != axis).unwrap_or(0);
        let mut x = Vector3::zeros();
        x[x_axis] = 1.0;
        let y = u.cross(&x);
        LabFrame {
            up: format!(
                "{}{}",
                if sign > 0.0 { "+" } else { "-" },
                ["x", "y", "z"][axis]
            ),
            source,
            rotation: Matrix3::from_rows(&[x.transpose(), y.transpose(), u.transpose()]),
            floor: 0.0,
            floor_tilt_deg: 0.0,
        }
    }

    /// Rotates one file-frame vector (any unit) into the internal frame.
    pub fn vector(&self, p: [f64; 3]) -> [f64; 3] {
        let v = self.rotation * Vector3::new(p[0], p[1], p[2]);
        [v.x, v.y, v.z]
    }

    /// One file-frame position (POINT unit) in the internal frame (same unit).
    pub fn point(&self, p: [f64; 3]) -> [f64; 3] {
        let v = self.vector(p);
        [v[0], v[1], v[2] - self.floor]
    }

    /// Whether positions come through unchanged.
    pub fn is_identity(&self) -> bool {
        self.rotation == Matrix3::identity() && self.floor == 0.0
    }
}

/// Plate number (1-based), unit normal, surface centre (file frame, POINT unit).
type PlateNormal = (usize, Vector3<f64>, Vector3<f64>);

/// Unit normals of the plates from `FORCE_PLATFORM:CORNERS` (file frame, sign arbitrary),
/// and all their corners; plates with degenerate or missing corners are skipped (parsing
/// the plates reports them).
fn plate_normals(params: &ParamTable, n_plates: usize) -> (Vec<PlateNormal>, Vec<Vector3<f64>>) {
    let raw = params
        .get("FORCE_PLATFORM", "CORNERS")
        .map(|p| p.floats())
        .unwrap_or_default();
    let mut corners = Vec::new();
    // plates beyond CORNERS have none (a float FORCE_PLATFORM:USED can claim 1e18)
    let normals = (0..n_plates.min(raw.len() / 12))
        .filter_map(|i| {
            let c = |k: usize| {
                let b = 12 * i + 3 * k;
                raw.get(b..b + 3).map(|s| Vector3::new(s[0], s[1], s[2]))
            };
            let (c1, c2, c3, c4) = (c(0)?, c(1)?, c(2)?, c(3)?);
            let n = (c1 - c3).cross(&(c2 - c4));
            // non-finite or degenerate corners: left to the plate parser to report
            if !(n.norm() > 1e-9
                && [c1, c2, c3, c4]
                    .iter()
                    .all(|c| c.iter().all(|v| v.is_finite())))
            {
                return None;
            }
            corners.extend([c1, c2, c3, c4]);
            Some((i + 1, n.normalize(), (c1 + c2 + c3 + c4) / 4.0))
        })
        .collect();
    (normals, corners)
}

/// Levels `frame` (an axis permutation) on the floor the plates define: the
/// least-squares plane through all their corners (file frame, POINT unit), if every
/// corner lies within [`MAX_PLATE_LEVEL_SPREAD_M`] of it and its normal within
/// [`MAX_PLATE_TILT_DEG`] of the up axis. Then the plane becomes the internal `z = 0`: a
/// shortest-arc rotation (thesis eq. 3.10) after the permutation, and the floor height.
/// Otherwise (no plates, plates not in one plane) `frame` is returned unchanged.
fn level_on_plates(mut frame: LabFrame, corners: &[Vector3<f64>], to_m: f64) -> LabFrame {
    if corners.len() < 3 {
        return frame;
    }
    let p: Vec<Vector3<f64>> = corners.iter().map(|c| frame.rotation * c).collect();
    let centroid = p.iter().sum::<Vector3<f64>>() / p.len() as f64;
    let m = nalgebra::DMatrix::from_fn(3, p.len(), |r, c| p[c][r] - centroid[r]);
    let Some(svd) = m.try_svd(true, false, 1e-12, 200) else {
        return frame;
    };
    let Some(u) = svd.u else { return frame };
    let k = (0..3)
        .min_by(|&a, &b| svd.singular_values[a].total_cmp(&svd.singular_values[b]))
        .unwrap_or(2);
    let mut n = Vector3::new(u[(0, k)], u[(1, k)], u[(2, k)]);
    if n.z < 0.0 {
        n = -n;
    }
    let worst = p
        .iter()
        .map(|q| (q - centroid).dot(&n).abs())
        .fold(0.0, f64::max);
    let tilt = n.z.clamp(-1.0, 1.0).acos().to_degrees();
    if !(worst * to_m <= MAX_PLATE_LEVEL_SPREAD_M && tilt <= MAX_PLATE_TILT_DEG) {
        return frame;
    }
    let level = super::ground::shortest_arc(n, Vector3::z());
    frame.rotation = level.to_rotation_matrix().into_inner() * frame.rotation;
    frame.floor = (level * centroid).z;
    frame.floor_tilt_deg = tilt;
    frame
}

/// Finds the file's up axis and floor (see the module docs). `markers` are the markers'
/// file-frame samples in the POINT unit (NaN = missing), used only for the sign of a
/// plate-derived axis; `to_m` is metres per POINT unit.
pub fn detect(
    params: &ParamTable,
    n_plates: usize,
    markers: impl IntoIterator<Item = [f64; 3]>,
    setting: VerticalAxis,
    to_m: f64,
    file: &str,
) -> Result<LabFrame, TrialError> {
    let (normals, corners) = plate_normals(params, n_plates);
    if let Some((axis, sign)) = setting.signed() {
        let frame = LabFrame::from_axis(axis, sign, UpSource::Setting);
        return Ok(level_on_plates(frame, &corners, to_m));
    }
    if !normals.is_empty() {
        let cos_max = MAX_PLATE_TILT_DEG.to_radians().cos();
        let mut axis = None;
        for (number, n, _) in &normals {
            let (a, c) =
                (0..3)
                    .map(|a| (a, n[a].abs()))
                    .fold((0, 0.0), |b, x| if x.1 > b.1 { x } else { b });
            if c < cos_max {
                return Err(TrialError::BadPlate {
                    file: file.into(),
                    plate: *number,
                    message: format!(
                        "its surface normal ({:.3}, {:.3}, {:.3}) from FORCE_PLATFORM:CORNERS is \
                         {:.1}° from the nearest lab axis (at most {MAX_PLATE_TILT_DEG}°); set \
                         the trial's vertical_axis to say which axis is up",
                        n.x,
                        n.y,
                        n.z,
                        c.min(1.0).acos().to_degrees()
                    ),
                });
            }
            match axis {
                None => axis = Some((a, *number)),
                Some((a0, n0)) if a0 != a => {
                    return Err(TrialError::Data {
                        file: file.into(),
                        message: format!(
                            "force plates {n0} and {number} lie in different planes (normals \
                             along file axes {} and {}); set the trial's vertical_axis",
                            ["x", "y", "z"][a0],
                            ["x", "y", "z"][a]
                        ),
                    })
                }
                _ => {}
            }
        }
        let (a, _) = axis.expect("at least one plate");
        let level = normals.iter().map(|(_, _, c)| c[a]).sum::<f64>() / normals.len() as f64;
        // The markers are above the floor: the median side of their samples (robust to
        // a few ghost markers). Without markers, POINT:Y_SCREEN's sign if it names this
        // axis, else +.
        let mut side: Vec<f64> = markers
            .into_iter()
            .map(|p| p[a] - level)
            .filter(|v| v.is_finite())
            .collect();
        let sign = if side.is_empty() {
            match y_screen(params) {
                Some((ya, ys)) if ya == a => ys,
                _ => 1.0,
            }
        } else {
            let mid = side.len() / 2;
            let (_, m, _) = side.select_nth_unstable_by(mid, f64::total_cmp);
            if *m >= 0.0 {
                1.0
            } else {
                -1.0
            }
        };
        let frame = LabFrame::from_axis(a, sign, UpSource::ForcePlates);
        return Ok(level_on_plates(frame, &corners, to_m));
    }
    if let Some((a, sign)) = y_screen(params) {
        return Ok(LabFrame::from_axis(a, sign, UpSource::YScreen));
    }
    Ok(LabFrame::identity())
}

/// `POINT:Y_SCREEN` as `(axis, sign)`, if it names an axis.
fn y_screen(params: &ParamTable) -> Option<(usize, f64)> {
    let s = params.get("POINT", "Y_SCREEN")?.string()?;
    match s.trim().to_lowercase().as_str() {
        "+x" | "x" => Some((0, 1.0)),
        "-x" => Some((0, -1.0)),
        "+y" | "y" => Some((1, 1.0)),
        "-y" => Some((1, -1.0)),
        "+z" | "z" => Some((2, 1.0)),
        "-z" => Some((2, -1.0)),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rotations_are_proper_and_map_up_to_z() {
        for axis in 0..3 {
            for sign in [1.0, -1.0] {
                let f = LabFrame::from_axis(axis, sign, UpSource::Setting);
                assert!((f.rotation.determinant() - 1.0).abs() < 1e-12);
                assert!((f.rotation * f.rotation.transpose() - Matrix3::identity()).norm() < 1e-12);
                let mut u = [0.0; 3];
                u[axis] = sign;
                let z = f.vector(u);
                assert!((z[2] - 1.0).abs() < 1e-12 && z[0].abs() < 1e-12 && z[1].abs() < 1e-12);
            }
        }
        assert!(LabFrame::from_axis(2, 1.0, UpSource::Default).is_identity());
        // y-up: (x, y, z) → (x, −z, y)
        let f = LabFrame::from_axis(1, 1.0, UpSource::Setting);
        assert_eq!(f.point([1.0, 2.0, 3.0]), [1.0, -3.0, 2.0]);
        assert_eq!(f.up, "+y");
    }

    #[test]
    fn setting_parses_from_toml_strings() {
        #[derive(Deserialize)]
        struct S {
            v: VerticalAxis,
        }
        let s: S = toml::from_str("v = \"-y\"").unwrap();
        assert_eq!(s.v, VerticalAxis::NegY);
        assert!(toml::from_str::<S>("v = \"up\"").is_err());
    }

    /// The bundled file: plates give +z (with markers, or by Y_SCREEN without any); a
    /// setting overrides; a non-finite corner is skipped, not fed to the plane fit.
    #[test]
    fn detect_on_the_bundled_file() {
        let b = crate::testdata::bytes();
        let params = ParamTable::parse(b).unwrap();
        let n = super::super::forceplate::get_plate_num(&params);
        let markers = [[0.0, 0.0, 900.0], [f64::NAN; 3]];
        let f = detect(&params, n, markers, VerticalAxis::Auto, 1e-3, "t").unwrap();
        assert_eq!((f.up.as_str(), f.source), ("+z", UpSource::ForcePlates));
        assert!(f.is_identity());
        let f = detect(
            &params,
            n,
            std::iter::empty(),
            VerticalAxis::Auto,
            1e-3,
            "t",
        )
        .unwrap();
        assert_eq!(f.up, "+z");
        let f = detect(&params, n, markers, VerticalAxis::NegY, 1e-3, "t").unwrap();
        assert_eq!((f.up.as_str(), f.source), ("-y", UpSource::Setting));
        // markers below the plates: the plates are the ceiling, so up is −z
        let below = [[0.0, 0.0, -900.0]];
        let f = detect(&params, n, below, VerticalAxis::Auto, 1e-3, "t").unwrap();
        assert_eq!(f.up, "-z");
        // a NaN corner: that plate is left out of the normals and the plane fit
        let mut bad = b.to_vec();
        let off = crate::testdata::param_data_offset(&bad, "FORCE_PLATFORM", "CORNERS");
        bad[off..off + 4].copy_from_slice(&f32::NAN.to_le_bytes());
        let params = ParamTable::parse(&bad).unwrap();
        let (normals, corners) = plate_normals(&params, n);
        assert_eq!(normals.len(), n - 1);
        assert_eq!(corners.len(), 4 * (n - 1));
        let f = detect(&params, n, markers, VerticalAxis::PosZ, 1e-3, "t").unwrap();
        assert_eq!(f.up, "+z");
    }
}
