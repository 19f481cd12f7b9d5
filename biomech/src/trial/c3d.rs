//! Minimal C3D parameter-section reader.
//!
//! `c3dio` parses the header and the 3D/analog data, but it *consumes* the groups it
//! understands (POINT, ANALOG, FORCE_PLATFORM, EVENT) out of its parameter table and
//! keeps no parameter names we can read back. We therefore read the parameter section
//! ourselves (it is small and well specified) and use `c3dio` only for the data
//! section.
//!
//! Layout (C3D user guide, ch. 3): the header's first byte gives the 512-byte block
//! where parameters start; that block begins with 4 bytes (`[1] = 0x50`, `[2]` = number
//! of parameter blocks, `[3]` = processor type 84 Intel / 85 DEC / 86 MIPS). Then a
//! chain of records: `i8 name_len` (negative = locked), `i8 id` (negative = group,
//! positive = parameter of group `id`), the name, `i16` offset to the next record
//! (counted from the offset field itself; 0 ends the chain), then for parameters:
//! `i8 type` (−1 char, 1 byte, 2 i16, 4 f32), `u8 ndims`, dims, data (column-major,
//! first dimension fastest), `u8 desc_len`, description.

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
            .map(|ch| String::from_utf8_lossy(ch).trim().to_string())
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
    groups: HashMap<String, HashMap<String, Param>>,
}

/// Why the parameter section could not be read.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamError(pub String);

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
        let n_blocks = bytes[start + 2] as usize;
        let end = (start + n_blocks.max(1) * 512).min(bytes.len());
        let mut table = ParamTable {
            processor: Some(processor),
            groups: HashMap::new(),
        };
        let mut group_names: HashMap<i8, String> = HashMap::new();
        let mut pending: Vec<(i8, String, Param)> = Vec::new();
        let mut p = start + 4;
        let need = |p: usize, n: usize| -> Result<(), ParamError> {
            if p + n > end {
                Err(ParamError(format!(
                    "parameter record at byte {p} runs past the parameter section (ends at {end})"
                )))
            } else {
                Ok(())
            }
        };
        loop {
            need(p, 2)?;
            let name_len = (bytes[p] as i8).unsigned_abs() as usize;
            let id = bytes[p + 1] as i8;
            if name_len == 0 || id == 0 {
                break;
            }
            need(p + 2, name_len + 2)?;
            let name = String::from_utf8_lossy(&bytes[p + 2..p + 2 + name_len])
                .trim()
                .to_uppercase();
            let q = p + 2 + name_len;
            let next = processor.i16([bytes[q], bytes[q + 1]]);
            if id < 0 {
                group_names.insert(-id, name);
            } else {
                let mut r = q + 2;
                need(r, 2)?;
                let ty = bytes[r] as i8;
                let nd = bytes[r + 1] as usize;
                r += 2;
                need(r, nd)?;
                let dims: Vec<usize> = bytes[r..r + nd].iter().map(|&d| d as usize).collect();
                r += nd;
                let count: usize = dims.iter().product();
                let size = (ty as i32).unsigned_abs() as usize;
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
                    4 => ParamData::Float(
                        raw.chunks_exact(4)
                            .map(|c| processor.f32([c[0], c[1], c[2], c[3]]))
                            .collect(),
                    ),
                    t => {
                        return Err(ParamError(format!(
                            "parameter {name} has unknown data type {t}"
                        )))
                    }
                };
                pending.push((id, name, Param { dims, data }));
            }
            if next <= 0 {
                break;
            }
            p = q + next as usize;
        }
        for (gid, name, param) in pending {
            let group = group_names
                .get(&gid)
                .cloned()
                .unwrap_or_else(|| format!("#{gid}"));
            table.groups.entry(group).or_default().insert(name, param);
        }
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

/// Where and how the 3D/analog data are stored (header + POINT parameters).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DataLayout {
    /// Byte order / float format.
    pub processor: Processor,
    /// Points per frame.
    pub n_points: usize,
    /// Analog samples (all channels) per frame.
    pub analog_per_frame: usize,
    /// Number of frames.
    pub frames: usize,
    /// `POINT:SCALE`; negative = float storage.
    pub scale: f64,
    /// Byte offset of the data section.
    pub data_offset: usize,
    /// Header frame rate (Hz).
    pub header_rate: f64,
}

impl DataLayout {
    /// Reads the layout and checks that the file holds all the frames it declares.
    pub fn new(bytes: &[u8], params: &ParamTable) -> Result<DataLayout, String> {
        let processor = params.processor.unwrap_or(Processor::Intel);
        let w =
            |i: usize| -> usize { processor.i16([bytes[2 * i], bytes[2 * i + 1]]) as u16 as usize };
        let n_points = w(1);
        let analog_per_frame = w(2);
        let (first, last) = (w(3), w(4));
        let header_scale = processor.f32([bytes[12], bytes[13], bytes[14], bytes[15]]) as f64;
        let scale = params.float("POINT", "SCALE").unwrap_or(header_scale);
        let header_rate = processor.f32([bytes[20], bytes[21], bytes[22], bytes[23]]) as f64;
        let data_start = params
            .get("POINT", "DATA_START")
            .and_then(|p| p.ints().first().copied())
            .map(|v| v as u16 as usize)
            .filter(|&v| v >= 1)
            .unwrap_or(w(8));
        if data_start < 1 {
            return Err(format!("data start block {data_start} invalid"));
        }
        let frames = params
            .get("POINT", "FRAMES")
            .and_then(|p| p.ints().first().copied())
            .map(|f| f as u16 as usize)
            .filter(|&f| f > 0)
            .unwrap_or_else(|| (last + 1).saturating_sub(first));
        let layout = DataLayout {
            processor,
            n_points,
            analog_per_frame,
            frames,
            scale,
            data_offset: (data_start - 1) * 512,
            header_rate,
        };
        let need = layout.data_offset + frames * layout.bytes_per_frame();
        if bytes.len() < need {
            return Err(format!(
                "truncated: {} bytes, but {frames} frames of {n_points} points and {analog_per_frame} analog samples need {need} bytes",
                bytes.len()
            ));
        }
        Ok(layout)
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

#[cfg(test)]
mod tests {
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
    fn short_input_is_an_error() {
        assert!(ParamTable::parse(&[0u8; 100]).is_err());
        let mut b = vec![0u8; 600];
        b[0] = 2; // parameters at block 2, beyond the end
        assert!(ParamTable::parse(&b).is_err());
    }
}
