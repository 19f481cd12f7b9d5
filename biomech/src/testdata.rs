//! Test fixtures: the bundled walk, assembled once per test process with the default
//! stage settings (no study layer), for the tests of this crate and the ones above it.

use std::sync::OnceLock;

use crate::assemble::{AssembleSettings, TrialData};
use crate::trial::{MarkerSet, Trial, TrialOptions};

/// The marker set of the bundled walk.
pub const BUNDLED_MARKER_SET: &str = "plug_in_gait_full_body";

/// The bundled walk's marker set.
pub fn bundled_marker_set() -> MarkerSet {
    MarkerSet::builtin(BUNDLED_MARKER_SET).expect("built-in marker set")
}

/// The bundled walk assembled with `settings`.
pub fn assemble(settings: &AssembleSettings) -> TrialData {
    TrialData::build(bytes(), PATH, &bundled_marker_set(), settings, None, None)
        .expect("bundled trial assembles")
}

/// The bundled walk assembled with the default settings, built once.
pub fn bundled() -> &'static TrialData {
    static C: OnceLock<TrialData> = OnceLock::new();
    C.get_or_init(|| assemble(&AssembleSettings::default()))
}

/// Path of the bundled walk (`data/gait/overground_pig_fullbody.c3d`).
pub const PATH: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../data/gait/overground_pig_fullbody.c3d"
);

/// The bundled walk's bytes, read once.
pub fn bytes() -> &'static [u8] {
    static B: OnceLock<Vec<u8>> = OnceLock::new();
    B.get_or_init(|| std::fs::read(PATH).expect("bundled C3D"))
}

/// Finds the byte offset of parameter `name` of the group with id `gid` and
/// returns the offset of its data (after type/dims).
pub fn param_data_offset(b: &[u8], group: &str, name: &str) -> usize {
    let start = (b[0] as usize - 1) * 512 + 4;
    let mut p = start;
    let mut gid = 0i8;
    // first pass: group id
    loop {
        let nl = (b[p] as i8).unsigned_abs() as usize;
        let id = b[p + 1] as i8;
        if nl == 0 {
            break;
        }
        let nm = std::str::from_utf8(&b[p + 2..p + 2 + nl]).unwrap();
        let q = p + 2 + nl;
        if id < 0 && nm == group {
            gid = -id;
        }
        let next = i16::from_le_bytes([b[q], b[q + 1]]);
        if next <= 0 {
            break;
        }
        p = q + next as usize;
    }
    assert!(gid > 0, "group {group}");
    let mut p = start;
    loop {
        let nl = (b[p] as i8).unsigned_abs() as usize;
        let id = b[p + 1] as i8;
        let nm = std::str::from_utf8(&b[p + 2..p + 2 + nl]).unwrap();
        let q = p + 2 + nl;
        if id == gid && nm == name {
            let nd = b[q + 3] as usize;
            return q + 4 + nd;
        }
        let next = i16::from_le_bytes([b[q], b[q + 1]]);
        assert!(next > 0, "parameter {group}:{name} not found");
        p = q + next as usize;
    }
}

/// The bundled walk read with the default options (markers and plates only), once.
pub fn trial() -> &'static Trial {
    static T: OnceLock<Trial> = OnceLock::new();
    T.get_or_init(|| {
        Trial::from_c3d_bytes(
            bytes(),
            "overground_pig_fullbody.c3d",
            &TrialOptions::default(),
        )
        .expect("bundled trial loads")
    })
}

/// A copy of a C3D file's bytes with POINT labels renamed (`map`: old → new; a new
/// label must fit the file's label width). For tests of other labs' marker names.
pub fn relabel_points(b: &[u8], map: &[(&str, &str)]) -> Vec<u8> {
    let mut out = b.to_vec();
    let data = param_data_offset(b, "POINT", "LABELS");
    // dims sit right before the data: [width, count]
    let (width, count) = (b[data - 2] as usize, b[data - 1] as usize);
    for k in 0..count {
        let slot = &mut out[data + k * width..data + (k + 1) * width];
        let label = String::from_utf8_lossy(slot).trim().to_string();
        if let Some((_, new)) = map.iter().find(|(old, _)| *old == label) {
            assert!(new.len() <= width, "label {new} longer than {width}");
            slot.fill(b' ');
            slot[..new.len()].copy_from_slice(new.as_bytes());
        }
    }
    out
}
