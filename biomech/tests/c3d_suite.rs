//! C3D files from other vendors (fixtures in `data/c3d_samples/`, from the c3d.org
//! sample suite; provenance in `data/README.md`). Reference numbers were printed by
//! ezc3d 1.7.2 (`python3 tests/c3d_suite/fixture_refs.py data/c3d_samples
//! <suite>/sample_02`); where ezc3d cannot be trusted (it refuses big-endian files,
//! and mislays frames after the first in `type1` and `evart`) the reference is
//! ezc3d's reading of a twin file or of frame 0, as noted per test.

use i2s_biomech::trial::c3d::{C3dFile, Processor};
use i2s_biomech::trial::{Trial, TrialError, TrialOptions};

fn fixture(name: &str) -> Vec<u8> {
    let p = format!("{}/../data/c3d_samples/{name}", env!("CARGO_MANIFEST_DIR"));
    std::fs::read(&p).unwrap_or_else(|e| panic!("{p}: {e}"))
}

fn read(name: &str) -> C3dFile {
    C3dFile::read(&fixture(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-6 * b.abs().max(1.0)
}

fn assert_point(c: &C3dFile, k: usize, f: usize, want: [f64; 3]) {
    let got = c.points[k][f].unwrap_or_else(|| panic!("point {k} frame {f} missing"));
    for d in 0..3 {
        assert!(
            close(got[d], want[d]),
            "point {k} frame {f}: {got:?} vs {want:?}"
        );
    }
}

fn assert_analog(c: &C3dFile, ch: usize, s: usize, want: f64) {
    let got = c.analog.channels[ch][s];
    assert!(close(got, want), "analog {ch} sample {s}: {got} vs {want}");
}

fn valid_points(c: &C3dFile) -> usize {
    c.points.iter().flatten().filter(|p| p.is_some()).count()
}

fn gait_options() -> TrialOptions {
    TrialOptions {
        require_force_plates: false,
        ..Default::default()
    }
}

#[test]
fn dec_integer_file() {
    // sample_02/dec_int.c3d: DEC processor, integer points and analog.
    let c = read("dec_int.c3d");
    assert_eq!(c.layout.processor, Processor::Dec);
    assert!(c.layout.scale > 0.0, "integer storage");
    assert_eq!(
        (c.layout.frames, c.layout.n_points, c.layout.analog_channels),
        (89, 36, 16)
    );
    assert_eq!(c.layout.analog_samples_per_frame, 4);
    assert_eq!(valid_points(&c), 2976); // ezc3d: finite points 2976
    assert_point(
        &c,
        0,
        10,
        [363.5681603550911, 361.0375235080719, 81.5427428483963],
    );
    assert_point(
        &c,
        5,
        40,
        [382.12616389989853, 808.9602454304695, 262.6238683462143],
    );
    assert_analog(&c, 0, 5, -6.020000100135803);
    assert_analog(&c, 2, 100, 8.184000194072723);
}

#[test]
fn big_endian_float_file_with_a_wrong_record_offset() {
    // sample_02/sgi_real.c3d: SGI/MIPS (big-endian) floats; ezc3d refuses MIPS, so
    // the reference is ezc3d on the suite's Intel twin pc_real.c3d ("each file
    // contains identical data", sample_02 readme). The POINT:LABELS record's
    // next-record offset is stored little-endian (16129 = 0x3F01 for 0x013F).
    let c = read("sgi_real.c3d");
    assert_eq!(c.layout.processor, Processor::Mips);
    assert!(c.layout.scale < 0.0, "float storage");
    assert_eq!(
        (c.layout.frames, c.layout.n_points, c.layout.analog_channels),
        (89, 36, 16)
    );
    assert!(c.notes.iter().any(|n| n.contains("16129")), "{:?}", c.notes);
    assert_eq!(valid_points(&c), 2976);
    assert_point(
        &c,
        0,
        10,
        [363.5681457519531, 361.03753662109375, 81.54273986816406],
    );
    assert_point(
        &c,
        5,
        40,
        [382.12615966796875, 808.9602661132812, 262.6238708496094],
    );
    assert_analog(&c, 0, 5, -6.020000100135803);
    assert_analog(&c, 2, 100, 8.184000194072723);
    // labels after the bad offset are still there
    assert_eq!(c.point_labels.len(), 36);
    assert!(c.point_labels.iter().all(|l| !l.starts_with("point")));
}

#[test]
fn integer_analog_that_c3dio_refused() {
    // sample_08/TESTBPI.c3d: parameters at block 11 (after a gap), integer analog
    // with OFFSET 2048 and GEN_SCALE 0.5; c3dio 0.8 said AnalogBytesPerFrameMismatch.
    let c = read("TESTBPI.c3d");
    assert_eq!(c.layout.processor, Processor::Intel);
    assert_eq!(
        (c.layout.frames, c.layout.n_points, c.layout.analog_channels),
        (450, 26, 16)
    );
    assert_eq!(c.analog.samples_per_frame, 4);
    assert!((c.analog.rate_hz - 200.0).abs() < 1e-9);
    assert_eq!(c.analog.channels[0].len(), 1800);
    assert_eq!(valid_points(&c), 11474);
    assert_point(
        &c,
        0,
        0,
        [248.58334074169397, 226.83334009349346, 37.41666778177023],
    );
    assert_point(
        &c,
        10,
        200,
        [-75.91666892915964, 675.4166867956519, 369.3333443403244],
    );
    assert_analog(&c, 2, 100, -21.57600051164627);
    assert_analog(&c, 3, 500, -6223.360015869141);
    let t = Trial::from_c3d_bytes(&fixture("TESTBPI.c3d"), "TESTBPI.c3d", &gait_options()).unwrap();
    assert_eq!(t.plates.len(), 2);
    assert_eq!(t.analog.channels.len(), 16);
}

#[test]
fn no_point_units_and_every_point_invalid() {
    // sample_16/basketball.c3d (SIMI): no POINT:UNITS (standard default mm) and
    // every residual −1 ("most C3D applications will report that these files do not
    // contain any valid data points", sample_16 readme); ezc3d: 34 × 22, 0 finite.
    let c = read("basketball.c3d");
    assert_eq!((c.layout.frames, c.layout.n_points), (34, 22));
    assert_eq!(c.layout.analog_channels, 0);
    assert_eq!(c.point_units, "mm");
    assert!(c.params.get("POINT", "UNITS").is_none());
    assert_eq!(valid_points(&c), 0);
    let t = Trial::from_c3d_bytes(
        &fixture("basketball.c3d"),
        "basketball.c3d",
        &gait_options(),
    )
    .unwrap();
    assert_eq!(t.markers.len(), 22);
    assert!(t.markers[0].positions.iter().all(|p| p[0].is_nan()));
}

#[test]
fn parameters_past_the_declared_section() {
    // sample_15/FP1.C3D (Peak Performance): the header declares 3 parameter blocks
    // but the records run to byte 2591 (data start block 7); POINT:UNITS "mete".
    let c = read("FP1.c3d");
    assert!(
        c.notes.iter().any(|n| n.contains("run past")),
        "{:?}",
        c.notes
    );
    assert!(
        c.params.has_group("FORCE_PLATFORM"),
        "group after the declared end"
    );
    assert_eq!(
        (c.layout.frames, c.layout.n_points, c.layout.analog_channels),
        (480, 8, 12)
    );
    assert_eq!(c.analog.samples_per_frame, 10);
    assert_eq!(valid_points(&c), 3840);
    assert_point(
        &c,
        0,
        0,
        [0.7304500341415405, 0.5870667099952698, 0.8107166886329651],
    );
    assert_point(
        &c,
        3,
        100,
        [0.8851726055145264, 0.5995535254478455, 0.210133358836174],
    );
    assert_analog(&c, 0, 0, 0.0146484375);
    assert_analog(&c, 2, 1000, -19.100448608398438);
    // "mete" (metres cut to 4 characters) reads as metres
    let t = Trial::from_c3d_bytes(&fixture("FP1.c3d"), "FP1.c3d", &gait_options()).unwrap();
    let p = t.markers[0].positions[0];
    assert!((p[0] - 0.7304500341415405).abs() < 1e-6 || (p[1] - 0.7304500341415405).abs() < 1e-6);
}

#[test]
fn analog_without_rate_is_laid_out_from_the_header() {
    // sample_28/type1.C3D (BTS): ANALOG:USED 6 but no ANALOG:RATE; the header gives 6
    // analog words per frame (1 per channel), which makes the file size exact.
    // ezc3d reads no analog data and therefore mislays every frame after the first
    // (its markers jump ~2 m between frames), so only frame 0 is its reference.
    let c = read("type1.c3d");
    assert_eq!(
        (c.layout.frames, c.layout.n_points, c.layout.analog_channels),
        (296, 28, 6)
    );
    assert_eq!(c.analog.samples_per_frame, 1);
    assert!((c.analog.rate_hz - 100.0).abs() < 1e-9);
    assert!(c.points[0][0].is_none());
    assert_point(
        &c,
        5,
        0,
        [-1224.6156005859375, 231.81619262695312, 389.2474060058594],
    );
    // frame-to-frame marker steps stay below 0.2 m (100 Hz walking)
    let max_step = c
        .points
        .iter()
        .flat_map(|t| t.windows(2))
        .filter_map(|w| Some((w[0]?, w[1]?)))
        .map(|(a, b)| (0..3).map(|d| (a[d] - b[d]).abs()).fold(0.0, f64::max))
        .fold(0.0, f64::max);
    assert!(max_step < 200.0, "max step {max_step} mm");
    // structure read, but TYPE-1 plates are not usable for gait here
    let e = Trial::from_c3d_bytes(&fixture("type1.c3d"), "type1.c3d", &gait_options()).unwrap_err();
    assert!(
        matches!(e, TrialError::UnsupportedPlate { plate_type: 1, .. }),
        "{e}"
    );
}

#[test]
fn analog_rate_parameter_contradicting_the_header() {
    // sample_11/evart.c3d (Motion Analysis, DEC): ANALOG:RATE 1000 at 60 Hz (16.67
    // per frame) but the header says 17 samples per channel (476 words = 28 × 17),
    // which is what makes the file size come out (within its last block). ezc3d
    // takes ⌊1000/60⌋ = 16 and mislays later frames, so frame 0 is the reference.
    let c = read("evart.c3d");
    assert_eq!(c.layout.processor, Processor::Dec);
    assert_eq!(
        (c.layout.frames, c.layout.n_points, c.layout.analog_channels),
        (243, 22, 28)
    );
    assert_eq!(c.analog.samples_per_frame, 17);
    assert!((c.analog.rate_hz - 1020.0).abs() < 1e-9);
    assert!(
        c.notes.iter().any(|n| n.contains("ANALOG:RATE")),
        "{:?}",
        c.notes
    );
    assert_point(
        &c,
        0,
        0,
        [1757.95356631279, 522.3789167404175, 1437.700138092041],
    );
    assert_point(
        &c,
        3,
        0,
        [1687.035927772522, 418.35275530815125, 1012.5349295139313],
    );
    assert_analog(&c, 0, 0, -1.108213982079178);
    assert_analog(&c, 2, 10, -1.0056919837370515);
}

#[test]
fn bundled_vicon_trial_analog_is_bit_for_bit_c3dio() {
    let p = format!(
        "{}/../data/gait/overground_pig_fullbody.c3d",
        env!("CARGO_MANIFEST_DIR")
    );
    let bytes = std::fs::read(&p).unwrap();
    let c = C3dFile::read(&bytes).unwrap();
    assert!(c.notes.is_empty(), "{:?}", c.notes);
    let reference = c3dio::C3d::from_bytes(&bytes).unwrap();
    assert_eq!(c.analog.channels.len(), reference.analog.cols());
    for (k, ch) in c.analog.channels.iter().enumerate() {
        let r: Vec<f64> = reference.analog.iter_col(k).copied().collect();
        assert_eq!(ch, &r, "channel {k}");
    }
    let t = Trial::from_c3d_bytes(&bytes, "pig.c3d", &TrialOptions::default()).unwrap();
    assert_eq!(t.analog.channels.len(), reference.analog.cols());
}

#[test]
fn corrupt_files_are_refused_with_a_reason_never_a_panic() {
    let good = fixture("TESTBPI.c3d");
    // truncated data section
    let e = C3dFile::read(&good[..good.len() - 2000]).unwrap_err();
    assert!(e.contains("truncated"), "{e}");
    let e =
        Trial::from_c3d_bytes(&good[..good.len() - 2000], "cut.c3d", &gait_options()).unwrap_err();
    assert!(matches!(e, TrialError::Malformed { .. }) && e.to_string().contains("cut.c3d"));
    // a processor byte that is none of 84/85/86
    let mut bad = good.clone();
    let p = (bad[0] as usize - 1) * 512 + 3;
    bad[p] = 0x33;
    assert!(C3dFile::read(&bad).unwrap_err().contains("processor"));
    // cuts and byte flips anywhere: an answer, never a panic
    for fx in ["TESTBPI.c3d", "dec_int.c3d", "sgi_real.c3d", "FP1.c3d"] {
        let b = fixture(fx);
        for i in (0..b.len()).step_by(b.len() / 97 + 1) {
            let _ = C3dFile::read(&b[..i]);
            let mut m = b.clone();
            m[i] ^= 0xA5;
            if i + 1 < m.len() {
                m[i + 1] = m[i + 1].wrapping_add(0x7F);
            }
            let _ = C3dFile::read(&m);
        }
        for i in 0..b.len().min(6144) {
            let mut m = b.clone();
            m[i] = 0xFF;
            let _ = C3dFile::read(&m);
        }
    }
}
