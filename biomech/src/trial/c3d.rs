//! C3D reader: header, parameter section, 3D points and analog samples.
//!
//! Everything is read here (no external C3D crate): the parameter table keeps every
//! group and name so other modules can look them up, and the data section is laid
//! out from the header and the POINT/ANALOG parameters, cross-checked against the
//! file size where vendors disagree with themselves (see [`DataLayout::new`]).
//!
//! Layout (C3D user guide, ch. 3): the header's first byte gives the 512-byte block
//! where parameters start; that block begins with 4 bytes (`[1] = 0x50`, `[2]` = number
//! of parameter blocks, `[3]` = processor type 84 Intel / 85 DEC / 86 MIPS). Then a
//! chain of records: `i8 name_len` (negative = locked), `i8 id` (negative = group,
//! positive = parameter of group `id`), the name, `i16` offset to the next record
//! (counted from the offset field itself; 0 ends the chain), then for parameters:
//! `i8 type` (−1 char, 1 byte, 2 i16, 4 f32), `u8 ndims`, dims, data (column-major,
//! first dimension fastest), `u8 desc_len`, description.
//!
//! # Tolerance (what real files from the c3d.org sample suite need)
//! Each tolerance is recorded as a note in [`ParamTable::notes`] / [`DataLayout::new_with_notes`].
//! - The header's parameter block count is often too small (Motion Analysis, Mega,
//!   Vicon 1990s): the section is taken to extend to the data start block of the
//!   header when that lies further.
//! - The offset to the next record is unsigned (as ezc3d reads it). If it points past
//!   the section, the record directly following the current one (its end, after the
//!   description) is tried instead — some writers stored that offset in the wrong
//!   byte order; if nothing plausible is there, the chain ends there.
//! - A record that does not fit in the section, or has an unknown data type, ends the
//!   chain (keeping what was read) instead of refusing the file.
//! - Strings are trimmed of blanks and NULs; missing `POINT:UNITS` is left to the
//!   caller (the standard's default is mm).

use std::collections::HashMap;

/// Byte order / float format of the file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Processor {
    /// Little-endian IEEE.
    Intel,
    /// Little-endian words, DEC VAX floats.
    Dec,
    /// Big-endian IEEE.
    Mips,
}

impl Processor {
    fn i16(self, b: [u8; 2]) -> i16 {
        match self {
            Processor::Mips => i16::from_be_bytes(b),
            _ => i16::from_le_bytes(b),
        }
    }
    fn f32(self, b: [u8; 4]) -> f32 {
        match self {
            Processor::Intel => f32::from_le_bytes(b),
            Processor::Mips => f32::from_be_bytes(b),
            // VAX F-float: swap 16-bit words, reinterpret as IEEE, divide by 4.
            Processor::Dec => f32::from_le_bytes([b[2], b[3], b[0], b[1]]) / 4.0,
        }
    }
}

/// Typed parameter payload.
#[derive(Debug, Clone, PartialEq)]
pub enum ParamData {
    /// Character data (`type = -1`).
    Char(Vec<u8>),
    /// Unsigned byte data (`type = 1`).
    Byte(Vec<u8>),
    /// 16-bit integers (`type = 2`).
    Int(Vec<i16>),
    /// 32-bit floats (`type = 4`).
    Float(Vec<f32>),
}

/// One parameter: dimensions (first fastest) and data.
#[derive(Debug, Clone, PartialEq)]
pub struct Param {
    /// Dimensions as stored (empty = scalar).
    pub dims: Vec<usize>,
    /// Payload.
    pub data: ParamData,
}

impl Param {
    /// All numeric values as f64 (chars are not numbers: empty).
    pub fn floats(&self) -> Vec<f64> {
        match &self.data {
            ParamData::Float(v) => v.iter().map(|&x| x as f64).collect(),
            ParamData::Int(v) => v.iter().map(|&x| x as f64).collect(),
            ParamData::Byte(v) => v.iter().map(|&x| x as f64).collect(),
            ParamData::Char(_) => Vec::new(),
        }
    }
    /// Integer values (floats rounded).
    pub fn ints(&self) -> Vec<i64> {
        match &self.data {
            ParamData::Int(v) => v.iter().map(|&x| x as i64).collect(),
            ParamData::Byte(v) => v.iter().map(|&x| x as i64).collect(),
            ParamData::Float(v) => v.iter().map(|&x| x.round() as i64).collect(),
            ParamData::Char(_) => Vec::new(),
        }
    }
    /// Character data split into trimmed strings along the first dimension.
    pub fn strings(&self) -> Vec<String> {
        let ParamData::Char(c) = &self.data else {
            return Vec::new();
        };
        let w = if self.dims.len() >= 2 {
            self.dims[0].max(1)
        } else {
            c.len().max(1)
        };
        c.chunks(w)
            .map(|ch| {
                String::from_utf8_lossy(ch)
                    .trim_matches(|c: char| c.is_whitespace() || c == '\0')
                    .to_string()
            })
            .collect()
    }
    /// First string (for scalar char parameters such as units).
    pub fn string(&self) -> Option<String> {
        self.strings().into_iter().next()
    }
}

/// The whole parameter table, keyed by upper-case `GROUP` then `NAME`.
#[derive(Debug, Clone, Default)]
pub struct ParamTable {
    /// Processor type of the file.
    pub processor: Option<Processor>,
    /// Deviations from the standard that were tolerated while reading (empty for a
    /// clean file), e.g. a parameter chain that ran past the declared section.
    pub notes: Vec<String>,
    groups: HashMap<String, HashMap<String, Param>>,
}

/// Why the parameter section could not be read.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamError(pub String);

/// One record of the parameter chain, as far as it could be decoded.
enum Record {
    /// A group (id > 0 here) and where the record ends (after its description).
    Group { id: i8, name: String, end: usize },
    /// A parameter of group `group`.
    Param {
        group: i8,
        name: String,
        param: Param,
        end: usize,
    },
}

/// Decodes the record at `p` (name length byte) whose `next` offset field is at `q`,
/// within `bytes[..end]`. `Err` says why it does not fit.
fn decode_record(
    bytes: &[u8],
    processor: Processor,
    p: usize,
    end: usize,
) -> Result<(Record, usize, u16), String> {
    let need = |at: usize, n: usize| -> Result<(), String> {
        if at + n > end {
            Err(format!(
                "parameter record at byte {p} runs past the parameter section (ends at {end})"
            ))
        } else {
            Ok(())
        }
    };
    need(p, 2)?;
    let name_len = (bytes[p] as i8).unsigned_abs() as usize;
    let id = bytes[p + 1] as i8;
    need(p + 2, name_len + 2)?;
    let name = String::from_utf8_lossy(&bytes[p + 2..p + 2 + name_len])
        .trim_matches(|c: char| c.is_whitespace() || c == '\0')
        .to_uppercase();
    let q = p + 2 + name_len;
    let next = processor.i16([bytes[q], bytes[q + 1]]) as u16;
    let description_end = |at: usize| -> Result<usize, String> {
        // description length byte and text; a record cut inside its description
        // still counts (the description is not used)
        if at >= end {
            return Ok(end);
        }
        Ok((at + 1 + bytes[at] as usize).min(end))
    };
    if id < 0 {
        let end_at = description_end(q + 2)?;
        return Ok((
            Record::Group {
                // −128 has no positive counterpart (parameters name groups 1…127):
                // kept as −128, a group no parameter belongs to
                id: id.wrapping_neg(),
                name,
                end: end_at,
            },
            q,
            next,
        ));
    }
    let mut r = q + 2;
    need(r, 2)?;
    let ty = bytes[r] as i8;
    let nd = bytes[r + 1] as usize;
    r += 2;
    need(r, nd)?;
    let dims: Vec<usize> = bytes[r..r + nd].iter().map(|&d| d as usize).collect();
    r += nd;
    // up to 255 dimensions of up to 255: the product can overflow
    let count = dims
        .iter()
        .try_fold(1usize, |a, &d| a.checked_mul(d))
        .filter(|&c| c <= end)
        .ok_or_else(|| {
            format!("parameter {name} (record at byte {p}) has dimensions {dims:?} larger than the section")
        })?;
    let size = match ty {
        -1 | 1 => 1,
        2 => 2,
        4 => 4,
        t => {
            return Err(format!(
                "parameter {name} (record at byte {p}) has unknown data type {t}"
            ))
        }
    };
    need(r, count * size)?;
    let raw = &bytes[r..r + count * size];
    let data = match ty {
        -1 => ParamData::Char(raw.to_vec()),
        1 => ParamData::Byte(raw.to_vec()),
        2 => ParamData::Int(
            raw.chunks_exact(2)
                .map(|c| processor.i16([c[0], c[1]]))
                .collect(),
        ),
        _ => ParamData::Float(
            raw.chunks_exact(4)
                .map(|c| processor.f32([c[0], c[1], c[2], c[3]]))
                .collect(),
        ),
    };
    let end_at = description_end(r + count * size)?;
    Ok((
        Record::Param {
            group: id,
            name,
            param: Param { dims, data },
            end: end_at,
        },
        q,
        next,
    ))
}

/// Whether `p` looks like the start of a parameter record: a printable name of the
/// given length and a non-zero group id.
fn plausible_record(bytes: &[u8], p: usize, end: usize) -> bool {
    if p + 2 > end {
        return false;
    }
    let n = (bytes[p] as i8).unsigned_abs() as usize;
    let id = bytes[p + 1] as i8;
    n > 0
        && id != 0
        && p + 2 + n <= end
        && bytes[p + 2..p + 2 + n]
            .iter()
            .all(|&c| c.is_ascii_graphic() || c == b' ')
}

impl ParamTable {
    /// Parses the parameter section of a C3D byte image.
    pub fn parse(bytes: &[u8]) -> Result<ParamTable, ParamError> {
        if bytes.len() < 512 {
            return Err(ParamError(format!(
                "file is {} bytes, shorter than the 512-byte header",
                bytes.len()
            )));
        }
        let first_block = bytes[0] as usize;
        if first_block == 0 {
            return Err(ParamError("header gives parameter block 0".into()));
        }
        let start = (first_block - 1) * 512;
        if bytes.len() < start + 4 {
            return Err(ParamError(format!(
                "parameter section at byte {start} lies beyond the end of the file ({} bytes)",
                bytes.len()
            )));
        }
        let processor = match bytes[start + 3] {
            84 => Processor::Intel,
            85 => Processor::Dec,
            86 => Processor::Mips,
            p => return Err(ParamError(format!("unknown processor type {p}"))),
        };
        let mut notes = Vec::new();
        let n_blocks = bytes[start + 2] as usize;
        let declared_end = start + n_blocks.max(1) * 512;
        // The header's data start block (word 9) bounds the section from above when
        // the declared block count is too small.
        let header_data_start = processor.i16([bytes[16], bytes[17]]) as u16 as usize;
        let data_offset = header_data_start.saturating_sub(1) * 512;
        let end = if data_offset > declared_end {
            data_offset
        } else {
            declared_end
        }
        .min(bytes.len());
        let mut table = ParamTable {
            processor: Some(processor),
            notes: Vec::new(),
            groups: HashMap::new(),
        };
        let mut group_names: HashMap<i8, String> = HashMap::new();
        let mut pending: Vec<(i8, String, Param)> = Vec::new();
        let mut p = start + 4;
        let mut past_declared = false;
        loop {
            if p + 2 > end {
                notes.push(format!(
                    "parameter chain ends at byte {p} without a terminating record"
                ));
                break;
            }
            let name_len = (bytes[p] as i8).unsigned_abs() as usize;
            let id = bytes[p + 1] as i8;
            if name_len == 0 || id == 0 {
                break;
            }
            let (record, q, next) = match decode_record(bytes, processor, p, end) {
                Ok(r) => r,
                Err(why) => {
                    notes.push(format!("{why}; the parameter chain ends there"));
                    break;
                }
            };
            let record_end = match record {
                Record::Group { id, name, end } => {
                    group_names.insert(id, name);
                    end
                }
                Record::Param {
                    group,
                    name,
                    param,
                    end,
                } => {
                    pending.push((group, name, param));
                    end
                }
            };
            if !past_declared && record_end > declared_end {
                past_declared = true;
                notes.push(format!(
                    "parameters run past the {n_blocks} block(s) the header declares (to byte {end})"
                ));
            }
            if next == 0 {
                break;
            }
            let by_offset = q + next as usize;
            if by_offset + 2 <= end {
                p = by_offset;
            } else if plausible_record(bytes, record_end, end)
                || (record_end + 2 <= end && bytes[record_end] == 0)
            {
                notes.push(format!(
                    "record at byte {p}: next-record offset {next} points past the section; \
                     continued with the record that follows it (byte {record_end})"
                ));
                p = record_end;
            } else {
                notes.push(format!(
                    "record at byte {p}: next-record offset {next} points past the section; \
                     the parameter chain ends there"
                ));
                break;
            }
        }
        for (gid, name, param) in pending {
            let group = group_names
                .get(&gid)
                .cloned()
                .unwrap_or_else(|| format!("#{gid}"));
            table.groups.entry(group).or_default().insert(name, param);
        }
        table.notes = notes;
        Ok(table)
    }

    /// A parameter by group and name (case-insensitive).
    pub fn get(&self, group: &str, name: &str) -> Option<&Param> {
        self.groups
            .get(&group.to_uppercase())
            .and_then(|g| g.get(&name.to_uppercase()))
    }

    /// Whether a group exists.
    pub fn has_group(&self, group: &str) -> bool {
        self.groups.contains_key(&group.to_uppercase())
    }

    /// Strings of a parameter, concatenating Vicon-style continuation parameters
    /// (`LABELS`, `LABELS2`, `LABELS3`, …) used when more than 255 entries exist.
    pub fn strings_continued(&self, group: &str, name: &str) -> Vec<String> {
        let mut out = self
            .get(group, name)
            .map(|p| p.strings())
            .unwrap_or_default();
        let mut k = 2;
        while let Some(p) = self.get(group, &format!("{name}{k}")) {
            out.extend(p.strings());
            k += 1;
        }
        out
    }

    /// First float of a parameter.
    pub fn float(&self, group: &str, name: &str) -> Option<f64> {
        self.get(group, name)
            .and_then(|p| p.floats().first().copied())
    }
}

/// Where and how the 3D/analog data are stored (header + POINT/ANALOG parameters).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DataLayout {
    /// Byte order / float format.
    pub processor: Processor,
    /// Points per frame.
    pub n_points: usize,
    /// Analog samples (all channels) per frame: `analog_channels · analog_samples_per_frame`.
    pub analog_per_frame: usize,
    /// Analog channels stored in each analog sample.
    pub analog_channels: usize,
    /// Analog samples per channel per 3D frame.
    pub analog_samples_per_frame: usize,
    /// Number of frames.
    pub frames: usize,
    /// File frame number of the first frame (header word 4).
    pub first_frame: usize,
    /// `POINT:SCALE`; negative = float storage.
    pub scale: f64,
    /// Byte offset of the data section.
    pub data_offset: usize,
    /// Header frame rate (Hz).
    pub header_rate: f64,
    /// 3D frame rate used for the layout: `POINT:RATE`, else the header rate.
    pub point_rate: f64,
}

/// The most frames of no data (no points, no analog) a layout takes: the header's
/// largest frame count.
const MAX_EMPTY_FRAMES: usize = u16::MAX as usize;

/// First value of a parameter as an unsigned 16-bit count (C3D stores counts in
/// signed words; Vicon stores large frame counts as floats).
fn count_param(params: &ParamTable, group: &str, name: &str) -> Option<usize> {
    let p = params.get(group, name)?;
    match &p.data {
        ParamData::Float(v) => v
            .first()
            .filter(|x| x.is_finite() && **x >= 0.0)
            .map(|x| x.round() as usize),
        _ => p.ints().first().map(|&v| v as u16 as usize),
    }
}

impl DataLayout {
    /// Reads the layout and checks that the file holds all the frames it declares.
    pub fn new(bytes: &[u8], params: &ParamTable) -> Result<DataLayout, String> {
        DataLayout::new_with_notes(bytes, params).map(|(l, _)| l)
    }

    /// As [`DataLayout::new`], also returning the inconsistencies that were resolved.
    ///
    /// Parameters are taken over the header (as the C3D user guide and ezc3d do), but
    /// vendors disagree with themselves: where the header and the parameters give
    /// different point counts or analog samples per frame, the candidate that makes
    /// the data section end in the file's last 512-byte block wins, then the first
    /// one that fits in the file. Analog samples per frame candidates, in order:
    /// header total (word 3) when it equals `ANALOG:USED ×` (`ANALOG:RATE / POINT:RATE`),
    /// `ANALOG:USED ×` the rate ratio (when whole), the header total, and
    /// `ANALOG:USED ×` the header's samples per channel (word 10).
    pub fn new_with_notes(
        bytes: &[u8],
        params: &ParamTable,
    ) -> Result<(DataLayout, Vec<String>), String> {
        if bytes.len() < 512 {
            return Err(format!(
                "file is {} bytes, shorter than the 512-byte header",
                bytes.len()
            ));
        }
        let mut notes = Vec::new();
        let processor = params.processor.unwrap_or(Processor::Intel);
        let w =
            |i: usize| -> usize { processor.i16([bytes[2 * i], bytes[2 * i + 1]]) as u16 as usize };
        let header_points = w(1);
        let header_analog = w(2);
        let (first, last) = (w(3), w(4));
        let header_scale = processor.f32([bytes[12], bytes[13], bytes[14], bytes[15]]) as f64;
        let header_spf = w(9);
        let scale = params
            .float("POINT", "SCALE")
            .filter(|s| s.is_finite())
            .unwrap_or(header_scale);
        let header_rate = processor.f32([bytes[20], bytes[21], bytes[22], bytes[23]]) as f64;
        let point_rate = params
            .float("POINT", "RATE")
            .filter(|r| r.is_finite() && *r > 0.0)
            .unwrap_or(header_rate);
        // Data start: POINT:DATA_START, else the header; a block at or before the
        // parameter section (Motion Analysis writes 1) is not a data start.
        let param_block = bytes[0] as usize;
        let mut data_starts = vec![];
        for v in [count_param(params, "POINT", "DATA_START"), Some(w(8))]
            .into_iter()
            .flatten()
        {
            let inside = v
                .checked_sub(1)
                .and_then(|b| b.checked_mul(512))
                .is_some_and(|o| o <= bytes.len());
            if v > param_block && inside && !data_starts.contains(&v) {
                data_starts.push(v);
            }
        }
        if data_starts.is_empty() {
            return Err(format!(
                "no valid data start block (header {}, POINT:DATA_START {:?}, parameters at block {param_block})",
                w(8),
                count_param(params, "POINT", "DATA_START")
            ));
        }
        let header_frames = (last + 1).saturating_sub(first);
        let mut frame_counts = vec![];
        if let Some(f) = count_param(params, "POINT", "FRAMES").filter(|&f| f > 0) {
            frame_counts.push(f);
        }
        if header_frames > 0 && !frame_counts.contains(&header_frames) {
            frame_counts.push(header_frames);
        }
        if frame_counts.is_empty() {
            frame_counts.push(0);
        }
        let word = if scale < 0.0 { 4 } else { 2 };

        // --- candidates ---
        let mut point_counts = vec![];
        if let Some(n) = count_param(params, "POINT", "USED") {
            point_counts.push(n);
        }
        if !point_counts.contains(&header_points) {
            point_counts.push(header_points);
        }
        let channels = count_param(params, "ANALOG", "USED")
            .unwrap_or_else(|| header_analog.checked_div(header_spf).unwrap_or(0));
        let mut analog_totals: Vec<usize> = Vec::new();
        if channels == 0 {
            analog_totals.push(0);
            if header_analog > 0 {
                // data present that no channel describes: skip it, but keep the layout
                analog_totals.push(header_analog);
            }
        } else {
            let ratio = params
                .float("ANALOG", "RATE")
                .filter(|r| r.is_finite() && *r > 0.0)
                .map(|r| r / point_rate)
                .filter(|x| x.is_finite() && (x - x.round()).abs() < 1e-3 && x.round() >= 1.0)
                .map(|x| x.round() as usize);
            // a ratio too large to count samples with is no candidate
            let by_ratio = ratio.and_then(|k| k.checked_mul(channels));
            let mut cands = Vec::new();
            if by_ratio == Some(header_analog) {
                cands.push(header_analog);
            }
            if let Some(t) = by_ratio {
                cands.push(t);
            }
            cands.push(header_analog);
            cands.push(header_spf * channels);
            for t in cands {
                if t > 0 && t % channels == 0 && !analog_totals.contains(&t) {
                    analog_totals.push(t);
                }
            }
            if analog_totals.is_empty() {
                // nothing consistent: one sample per frame, if it fits
                analog_totals.push(channels);
            }
        }
        // Bytes a combination needs; `None` (more than any file holds) never fits — a
        // frame count such as a float POINT:FRAMES of 1e30 must not wrap around. Frames
        // of no point and no analog data take no bytes, so the file size confirms no
        // count of them: more than the header can state (65535) is not taken (1e18 such
        // frames were "read" one by one).
        let need = |ds: usize, nf: usize, np: usize, na: usize| -> Option<usize> {
            let per_frame = np.checked_mul(4)?.checked_add(na)?.checked_mul(word)?;
            if per_frame == 0 && nf > MAX_EMPTY_FRAMES {
                return None;
            }
            (ds - 1)
                .checked_mul(512)?
                .checked_add(nf.checked_mul(per_frame)?)
        };
        let fits = |n: Option<usize>| n.is_some_and(|n| bytes.len() >= n);
        let fits_exactly =
            |n: Option<usize>| n.is_some_and(|n| bytes.len() >= n && bytes.len() - n < 512);
        let mut combos = Vec::new();
        for &ds in &data_starts {
            for &nf in &frame_counts {
                for &np in &point_counts {
                    for &na in &analog_totals {
                        combos.push((ds, nf, np, na));
                    }
                }
            }
        }
        let choice = combos
            .iter()
            .find(|&&(ds, nf, np, na)| fits_exactly(need(ds, nf, np, na)))
            .or_else(|| {
                combos
                    .iter()
                    .find(|&&(ds, nf, np, na)| fits(need(ds, nf, np, na)))
            })
            .copied();
        let (data_start, frames, np, na) = match choice {
            Some(c) => c,
            None => {
                let (ds, nf, np, na) = combos[0];
                if np == 0 && na == 0 {
                    return Err(format!(
                        "{nf} frames of no point and no analog data: more than the \
                         {MAX_EMPTY_FRAMES} the header can declare, and nothing in the \
                         file to confirm them"
                    ));
                }
                let n = need(ds, nf, np, na)
                    .map(|n| format!("{n} bytes"))
                    .unwrap_or_else(|| "more bytes than a file can hold".into());
                return Err(format!(
                    "truncated: {} bytes, but {nf} frames of {np} points and {na} analog samples need {n}",
                    bytes.len()
                ));
            }
        };
        if data_start != data_starts[0] {
            notes.push(format!(
                "POINT:DATA_START {} does not fit the file; used the header's block {data_start}",
                data_starts[0]
            ));
        } else if data_start != w(8) {
            notes.push(format!(
                "header data start block {} differs from POINT:DATA_START {data_start}; used the parameter",
                w(8)
            ));
        }
        let data_offset = (data_start - 1) * 512;
        if frames != frame_counts[0] {
            notes.push(format!(
                "POINT:FRAMES {} does not fit the file; used the header's {frames} frames",
                frame_counts[0]
            ));
        }
        if np != header_points {
            notes.push(format!(
                "header says {header_points} points per frame, POINT:USED {np}; used {np}"
            ));
        } else if point_counts[0] != np {
            notes.push(format!(
                "POINT:USED {} does not fit the file; used the header's {np} points",
                point_counts[0]
            ));
        }
        let (analog_channels, spf) = if channels == 0 {
            if na > 0 {
                notes.push(format!(
                    "ANALOG:USED is 0 but the header declares {na} analog samples per frame; skipped"
                ));
            }
            (0, 0)
        } else {
            (channels, na / channels)
        };
        if na != header_analog {
            notes.push(format!(
                "header says {header_analog} analog samples per frame; used {analog_channels} channels × {spf}"
            ));
        }
        Ok((
            DataLayout {
                processor,
                n_points: np,
                analog_per_frame: na,
                analog_channels,
                analog_samples_per_frame: spf,
                frames,
                first_frame: first,
                scale,
                data_offset,
                header_rate,
                point_rate,
            },
            notes,
        ))
    }

    fn word(&self) -> usize {
        if self.scale < 0.0 {
            4
        } else {
            2
        }
    }

    /// Bytes per frame (points + analog).
    pub fn bytes_per_frame(&self) -> usize {
        (4 * self.n_points + self.analog_per_frame) * self.word()
    }

    /// Point coordinates (file units) per point, per frame; `None` where the sample
    /// is invalid: the 4th word (camera mask/residual) negative, as the C3D spec
    /// defines, or — if `zero_is_missing` — all three coordinates exactly zero.
    pub fn read_points(&self, bytes: &[u8], zero_is_missing: bool) -> Vec<Vec<Option<[f64; 3]>>> {
        let wsz = self.word();
        let p = self.processor;
        let mut out = vec![Vec::with_capacity(self.frames); self.n_points];
        for f in 0..self.frames {
            let base = self.data_offset + f * self.bytes_per_frame();
            for (k, track) in out.iter_mut().enumerate() {
                let o = base + 4 * k * wsz;
                let val = |i: usize| -> f64 {
                    let b = &bytes[o + i * wsz..o + (i + 1) * wsz];
                    if wsz == 4 {
                        p.f32([b[0], b[1], b[2], b[3]]) as f64
                    } else {
                        p.i16([b[0], b[1]]) as f64
                    }
                };
                let fourth = val(3);
                let xyz = if wsz == 4 {
                    [val(0), val(1), val(2)]
                } else {
                    let s = self.scale.abs();
                    [val(0) * s, val(1) * s, val(2) * s]
                };
                let missing = fourth < 0.0 || (zero_is_missing && xyz.iter().all(|v| *v == 0.0));
                track.push((!missing).then_some(xyz));
            }
        }
        out
    }
}

/// The analog section, converted to physical units.
#[derive(Debug, Clone, PartialEq)]
pub struct AnalogSection {
    /// Analog sample rate (Hz): `ANALOG:RATE` when it equals samples-per-frame × the
    /// point rate, else that product.
    pub rate_hz: f64,
    /// Samples per channel per 3D frame.
    pub samples_per_frame: usize,
    /// `ANALOG:LABELS` (+ `LABELS2`, …) as stored; may be shorter than `channels`.
    pub labels: Vec<String>,
    /// `ANALOG:UNITS` (+ continuations) as stored; may be shorter than `channels`.
    pub units: Vec<String>,
    /// Values per channel, `frames · samples_per_frame` each:
    /// `(raw − OFFSET) · SCALE · GEN_SCALE`.
    pub channels: Vec<Vec<f64>>,
}

/// Numeric values of `GROUP:NAME` followed by `NAME2`, `NAME3`, … (Vicon's
/// continuation for more than 255 entries). Integers go through `int` (signed or
/// unsigned reading of the stored word).
fn numbers_continued(
    params: &ParamTable,
    group: &str,
    name: &str,
    mut int: impl FnMut(i16) -> f64,
) -> Vec<f64> {
    let mut out = Vec::new();
    let mut k = 1;
    loop {
        let key = if k == 1 {
            name.to_string()
        } else {
            format!("{name}{k}")
        };
        let Some(p) = params.get(group, &key) else {
            break;
        };
        match &p.data {
            ParamData::Int(v) => out.extend(v.iter().map(|&x| int(x))),
            ParamData::Float(v) => out.extend(v.iter().map(|&x| x as f64)),
            ParamData::Byte(v) => out.extend(v.iter().map(|&x| x as f64)),
            ParamData::Char(_) => {}
        }
        k += 1;
    }
    out
}

impl DataLayout {
    /// Reads the analog section: integer (signed, or unsigned when `ANALOG:FORMAT` is
    /// `UNSIGNED`) or float words as the point scale says, minus `ANALOG:OFFSET`,
    /// times the channel's `ANALOG:SCALE` and `ANALOG:GEN_SCALE`. Missing scales count
    /// as 1, missing offsets as 0 (noted in `notes`).
    pub fn read_analog(
        &self,
        bytes: &[u8],
        params: &ParamTable,
        notes: &mut Vec<String>,
    ) -> AnalogSection {
        let n = self.analog_channels;
        let spf = self.analog_samples_per_frame;
        let unsigned = params
            .get("ANALOG", "FORMAT")
            .and_then(|p| p.string())
            .is_some_and(|f| f.eq_ignore_ascii_case("UNSIGNED"));
        // UNSIGNED data: offsets are unsigned words too. Signed data: the one value a
        // signed offset cannot sensibly mean, −32768, is the offset-binary midpoint
        // +32768 that Vicon writes for 16-bit channels (ezc3d takes |offset|).
        let mut wrapped = 0;
        let offsets = numbers_continued(params, "ANALOG", "OFFSET", |x| {
            if unsigned {
                x as u16 as f64
            } else if x == i16::MIN {
                wrapped += 1;
                32768.0
            } else {
                x as f64
            }
        });
        if wrapped > 0 {
            notes.push(format!(
                "ANALOG:OFFSET −32768 on {wrapped} channel(s) taken as +32768"
            ));
        }
        let scales = numbers_continued(params, "ANALOG", "SCALE", |x| x as f64);
        let gen_scale = params
            .float("ANALOG", "GEN_SCALE")
            .filter(|g| g.is_finite())
            .unwrap_or_else(|| {
                if n > 0 {
                    notes.push("ANALOG:GEN_SCALE missing; taken as 1".into());
                }
                1.0
            });
        if n > 0 && scales.len() < n {
            notes.push(format!(
                "ANALOG:SCALE has {} of {n} channels; the rest taken as 1",
                scales.len()
            ));
        }
        if n > 0 && offsets.len() < n {
            notes.push(format!(
                "ANALOG:OFFSET has {} of {n} channels; the rest taken as 0",
                offsets.len()
            ));
        }
        let wsz = self.word();
        let p = self.processor;
        let mut channels = vec![Vec::with_capacity(self.frames * spf); n];
        let factor: Vec<f64> = (0..n)
            .map(|c| scales.get(c).copied().unwrap_or(1.0) * gen_scale)
            .collect();
        let offset: Vec<f64> = (0..n)
            .map(|c| offsets.get(c).copied().unwrap_or(0.0))
            .collect();
        for f in 0..self.frames {
            let base = self.data_offset + f * self.bytes_per_frame() + 4 * self.n_points * wsz;
            for s in 0..spf {
                for (c, ch) in channels.iter_mut().enumerate() {
                    let o = base + (s * n + c) * wsz;
                    let b = &bytes[o..o + wsz];
                    let raw = if wsz == 4 {
                        p.f32([b[0], b[1], b[2], b[3]]) as f64
                    } else if unsigned {
                        p.i16([b[0], b[1]]) as u16 as f64
                    } else {
                        p.i16([b[0], b[1]]) as f64
                    };
                    ch.push((raw - offset[c]) * factor[c]);
                }
            }
        }
        let declared = params
            .float("ANALOG", "RATE")
            .filter(|r| r.is_finite() && *r > 0.0);
        let implied = spf as f64 * self.point_rate;
        let rate_hz = match declared {
            Some(r) if spf == 0 || (r - implied).abs() <= 1e-6 * implied.max(1.0) => r,
            Some(r) => {
                notes.push(format!(
                    "ANALOG:RATE {r} Hz disagrees with {spf} samples per frame at {} Hz; using {implied} Hz",
                    self.point_rate
                ));
                implied
            }
            None => implied,
        };
        AnalogSection {
            rate_hz,
            samples_per_frame: spf,
            labels: params.strings_continued("ANALOG", "LABELS"),
            units: params.strings_continued("ANALOG", "UNITS"),
            channels,
        }
    }
}

/// A C3D file read at the structure level: parameters, layout, points, analog.
#[derive(Debug, Clone)]
pub struct C3dFile {
    /// The parameter table.
    pub params: ParamTable,
    /// Where the data are.
    pub layout: DataLayout,
    /// Point coordinates (file units) per point, per frame, as [`DataLayout::read_points`]
    /// with `zero_is_missing = false`.
    pub points: Vec<Vec<Option<[f64; 3]>>>,
    /// `POINT:LABELS` (+ continuations), padded with `point<k>` to the point count.
    pub point_labels: Vec<String>,
    /// `POINT:UNITS`, or `mm` (the standard's default) when missing.
    pub point_units: String,
    /// The analog section.
    pub analog: AnalogSection,
    /// Every tolerated deviation from the standard (parameters, layout, analog).
    pub notes: Vec<String>,
}

impl C3dFile {
    /// Reads the whole structure of a C3D byte image; `Err` says why it is not a
    /// readable C3D file (never panics).
    pub fn read(bytes: &[u8]) -> Result<C3dFile, String> {
        let params = ParamTable::parse(bytes).map_err(|e| e.0)?;
        let (layout, mut notes) = DataLayout::new_with_notes(bytes, &params)?;
        notes.splice(0..0, params.notes.iter().cloned());
        let points = layout.read_points(bytes, false);
        let mut point_labels = params.strings_continued("POINT", "LABELS");
        if point_labels.len() < points.len() {
            notes.push(format!(
                "POINT:LABELS has {} of {} labels",
                point_labels.len(),
                points.len()
            ));
        }
        for k in point_labels.len()..points.len() {
            point_labels.push(format!("point{}", k + 1));
        }
        point_labels.truncate(points.len());
        let point_units = match params.get("POINT", "UNITS").and_then(|p| p.string()) {
            Some(u) if !u.is_empty() => u,
            _ => {
                notes.push("POINT:UNITS missing; taken as mm".into());
                "mm".into()
            }
        };
        let analog = layout.read_analog(bytes, &params, &mut notes);
        Ok(C3dFile {
            params,
            layout,
            points,
            point_labels,
            point_units,
            analog,
            notes,
        })
    }
}

/// Small C3D images built in tests (regression inputs of the fuzzer).
#[cfg(test)]
pub(crate) mod tiny {
    /// A parameter of [`tiny_c3d`]: group, name, type (−1, 1, 2, 4), dims, data bytes.
    pub(crate) type P<'a> = (&'a str, &'a str, i8, &'a [u8], Vec<u8>);

    pub(crate) fn f32s(v: &[f32]) -> Vec<u8> {
        v.iter().flat_map(|x| x.to_le_bytes()).collect()
    }

    pub(crate) fn i16s(v: &[i16]) -> Vec<u8> {
        v.iter().flat_map(|x| x.to_le_bytes()).collect()
    }

    /// A minimal Intel C3D: the header (points, analog samples per frame, frames 1 …
    /// `frames`, scale, rate), the parameters from block 2, `data` from the block after.
    pub(crate) fn tiny_c3d(
        points: u16,
        analog: u16,
        frames: u16,
        scale: f32,
        params: &[P],
        data: &[u8],
    ) -> Vec<u8> {
        let mut groups: Vec<&str> = Vec::new();
        for (g, ..) in params {
            if !groups.contains(g) {
                groups.push(g);
            }
        }
        let mut sec = vec![0u8, 0x50, 0, 84];
        let mut records: Vec<Vec<u8>> = Vec::new();
        for (i, g) in groups.iter().enumerate() {
            let mut r = vec![g.len() as u8, (-(i as i8 + 1)) as u8];
            r.extend_from_slice(g.as_bytes());
            records.push(r);
        }
        for (g, n, ty, dims, bytes) in params {
            let gid = groups.iter().position(|x| x == g).unwrap() as u8 + 1;
            let mut r = vec![n.len() as u8, gid];
            r.extend_from_slice(n.as_bytes());
            records.push(r);
            let r = records.last_mut().unwrap();
            // the offset field goes here: filled below
            r.extend_from_slice(&[0, 0, *ty as u8, dims.len() as u8]);
            r.extend_from_slice(dims);
            r.extend_from_slice(bytes);
        }
        let last = records.len() - 1;
        for (k, mut r) in records.into_iter().enumerate() {
            let name_len = r[0] as usize;
            let is_group = (r[1] as i8) < 0;
            if is_group {
                r.extend_from_slice(&[0, 0]);
            }
            r.push(0); // description length
            let field = 2 + name_len;
            let next = if k == last {
                0
            } else {
                (r.len() - field) as u16
            };
            r[field..field + 2].copy_from_slice(&next.to_le_bytes());
            sec.extend_from_slice(&r);
        }
        let blocks = sec.len().div_ceil(512);
        sec[2] = blocks as u8;
        sec.resize(blocks * 512, 0);
        let data_start = (2 + blocks) as u16;
        let mut h = vec![0u8; 512];
        h[0] = 2;
        h[1] = 0x50;
        h[2..4].copy_from_slice(&points.to_le_bytes());
        h[4..6].copy_from_slice(&analog.to_le_bytes());
        h[6..8].copy_from_slice(&1u16.to_le_bytes());
        h[8..10].copy_from_slice(&frames.to_le_bytes());
        h[12..16].copy_from_slice(&scale.to_le_bytes());
        h[16..18].copy_from_slice(&data_start.to_le_bytes());
        h[20..24].copy_from_slice(&100f32.to_le_bytes());
        let mut out = h;
        out.extend_from_slice(&sec);
        out.extend_from_slice(data);
        out.resize(out.len().div_ceil(512) * 512, 0);
        out
    }

    /// One point, one analog channel at 2 samples per frame, 2 frames, float storage.
    pub(crate) fn one_point_one_channel(extra: &[P]) -> Vec<u8> {
        let mut params: Vec<P> = vec![
            ("POINT", "USED", 2, &[], i16s(&[1])),
            ("POINT", "SCALE", 4, &[], f32s(&[-1.0])),
            ("POINT", "RATE", 4, &[], f32s(&[100.0])),
            ("ANALOG", "USED", 2, &[], i16s(&[1])),
        ];
        params.extend(extra.iter().cloned());
        // per frame: x y z residual, then 2 analog samples
        let frame = f32s(&[1.0, 2.0, 3.0, 0.0, 0.5, 0.25]);
        let data = [frame.clone(), frame].concat();
        tiny_c3d(1, 2, 2, -1.0, &params, &data)
    }
}

#[cfg(test)]
mod tests {
    use super::tiny::*;
    use super::*;

    #[test]
    fn dec_float_conversion() {
        // 1.0 in VAX F-float is 0x4080 0x0000 stored as bytes [0x80, 0x40, 0x00, 0x00].
        let v = Processor::Dec.f32([0x80, 0x40, 0x00, 0x00]);
        assert!((v - 1.0).abs() < 1e-7, "{v}");
        assert_eq!(Processor::Mips.i16([0x01, 0x02]), 0x0102);
        assert_eq!(Processor::Intel.i16([0x01, 0x02]), 0x0201);
    }

    #[test]
    fn tiny_c3d_reads() {
        let b = one_point_one_channel(&[("ANALOG", "RATE", 4, &[], f32s(&[200.0]))]);
        let c = C3dFile::read(&b).unwrap();
        assert_eq!((c.layout.frames, c.layout.n_points), (2, 1));
        assert_eq!(c.points[0][1], Some([1.0, 2.0, 3.0]));
        assert_eq!(c.analog.channels, vec![vec![0.5, 0.25, 0.5, 0.25]]);
    }

    /// Found by the fuzzer (`study/examples/fuzz.rs`, target c3d): `ANALOG:RATE` =
    /// f32::MAX made the rate ratio saturate to `usize::MAX`; `ratio × ANALOG:USED`
    /// wrapped (overflow panic with overflow checks) and the analog section's capacity
    /// overflowed. Now a ratio that does not count samples is
    /// no candidate, and the header's samples per frame are used.
    #[test]
    fn huge_analog_rate_is_no_sample_count() {
        for rate in [f32::MAX, 1e30, 3e9] {
            let b = one_point_one_channel(&[("ANALOG", "RATE", 4, &[], f32s(&[rate]))]);
            let c = C3dFile::read(&b).unwrap();
            assert_eq!(c.layout.analog_samples_per_frame, 2, "{rate}");
            assert_eq!(c.analog.channels[0].len(), 4);
        }
    }

    /// Frame counts and data starts stored as floats can be anything up to 3.4e38: the
    /// bytes they need are counted without wrapping (a wrapped count "fitted" the file,
    /// then the reads ran past its end), and a count no file can hold never fits.
    #[test]
    fn huge_frame_counts_and_data_starts_do_not_wrap() {
        for frames in [f32::MAX, 1.8446744e19, 4.2949673e9, 2147483648.0] {
            let b = one_point_one_channel(&[("POINT", "FRAMES", 4, &[], f32s(&[frames]))]);
            let (l, notes) = DataLayout::new_with_notes(&b, &ParamTable::parse(&b).unwrap())
                .unwrap_or_else(|e| panic!("{frames}: {e}"));
            assert_eq!(l.frames, 2, "{frames}");
            assert!(
                notes.iter().any(|n| n.contains("POINT:FRAMES")),
                "{notes:?}"
            );
            assert!(C3dFile::read(&b).is_ok());
        }
        for start in [f32::MAX, 3.6028797e16] {
            let b = one_point_one_channel(&[("POINT", "DATA_START", 4, &[], f32s(&[start]))]);
            assert_eq!(C3dFile::read(&b).unwrap().layout.frames, 2, "{start}");
        }
    }

    /// Found by the fuzzer (target c3d; a panic with overflow checks only): a group
    /// record with id byte 0x80 (−128) was negated in `i8`.
    #[test]
    fn group_id_minus_128_is_no_group() {
        let mut b = one_point_one_channel(&[]);
        // the first record is the POINT group: its id byte at block 2 + 4 + 1
        assert_eq!(b[512 + 5] as i8, -1);
        b[512 + 5] = 0x80;
        let t = ParamTable::parse(&b).unwrap();
        assert!(!t.has_group("POINT") && t.get("#1", "USED").is_some());
    }

    /// Found by the fuzzer (target c3d; overflow checks only): a data start block of 0
    /// (header word 9 or `POINT:DATA_START`) underflowed `block − 1` before it was
    /// compared with the parameter block.
    #[test]
    fn data_start_block_zero_is_no_data_start() {
        let b = one_point_one_channel(&[("POINT", "DATA_START", 2, &[], i16s(&[0]))]);
        assert_eq!(C3dFile::read(&b).unwrap().layout.frames, 2);
        let mut b = one_point_one_channel(&[]);
        b[16] = 0;
        b[17] = 0;
        let e = C3dFile::read(&b).unwrap_err();
        assert!(e.contains("no valid data start block (header 0"), "{e}");
    }

    /// Found while fuzzing (a hang, not a panic): no points, no analog channels and a
    /// float `POINT:FRAMES` of 1e18 — zero bytes per frame, so every count "fits" — and
    /// the reader looped over 1e18 empty frames. Such a count is taken only up to what
    /// the header can state; beyond it, the header's count or an error.
    #[test]
    fn frames_of_no_data_are_not_counted_past_the_header() {
        let params = |frames: f32| -> Vec<P> {
            vec![
                ("POINT", "USED", 2, &[], i16s(&[0])),
                ("POINT", "SCALE", 4, &[], f32s(&[-1.0])),
                ("POINT", "RATE", 4, &[], f32s(&[100.0])),
                ("POINT", "FRAMES", 4, &[], f32s(&[frames])),
            ]
        };
        // the header says 2 frames: taken
        let b = tiny_c3d(0, 0, 2, -1.0, &params(1e18), &[]);
        assert_eq!(C3dFile::read(&b).unwrap().layout.frames, 2);
        // the header says none either: an error naming the count
        let b = tiny_c3d(0, 0, 0, -1.0, &params(1e18), &[]);
        let e = C3dFile::read(&b).unwrap_err();
        assert!(
            e.contains("999999984306749440 frames of no point and no analog data"),
            "{e}"
        );
        // a count the header could state stays as it was
        let b = tiny_c3d(0, 0, 0, -1.0, &params(60000.0), &[]);
        assert_eq!(C3dFile::read(&b).unwrap().layout.frames, 60000);
    }

    #[test]
    fn short_input_is_an_error() {
        assert!(ParamTable::parse(&[0u8; 100]).is_err());
        let mut b = vec![0u8; 600];
        b[0] = 2; // parameters at block 2, beyond the end
        assert!(ParamTable::parse(&b).is_err());
    }
}
