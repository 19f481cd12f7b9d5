//! Marker sets as data (`data/markersets/*.toml`): which marker sits on which model
//! segment, which are required, which are foot markers (weighted `foot_weight`× in IK
//! and used as ground-contact candidates), and the named anatomical landmarks used to
//! derive joint centres (ASIS/PSIS/sacrum, lateral knee epicondyle, lateral malleolus,
//! heel, toe).
//!
//! Format (all tables `deny_unknown_fields`):
//! ```toml
//! name = "..."            # must match the requested name
//! description = "..."
//! foot_weight = 3.0
//! ignore = ["LFHD", ...]  # present in trials but unused (no warning)
//! require_any = [["SACR"], ["LPSI", "RPSI"]]   # at least one group fully present
//! [markers]
//! LASI = { segment = "pelvis", required = true }
//! LHEE = { segment = "calcn_l", required = true, foot = true, weight = 1.0 }
//! [landmarks]
//! l_asis = "LASI"   # ... r_asis, l_psis, r_psis, sacrum, l_knee, ..., r_toe
//! ```

use indexmap::IndexMap;

use serde::{Deserialize, Serialize};

use super::{Side, TrialError};

/// Model segments a marker may be attached to.
pub const SEGMENTS: [&str; 13] = [
    "pelvis", "femur_r", "tibia_r", "talus_r", "calcn_r", "toes_r", "femur_l", "tibia_l",
    "talus_l", "calcn_l", "toes_l", "torso", "hat",
];

const PIG_FULL: &str = include_str!("../../../data/markersets/plug_in_gait_full_body.toml");
const PIG_LOWER: &str = include_str!("../../../data/markersets/plug_in_gait_lower_body.toml");

/// Names of the shipped marker sets.
const CLUSTER_LOWER: &str = include_str!("../../../data/markersets/cluster_lower_body.toml");
pub const BUILTIN: [&str; 3] = [
    "plug_in_gait_full_body",
    "plug_in_gait_lower_body",
    "cluster_lower_body",
];

/// One marker of a set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MarkerDef {
    /// Model segment (one of [`SEGMENTS`]).
    pub segment: String,
    /// A trial without this marker (or with unfillable gaps) is rejected.
    #[serde(default)]
    pub required: bool,
    /// Foot marker: IK weight × `foot_weight`, ground-contact candidate.
    #[serde(default)]
    pub foot: bool,
    /// Base IK weight.
    #[serde(default = "one")]
    pub weight: f64,
}

fn one() -> f64 {
    1.0
}

fn three() -> f64 {
    3.0
}

/// Named landmarks for joint-centre derivation (marker names; optional ones may be
/// absent from the set).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Landmarks {
    /// Left anterior superior iliac spine.
    pub l_asis: String,
    /// Right ASIS.
    pub r_asis: String,
    /// Left posterior superior iliac spine.
    #[serde(default)]
    pub l_psis: Option<String>,
    /// Right PSIS.
    #[serde(default)]
    pub r_psis: Option<String>,
    /// Sacrum (mid-PSIS).
    #[serde(default)]
    pub sacrum: Option<String>,
    /// Left thigh marker (wand or lateral thigh marker: with the hip centre and the knee
    /// marker it spans the plane of the knee joint centre, Plug-in-Gait's chord);
    /// `LTHI` when not given.
    #[serde(default)]
    pub l_thigh: Option<String>,
    /// Right thigh marker; `RTHI` when not given.
    #[serde(default)]
    pub r_thigh: Option<String>,
    /// Left shank marker (wand or lateral shank marker: the ankle centre's chord plane);
    /// `LTIB` when not given.
    #[serde(default)]
    pub l_tibia: Option<String>,
    /// Right shank marker; `RTIB` when not given.
    #[serde(default)]
    pub r_tibia: Option<String>,
    /// Left lateral femoral epicondyle.
    pub l_knee: String,
    /// Right lateral femoral epicondyle.
    pub r_knee: String,
    /// Left lateral malleolus.
    pub l_ankle: String,
    /// Right lateral malleolus.
    pub r_ankle: String,
    /// Left heel.
    pub l_heel: String,
    /// Right heel.
    pub r_heel: String,
    /// Left toe (2nd metatarsal head).
    pub l_toe: String,
    /// Right toe.
    pub r_toe: String,
}

/// A validated marker set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MarkerSet {
    /// Name.
    pub name: String,
    /// Free text.
    #[serde(default)]
    pub description: String,
    /// Weight multiplier of foot markers in IK.
    #[serde(default = "three")]
    pub foot_weight: f64,
    /// Markers that may be present in trials and are deliberately unused.
    #[serde(default)]
    pub ignore: Vec<String>,
    /// At least one of these groups must be fully present in a trial.
    #[serde(default)]
    pub require_any: Vec<Vec<String>>,
    /// Markers by name, in the file's order (which is the IK's order: two sets that
    /// differ only in labels give the same arithmetic).
    pub markers: IndexMap<String, MarkerDef>,
    /// Landmarks.
    pub landmarks: Landmarks,
}

impl MarkerSet {
    /// Parses and validates a marker-set TOML; `name` is used in messages and must
    /// equal the file's `name`.
    pub fn from_toml_str(text: &str, name: &str) -> Result<MarkerSet, TrialError> {
        let set: MarkerSet = toml::from_str(text).map_err(|e| {
            let msg = e.message().to_string();
            // toml reports the offending key in the message ("unknown field `x`")
            let field = e
                .span()
                .and_then(|s| text.get(s))
                .map(|s| s.trim().to_string())
                .filter(|s| !s.is_empty() && s.len() < 60)
                .unwrap_or_else(|| "(document)".into());
            TrialError::MarkerSet {
                name: name.into(),
                field,
                message: msg,
            }
        })?;
        set.validate(name)?;
        Ok(set)
    }

    /// A marker-set file in the built-in format (a user's set): the set's name is the
    /// file's `name`; errors name the file, the field and the marker.
    pub fn from_file_text(text: &str, file: &str) -> Result<MarkerSet, TrialError> {
        #[derive(Deserialize)]
        struct NameOnly {
            name: Option<String>,
        }
        let name = toml::from_str::<toml::Table>(text)
            .ok()
            .and_then(|t| toml::Value::Table(t).try_into::<NameOnly>().ok())
            .and_then(|n| n.name)
            .unwrap_or_default();
        MarkerSet::from_toml_str(text, &name).map_err(|e| match e {
            TrialError::MarkerSet { field, message, .. } => TrialError::MarkerSet {
                name: file.to_string(),
                field,
                message,
            },
            other => other,
        })
    }

    /// What `trial` lacks of this set: each required marker absent from its markers
    /// (virtual points and model outputs never count), and each `require_any` list of
    /// which no group is complete (as `one of [A B | C]`). Empty if the trial fits.
    pub fn missing_in(&self, trial: &super::Trial) -> Vec<String> {
        let mut out: Vec<String> = self
            .required()
            .into_iter()
            .filter(|m| trial.marker(m).is_none())
            .map(str::to_string)
            .collect();
        if !self.require_any.is_empty()
            && !self
                .require_any
                .iter()
                .any(|g| g.iter().all(|m| trial.marker(m).is_some()))
        {
            let groups: Vec<String> = self.require_any.iter().map(|g| g.join(" ")).collect();
            out.push(format!("one of [{}]", groups.join(" | ")));
        }
        out
    }

    /// The first built-in set ([`BUILTIN`], full body before lower body) whose required
    /// markers `trial` has. Otherwise an error that lists, per built-in set, the markers
    /// the trial misses, and says how to write a set file.
    pub fn auto(trial: &super::Trial) -> Result<MarkerSet, TrialError> {
        let mut report = Vec::new();
        for name in BUILTIN {
            let set = MarkerSet::builtin(name)?;
            let missing = set.missing_in(trial);
            if missing.is_empty() {
                return Ok(set);
            }
            report.push(format!("  {name}: misses {}", missing.join(", ")));
        }
        Err(TrialError::Data {
            file: trial.source.clone(),
            message: format!(
                "no built-in marker set fits this trial's markers:\n{}\nWrite a marker-set \
                 file for your labels (the format of data/markersets/*.toml; README \
                 \"Marker sets\") and name it in marker_set / --marker-set.",
                report.join("\n")
            ),
        })
    }

    /// One of the shipped sets ([`BUILTIN`]).
    pub fn builtin(name: &str) -> Result<MarkerSet, TrialError> {
        let text = match name {
            "plug_in_gait_full_body" => PIG_FULL,
            "plug_in_gait_lower_body" => PIG_LOWER,
            "cluster_lower_body" => CLUSTER_LOWER,
            _ => {
                return Err(TrialError::MarkerSet {
                    name: name.into(),
                    field: "name".into(),
                    message: format!(
                        "no built-in marker set of that name (have: {})",
                        BUILTIN.join(", ")
                    ),
                })
            }
        };
        MarkerSet::from_toml_str(text, name)
    }

    fn validate(&self, name: &str) -> Result<(), TrialError> {
        let bad = |field: String, message: String| TrialError::MarkerSet {
            name: name.into(),
            field,
            message,
        };
        if self.name != name {
            return Err(bad(
                "name".into(),
                format!("file says `{}`, expected `{name}`", self.name),
            ));
        }
        if self.markers.is_empty() {
            return Err(bad("markers".into(), "no markers".into()));
        }
        for (side, suffix) in [("right", "_r"), ("left", "_l")] {
            if !self
                .markers
                .values()
                .any(|d| d.foot && d.segment.ends_with(suffix))
            {
                return Err(bad(
                    "markers".into(),
                    format!(
                        "no foot marker on the {side} foot (`foot = true` on a talus{suffix}, \
                         calcn{suffix} or toes{suffix} marker): the ground contact needs them"
                    ),
                ));
            }
        }
        if !(self.foot_weight.is_finite() && self.foot_weight > 0.0) {
            return Err(bad(
                "foot_weight".into(),
                format!("{} must be > 0", self.foot_weight),
            ));
        }
        for (m, d) in &self.markers {
            if !SEGMENTS.contains(&d.segment.as_str()) {
                return Err(bad(
                    format!("markers.{m}.segment"),
                    format!(
                        "unknown segment `{}` (known: {})",
                        d.segment,
                        SEGMENTS.join(", ")
                    ),
                ));
            }
            if !(d.weight.is_finite() && d.weight > 0.0) {
                return Err(bad(
                    format!("markers.{m}.weight"),
                    format!("{} must be > 0", d.weight),
                ));
            }
            if d.foot
                && !["talus", "calcn", "toes"]
                    .iter()
                    .any(|s| d.segment.starts_with(s))
            {
                return Err(bad(
                    format!("markers.{m}.foot"),
                    format!("foot marker on non-foot segment `{}`", d.segment),
                ));
            }
            if self.ignore.contains(m) {
                return Err(bad(
                    "ignore".into(),
                    format!("{m} is both used and ignored"),
                ));
            }
        }
        for (i, group) in self.require_any.iter().enumerate() {
            if group.is_empty() {
                return Err(bad(format!("require_any[{i}]"), "empty group".into()));
            }
            for m in group {
                if !self.markers.contains_key(m) {
                    return Err(bad(
                        format!("require_any[{i}]"),
                        format!("{m} is not in [markers]"),
                    ));
                }
            }
        }
        let l = &self.landmarks;
        let check = |field: &str, v: Option<&String>| -> Result<(), TrialError> {
            if let Some(v) = v {
                if !self.markers.contains_key(v) {
                    return Err(bad(
                        format!("landmarks.{field}"),
                        format!("{v} is not in [markers]"),
                    ));
                }
            }
            Ok(())
        };
        for (f, v) in [
            ("l_asis", Some(&l.l_asis)),
            ("r_asis", Some(&l.r_asis)),
            ("l_psis", l.l_psis.as_ref()),
            ("r_psis", l.r_psis.as_ref()),
            ("sacrum", l.sacrum.as_ref()),
            ("l_thigh", l.l_thigh.as_ref()),
            ("r_thigh", l.r_thigh.as_ref()),
            ("l_tibia", l.l_tibia.as_ref()),
            ("r_tibia", l.r_tibia.as_ref()),
            ("l_knee", Some(&l.l_knee)),
            ("r_knee", Some(&l.r_knee)),
            ("l_ankle", Some(&l.l_ankle)),
            ("r_ankle", Some(&l.r_ankle)),
            ("l_heel", Some(&l.l_heel)),
            ("r_heel", Some(&l.r_heel)),
            ("l_toe", Some(&l.l_toe)),
            ("r_toe", Some(&l.r_toe)),
        ] {
            check(f, v)?;
        }
        if l.sacrum.is_none() && (l.l_psis.is_none() || l.r_psis.is_none()) {
            return Err(bad(
                "landmarks.sacrum".into(),
                "need sacrum or both l_psis and r_psis".into(),
            ));
        }
        Ok(())
    }

    /// IK weight of a marker (`weight`, × `foot_weight` for foot markers).
    pub fn ik_weight(&self, marker: &str) -> Option<f64> {
        self.markers.get(marker).map(|d| {
            if d.foot {
                d.weight * self.foot_weight
            } else {
                d.weight
            }
        })
    }

    /// Foot markers of one side (segment suffix `_l`/`_r`), in the file's order.
    pub fn foot_markers(&self, side: Side) -> Vec<&str> {
        let suffix = match side {
            Side::Left => "_l",
            Side::Right => "_r",
        };
        self.markers
            .iter()
            .filter(|(_, d)| d.foot && d.segment.ends_with(suffix))
            .map(|(m, _)| m.as_str())
            .collect()
    }

    /// All foot markers.
    pub fn all_foot_markers(&self) -> Vec<&str> {
        self.markers
            .iter()
            .filter(|(_, d)| d.foot)
            .map(|(m, _)| m.as_str())
            .collect()
    }

    /// Required markers, in the file's order.
    pub fn required(&self) -> Vec<&str> {
        self.markers
            .iter()
            .filter(|(_, d)| d.required)
            .map(|(m, _)| m.as_str())
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testdata::trial;

    #[test]
    fn builtins_parse_and_match_the_trial() {
        let t = trial();
        for name in BUILTIN
            .into_iter()
            .filter(|n| n.starts_with("plug_in_gait"))
        {
            let s = MarkerSet::builtin(name).unwrap();
            assert_eq!(s.name, name);
            for m in s.required() {
                assert!(
                    t.marker(m).is_some(),
                    "{name}: {m} missing from bundled trial"
                );
            }
            assert_eq!(s.foot_markers(Side::Left), vec!["LHEE", "LTOE"]);
            assert_eq!(s.ik_weight("RHEE"), Some(3.0));
            assert_eq!(s.ik_weight("LASI"), Some(1.0));
        }
        // The cluster set: its lateral thigh and shank markers stand in for the wands.
        let c = MarkerSet::builtin("cluster_lower_body").unwrap();
        assert_eq!(c.landmarks.r_thigh.as_deref(), Some("RThighLateral"));
        assert_eq!(c.landmarks.l_tibia.as_deref(), Some("LShankLateral"));
        assert_eq!(
            c.foot_markers(Side::Right),
            vec!["RHeel", "RToe", "RToeLateral", "RToeMedial"]
        );
        let lm = crate::ik::landmarks_from_markerset(&c);
        assert_eq!(
            lm.thigh,
            ["RThighLateral".to_string(), "LThighLateral".to_string()]
        );
        // … and a trial without them is refused naming the marker.
        let e = t
            .prepare_markers(&c, &super::super::GapOptions::default())
            .unwrap_err();
        assert!(e.to_string().contains("cluster_lower_body"), "{e}");
        let full = MarkerSet::builtin("plug_in_gait_full_body").unwrap();
        assert_eq!(full.markers["C7"].segment, "torso");
        assert!(MarkerSet::builtin("nope").is_err());
    }

    #[test]
    fn unknown_field_and_bad_segment_are_named() {
        let text = PIG_LOWER.replace("foot_weight = 3.0", "foot_weight = 3.0\nfoot_wieght = 2.0");
        let e = MarkerSet::from_toml_str(&text, "plug_in_gait_lower_body").unwrap_err();
        assert!(e.to_string().contains("foot_wieght"), "{e}");
        let text = PIG_LOWER.replace(
            "LTHI = { segment = \"femur_l\"",
            "LTHI = { segment = \"thigh_l\"",
        );
        let e = MarkerSet::from_toml_str(&text, "plug_in_gait_lower_body").unwrap_err();
        let msg = e.to_string();
        assert!(
            msg.contains("markers.LTHI.segment") && msg.contains("thigh_l"),
            "{msg}"
        );
        let text = PIG_LOWER.replace("l_knee = \"LKNE\"", "l_knee = \"LKNX\"");
        let e = MarkerSet::from_toml_str(&text, "plug_in_gait_lower_body").unwrap_err();
        assert!(e.to_string().contains("landmarks.l_knee"), "{e}");
        let e = MarkerSet::from_toml_str(PIG_LOWER, "other").unwrap_err();
        assert!(e.to_string().contains("`name`"), "{e}");
    }
}
