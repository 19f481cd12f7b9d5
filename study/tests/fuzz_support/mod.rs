//! Seeded fuzzing of the product's input parsers, shared by `tests/fuzz.rs` (a small
//! fixed corpus in the test suite) and `examples/fuzz.rs` (the long run with figures).
//! No cargo-fuzz, no nightly: a deterministic mutator (ChaCha8 seeded per input) over
//! the bundled files, each input fed to the entry point a user's file goes through,
//! inside `catch_unwind`.
//!
//! The four targets:
//! - `c3d`: `Trial::from_c3d_bytes` with the pipeline's trial options (what `submit`'s
//!   check and every job run), then `MarkerSet::auto` / `missing_in` on the trial.
//!   Seeds: the repository's C3Ds cut to a few frames (header frame count patched).
//! - `study`: `spec::parse_spec` (as `read_study_file`), then `spec::prepare` with the
//!   inputs it names supplied, then `spec::enumerate` when the study is small.
//!   Seeds: `studies/*.toml` and each kind's example spec.
//! - `marker_set`: `MarkerSet::from_file_text` (a user's marker-set file), then the
//!   queries the pipeline makes of a set and `missing_in` against a small trial.
//! - `mjcf`: `Model::from_xml_strs` and `MuscleSet::from_xml` with one of the five
//!   MyoLeg files mutated and the other four as bundled.
//!
//! Input `i` of target `t` under seed `s` depends on `(s, t, i)` only, so a finding is
//! reproduced by its three numbers (`examples/fuzz.rs --repro t:i --seed s`). Inputs
//! `0..corpus.len()` are the seeds unmutated (they must parse). Non-UTF-8 text is read
//! as `String::from_utf8_lossy` (the parsers take `&str`; the product's own UTF-8 check
//! comes before them), so such mutations reach the parsers as U+FFFD.
//!
//! Besides panics, an input that allocates more than `alloc_limit` bytes beyond what was
//! live before it (the counting allocator, when the binary installs [`CountingAlloc`]),
//! takes longer than `slow_ms`, or runs past `hang_s` (a watchdog thread, which then
//! exits the process naming the input) is a finding.
#![allow(dead_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::{Cell, RefCell};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Once};
use std::time::{Duration, Instant};

use i2s_biomech::model::Model;
use i2s_biomech::muscle::{MuscleSet, XmlSource};
use i2s_biomech::numeric::splitmix64;
use i2s_biomech::trial::c3d::{DataLayout, ParamTable, Processor};
use i2s_biomech::trial::{MarkerSet, Trial, TrialOptions};
use i2s_study::settings::{MarkerSetChoice, PipelineSettings};
use i2s_study::spec;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

// ---------------------------------------------------------------------------------
// Allocation accounting
// ---------------------------------------------------------------------------------

thread_local! {
    static LIVE: Cell<usize> = const { Cell::new(0) };
    static PEAK: Cell<usize> = const { Cell::new(0) };
    /// The input being run on this thread (target index << 48 | iteration), for the
    /// message of a refused allocation; `u64::MAX` when none.
    static CURRENT: Cell<u64> = const { Cell::new(u64::MAX) };
}

/// Requests above this are refused (the process aborts, naming the input first): no
/// parser input of a few hundred KiB should ask for this much.
const HARD_CAP: usize = 8 << 30;

/// The system allocator, counting live bytes and their peak per thread.
pub struct CountingAlloc;

fn note_alloc(size: usize) {
    let live = LIVE.with(|l| {
        let v = l.get().wrapping_add(size);
        l.set(v);
        v
    });
    PEAK.with(|p| {
        if live > p.get() {
            p.set(live)
        }
    });
}

fn note_free(size: usize) {
    LIVE.with(|l| l.set(l.get().wrapping_sub(size)));
}

fn refuse(size: usize) {
    use std::io::Write;
    // No allocation here: format into a stack buffer.
    let mut buf = [0u8; 160];
    let id = CURRENT.with(Cell::get);
    let mut w = &mut buf[..];
    let _ = writeln!(
        w,
        "FUZZ HUGE ALLOCATION: {size} bytes requested by input target#{} iteration {}",
        id >> 48,
        id & ((1 << 48) - 1)
    );
    let left = w.len();
    let n = buf.len() - left;
    let _ = std::io::stderr().write_all(&buf[..n]);
}

unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if layout.size() > HARD_CAP {
            refuse(layout.size());
            return std::ptr::null_mut();
        }
        let p = System.alloc(layout);
        if !p.is_null() {
            note_alloc(layout.size());
        }
        p
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        if layout.size() > HARD_CAP {
            refuse(layout.size());
            return std::ptr::null_mut();
        }
        let p = System.alloc_zeroed(layout);
        if !p.is_null() {
            note_alloc(layout.size());
        }
        p
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        System.dealloc(ptr, layout);
        note_free(layout.size());
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if new_size > HARD_CAP {
            refuse(new_size);
            return std::ptr::null_mut();
        }
        let p = System.realloc(ptr, layout, new_size);
        if !p.is_null() {
            note_free(layout.size());
            note_alloc(new_size);
        }
        p
    }
}

// ---------------------------------------------------------------------------------
// Panic capture
// ---------------------------------------------------------------------------------

thread_local! {
    static CAPTURING: Cell<bool> = const { Cell::new(false) };
    static CAUGHT: RefCell<Option<String>> = const { RefCell::new(None) };
}

static HOOK: Once = Once::new();

/// Installs (once) a panic hook that, on a thread running fuzz inputs, records the
/// message and location instead of printing them; other panics (a test's own asserts)
/// go to the previous hook.
fn install_hook() {
    HOOK.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if CAPTURING.with(Cell::get) {
                let msg = if let Some(s) = info.payload().downcast_ref::<&str>() {
                    s.to_string()
                } else if let Some(s) = info.payload().downcast_ref::<String>() {
                    s.clone()
                } else {
                    "(non-string panic payload)".to_string()
                };
                let at = info
                    .location()
                    .map(|l| format!("{}:{}:{}", l.file(), l.line(), l.column()))
                    .unwrap_or_default();
                CAUGHT.with(|c| *c.borrow_mut() = Some(format!("{msg} (at {at})")));
            } else {
                previous(info);
            }
        }));
    });
}

// ---------------------------------------------------------------------------------
// The mutator
// ---------------------------------------------------------------------------------

/// What kind of file a target reads (chooses the mutations).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// C3D: byte-level mutations, biased to the header and the parameter section, and
    /// typed overwrites of parameter records.
    C3d,
    /// TOML text: token- and line-level mutations, plus byte-level ones.
    Toml,
    /// XML text, likewise.
    Xml,
}

const INTERESTING_U8: [u8; 12] = [0, 0xff, 0x7f, 0x80, 1, 2, 0x40, 0x20, 0x50, 84, 85, 86];
const INTERESTING_U16: [u16; 14] = [
    0, 1, 2, 3, 4, 0x7fff, 0x8000, 0xffff, 0x00ff, 0xff00, 0x0100, 512, 1000, 0x7ffe,
];
const INTERESTING_U32: [u32; 8] = [
    0,
    1,
    0xffff_ffff,
    0x7fff_ffff,
    0x8000_0000,
    0x0001_0000,
    0x0000_ffff,
    0x4000_0000,
];
const INTERESTING_F32: [f32; 16] = [
    f32::NAN,
    f32::INFINITY,
    f32::NEG_INFINITY,
    f32::MAX,
    -f32::MAX,
    f32::MIN_POSITIVE,
    1e-45,
    -0.0,
    0.0,
    -1.0,
    1.0,
    0.5,
    1e10,
    2147483648.0,
    4294967296.0,
    -1e30,
];
const INTERESTING_NUMBERS: [&str; 34] = [
    "nan",
    "+nan",
    "-nan",
    "inf",
    "+inf",
    "-inf",
    "1e308",
    "-1e308",
    "1e309",
    "1.7976931348623157e308",
    "5e-324",
    "1e-320",
    "-0",
    "-0.0",
    "0",
    "0.0",
    "1",
    "-1",
    "2",
    "9223372036854775807",
    "-9223372036854775808",
    "9223372036854775808",
    "18446744073709551616",
    "99999999999999999999999",
    "4294967296",
    "2147483648",
    "65536",
    "65535",
    "10000000",
    "9999999",
    "0x7fffffff",
    "1_000_000",
    "1e5",
    "0.000001",
];
const NON_UTF8: [&[u8]; 7] = [
    &[0xff],
    &[0xc3],
    &[0x80],
    &[0xed, 0xa0, 0x80],
    &[0xf4, 0x90, 0x80, 0x80],
    &[0xc0, 0x80],
    &[0xfe, 0xfe, 0xff],
];
const ODD_CHARS: [&str; 14] = [
    "é", "😀", "\u{feff}", "\0", "\r", "\r\n", "\t", "\u{202e}", "İ", "ß", "ﬁ", "\u{0301}",
    "\u{1}", "\u{7f}",
];
const STRUCTURAL: &[u8] = b"\"'[]{}=,.<>/#\n &;:!?-_";
const ODD_STRINGS: [&str; 16] = [
    "",
    " ",
    "auto",
    "file.toml",
    "../../x.toml",
    "/dev/zero",
    "a.c3d",
    "plug_in_gait_lower_body",
    "cluster_lower_body",
    "monte_carlo",
    "systematic",
    "pelvis",
    "calcn_l",
    "file:0000000000000000000000000000000000000000000000000000000000000000",
    "&amp;&lt;&#0;&#x110000;",
    "\\u0000\\uD800",
];

/// A deterministic mutator: all randomness from one ChaCha8 stream.
pub struct Mutator {
    rng: ChaCha8Rng,
    max_len: usize,
}

impl Mutator {
    pub fn new(seed: u64, max_len: usize) -> Self {
        Mutator {
            rng: ChaCha8Rng::seed_from_u64(seed),
            max_len,
        }
    }

    fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            self.rng.gen_range(0..n)
        }
    }

    fn chance(&mut self, p: f64) -> bool {
        self.rng.gen_bool(p)
    }

    fn pick<'a, T>(&mut self, xs: &'a [T]) -> &'a T {
        &xs[self.below(xs.len())]
    }

    /// A length that is usually small, sometimes large.
    fn len_up_to(&mut self, max: usize) -> usize {
        let cap = match self.below(10) {
            0..=5 => 8,
            6..=7 => 64,
            8 => 1024,
            _ => max,
        }
        .min(max)
        .max(1);
        1 + self.below(cap)
    }

    /// Applies 1 … 8 stacked mutations (fewer more often).
    pub fn mutate(&mut self, buf: &mut Vec<u8>, corpus: &[Vec<u8>], format: Format) {
        let n = 1 + (self.rng.gen::<u32>().trailing_zeros() as usize).min(7);
        for _ in 0..n {
            match format {
                Format::C3d => {
                    if self.chance(0.7) {
                        self.mutate_c3d(buf)
                    } else {
                        self.mutate_bytes(buf, corpus)
                    }
                }
                Format::Toml | Format::Xml => {
                    if self.chance(0.75) {
                        self.mutate_text(buf, corpus, format)
                    } else {
                        self.mutate_bytes(buf, corpus)
                    }
                }
            }
            buf.truncate(self.max_len);
        }
    }

    // --- byte level ---

    fn offset(&mut self, len: usize) -> usize {
        self.below(len)
    }

    fn write_at(buf: &mut [u8], at: usize, bytes: &[u8]) {
        for (k, b) in bytes.iter().enumerate() {
            if let Some(x) = buf.get_mut(at + k) {
                *x = *b;
            }
        }
    }

    fn u16_bytes(&mut self, v: u16) -> [u8; 2] {
        if self.chance(0.5) {
            v.to_le_bytes()
        } else {
            v.to_be_bytes()
        }
    }

    fn f32_bytes(&mut self, v: f32, processor: Option<Processor>) -> [u8; 4] {
        let le = v.to_le_bytes();
        match processor {
            Some(Processor::Intel) => le,
            Some(Processor::Mips) => v.to_be_bytes(),
            // VAX F-float: ×4, then 16-bit words swapped.
            Some(Processor::Dec) => {
                let b = (v * 4.0).to_le_bytes();
                [b[2], b[3], b[0], b[1]]
            }
            None => match self.below(3) {
                0 => le,
                1 => v.to_be_bytes(),
                _ => {
                    let b = (v * 4.0).to_le_bytes();
                    [b[2], b[3], b[0], b[1]]
                }
            },
        }
    }

    /// Overwrites a word at `at` with an interesting u16 / u32 / f32.
    fn overwrite_word(&mut self, buf: &mut [u8], at: usize, processor: Option<Processor>) {
        match self.below(3) {
            0 => {
                let v = *self.pick(&INTERESTING_U16);
                let b = self.u16_bytes(v);
                Self::write_at(buf, at, &b);
            }
            1 => {
                let v = *self.pick(&INTERESTING_U32);
                let b = if self.chance(0.5) {
                    v.to_le_bytes()
                } else {
                    v.to_be_bytes()
                };
                Self::write_at(buf, at, &b);
            }
            _ => {
                let v = *self.pick(&INTERESTING_F32);
                let b = self.f32_bytes(v, processor);
                Self::write_at(buf, at, &b);
            }
        }
    }

    pub fn mutate_bytes(&mut self, buf: &mut Vec<u8>, corpus: &[Vec<u8>]) {
        let len = buf.len();
        match self.below(12) {
            0 if len > 0 => {
                let at = self.offset(len);
                buf[at] ^= 1 << self.below(8);
            }
            1 if len > 0 => {
                let at = self.offset(len);
                buf[at] = *self.pick(&INTERESTING_U8);
            }
            2 if len > 0 => {
                let at = self.offset(len);
                buf[at] = self.rng.gen();
            }
            3 if len > 0 => {
                let at = self.offset(len);
                let d = 1 + self.below(35) as u8;
                buf[at] = if self.chance(0.5) {
                    buf[at].wrapping_add(d)
                } else {
                    buf[at].wrapping_sub(d)
                };
            }
            4 => {
                let at = self.below(len + 1);
                let n = self.len_up_to(4096);
                let bytes: Vec<u8> = if self.chance(0.5) {
                    vec![*self.pick(&INTERESTING_U8); n]
                } else {
                    (0..n).map(|_| self.rng.gen()).collect()
                };
                buf.splice(at..at, bytes);
            }
            5 if len > 0 => {
                let at = self.offset(len);
                let n = self.len_up_to(len - at);
                buf.drain(at..at + n);
            }
            6 if len > 0 => {
                let at = self.offset(len);
                let n = self.len_up_to(len - at);
                let copy = buf[at..at + n].to_vec();
                let to = self.below(len + 1);
                buf.splice(to..to, copy);
            }
            7 if !corpus.is_empty() => {
                // splice a range of another corpus file (insert or overwrite)
                let other = &corpus[self.below(corpus.len())];
                if !other.is_empty() {
                    let from = self.offset(other.len());
                    let n = self.len_up_to(other.len() - from);
                    let piece = other[from..from + n].to_vec();
                    let at = self.below(len + 1);
                    if self.chance(0.5) {
                        buf.splice(at..at, piece);
                    } else {
                        let end = (at + n).min(len);
                        buf.splice(at..end, piece);
                    }
                }
            }
            8 if !corpus.is_empty() => {
                // crossover: this file's head, another's tail
                let other = &corpus[self.below(corpus.len())];
                let cut = self.below(len + 1);
                let from = self.below(other.len() + 1);
                buf.truncate(cut);
                buf.extend_from_slice(&other[from..]);
            }
            9 => {
                let to = self.below(len + 1);
                buf.truncate(to);
            }
            10 if len > 0 => {
                let at = self.offset(len);
                self.overwrite_word(buf, at, None);
            }
            _ if len > 0 => {
                // swap two ranges' bytes
                let a = self.offset(len);
                let b = self.offset(len);
                buf.swap(a, b);
            }
            _ => buf.push(self.rng.gen()),
        }
    }

    // --- C3D structure ---

    pub fn mutate_c3d(&mut self, buf: &mut Vec<u8>) {
        let records = c3d_records(buf);
        let processor = c3d_processor(buf);
        let len = buf.len();
        if len == 0 {
            buf.push(self.rng.gen());
            return;
        }
        match self.below(10) {
            // header words (the ones the reader uses are 1…12: counts, frames, scale,
            // data start, samples per frame, rate)
            0 | 1 => {
                let word = if self.chance(0.8) {
                    self.below(12)
                } else {
                    self.below(256)
                };
                let at = 2 * word;
                if self.chance(0.6) {
                    let v = *self.pick(&INTERESTING_U16);
                    let b = match processor {
                        Some(Processor::Mips) => v.to_be_bytes(),
                        Some(_) => v.to_le_bytes(),
                        None => self.u16_bytes(v),
                    };
                    Self::write_at(buf, at, &b);
                } else {
                    self.overwrite_word(buf, at, processor);
                }
            }
            // the parameter section's first bytes (block count, processor) or the
            // header's first byte (parameter block)
            2 => {
                let start = (buf[0] as usize).saturating_sub(1) * 512;
                let at = match self.below(3) {
                    0 => 0,
                    1 => start + 2,
                    _ => start + 3,
                };
                let v = *self.pick(&INTERESTING_U8);
                Self::write_at(buf, at, &[v]);
            }
            // a parameter record's structure: type, dimensions, next offset, name
            3 | 4 if !records.is_empty() => {
                let r = *self.pick(&records);
                match self.below(6) {
                    0 => {
                        if let Some(t) = r.type_at {
                            let v = *self.pick(&[0xffu8, 1, 2, 4, 0, 3, 8, 0x80, 0x7f]);
                            Self::write_at(buf, t, &[v]);
                        }
                    }
                    1 => {
                        if let Some(t) = r.type_at {
                            let v = *self.pick(&[0u8, 1, 2, 3, 7, 255]);
                            Self::write_at(buf, t + 1, &[v]);
                        }
                    }
                    2 => {
                        if let (Some(t), true) = (r.type_at, r.ndims > 0) {
                            let d = self.below(r.ndims);
                            let v = *self.pick(&[0u8, 1, 2, 255, 0x80]);
                            Self::write_at(buf, t + 2 + d, &[v]);
                        }
                    }
                    3 => {
                        let v = *self.pick(&[0u16, 1, 2, 3, 0x7fff, 0x8000, 0xffff, 4, 512]);
                        let b = self.u16_bytes(v);
                        Self::write_at(buf, r.next_at, &b);
                    }
                    4 => {
                        // name length byte, group id byte
                        let at = r.at + self.below(2);
                        let v = *self.pick(&[0u8, 1, 0x7f, 0x80, 0xff, 0xfe, 2, 0x81]);
                        Self::write_at(buf, at, &[v]);
                    }
                    _ => {
                        // a name byte
                        if r.name_len > 0 {
                            let at = r.at + 2 + self.below(r.name_len);
                            let v = *self.pick(&[b'A', b'1', b' ', 0, 0xc3, 0xff, b'_']);
                            Self::write_at(buf, at, &[v]);
                        }
                    }
                }
            }
            // a parameter's data: typed interesting values
            5..=7 if !records.is_empty() => {
                let r = *self.pick(&records);
                if let Some(data) = r.data {
                    if data.len > 0 {
                        let k = self.below(data.len.div_ceil(data.elem));
                        let at = data.at + k * data.elem;
                        match data.elem {
                            2 => {
                                let v = *self.pick(&INTERESTING_U16);
                                let b = match processor {
                                    Some(Processor::Mips) => v.to_be_bytes(),
                                    _ => v.to_le_bytes(),
                                };
                                Self::write_at(buf, at, &b);
                            }
                            4 => {
                                let v = *self.pick(&INTERESTING_F32);
                                let b = self.f32_bytes(v, processor);
                                Self::write_at(buf, at, &b);
                            }
                            _ => {
                                let v = if self.chance(0.5) {
                                    *self.pick(&INTERESTING_U8)
                                } else {
                                    *self.pick(b" AZ09_:\0\xff\xc3")
                                };
                                Self::write_at(buf, at, &[v]);
                            }
                        }
                    }
                }
            }
            // the data section: grow (so larger declared counts fit) or cut
            8 => {
                if self.chance(0.5) {
                    let n = 512 * (1 + self.below(64));
                    let fill = if self.chance(0.5) { 0 } else { self.rng.gen() };
                    buf.resize(len + n, fill);
                } else {
                    let cut = 512 * self.below(len / 512 + 1);
                    buf.truncate(cut.max(512).min(len));
                }
            }
            _ => {
                // anywhere in the header or parameter section
                let start = (buf[0] as usize).saturating_sub(1) * 512;
                let end = (start + 512 * (buf.get(start + 2).copied().unwrap_or(1) as usize))
                    .min(len)
                    .max(1);
                let at = self.below(end);
                if self.chance(0.5) {
                    Self::write_at(buf, at, &[*self.pick(&INTERESTING_U8)]);
                } else {
                    self.overwrite_word(buf, at, processor);
                }
            }
        }
    }

    // --- text ---

    pub fn mutate_text(&mut self, buf: &mut Vec<u8>, corpus: &[Vec<u8>], format: Format) {
        let xml = format == Format::Xml;
        match self.below(17) {
            0 => self.line_op(buf, corpus),
            1 | 2 => self.replace_number(buf),
            3 => self.replace_string(buf, corpus, xml),
            4 => {
                // drop a structural character
                let at: Vec<usize> = buf
                    .iter()
                    .enumerate()
                    .filter(|(_, b)| STRUCTURAL.contains(b))
                    .map(|(i, _)| i)
                    .collect();
                if !at.is_empty() {
                    let i = *self.pick(&at);
                    buf.remove(i);
                }
            }
            5 => {
                let c = *self.pick(STRUCTURAL);
                let at = self.below(buf.len() + 1);
                buf.insert(at, c);
            }
            6 => self.duplicate_key(buf, xml),
            7 => self.unknown_key(buf, xml),
            8 => self.deep_nesting(buf, xml),
            9 => {
                // a long string: a slice of the input repeated
                if !buf.is_empty() {
                    let at = self.offset(buf.len());
                    let n = self.len_up_to(buf.len() - at).min(64);
                    let piece = buf[at..at + n].to_vec();
                    let times = *self.pick(&[2usize, 10, 100, 1000, 10_000]);
                    let room = self.max_len.saturating_sub(buf.len()) / n.max(1);
                    let rep = piece.repeat(times.min(room).max(1));
                    buf.splice(at..at, rep);
                }
            }
            10 => {
                let b = *self.pick(&NON_UTF8);
                let at = self.below(buf.len() + 1);
                buf.splice(at..at, b.iter().copied());
            }
            11 => {
                let s = *self.pick(&ODD_CHARS);
                let at = self.below(buf.len() + 1);
                buf.splice(at..at, s.bytes());
            }
            12 | 13 => self.token_splice(buf, corpus),
            14 => self.swap_tokens(buf),
            15 if !xml => {
                // table header tweaks: [x] <-> [[x]], or a bare [x] / [[x]] line
                let lines = line_ranges(buf);
                let heads: Vec<(usize, usize)> = lines
                    .iter()
                    .copied()
                    .filter(|&(a, b)| buf[a..b].first() == Some(&b'['))
                    .collect();
                if !heads.is_empty() && self.chance(0.7) {
                    let (a, b) = *self.pick(&heads);
                    let line = buf[a..b].to_vec();
                    let new = if line.starts_with(b"[[") {
                        line[1..line.len().saturating_sub(1).max(1)].to_vec()
                    } else {
                        let mut v = b"[".to_vec();
                        v.extend_from_slice(&line);
                        v.push(b']');
                        v
                    };
                    buf.splice(a..b, new);
                } else {
                    let name = *self.pick(&[
                        "[pipeline]",
                        "[[grid.axis]]",
                        "[monte_carlo]",
                        "[monte_carlo.params.x]",
                        "[markers]",
                        "[landmarks]",
                        "[subject]",
                        "[grid]",
                        "[monte_carlo.stop_when]",
                    ]);
                    let at = self.line_start(buf);
                    let mut v = name.as_bytes().to_vec();
                    v.push(b'\n');
                    buf.splice(at..at, v);
                }
            }
            _ if xml => self.xml_special(buf),
            _ => {
                // swap true/false and kinds of values
                let words: [&[u8]; 6] = [b"true", b"false", b"[]", b"{}", b"\"\"", b"0"];
                let from = *self.pick(&words);
                let to = *self.pick(&words);
                if let Some(i) = find_all(buf, from).first().copied() {
                    buf.splice(i..i + from.len(), to.iter().copied());
                }
            }
        }
    }

    fn line_start(&mut self, buf: &[u8]) -> usize {
        let lines = line_ranges(buf);
        if lines.is_empty() {
            0
        } else {
            self.pick(&lines).0
        }
    }

    fn line_op(&mut self, buf: &mut Vec<u8>, corpus: &[Vec<u8>]) {
        let mut lines: Vec<Vec<u8>> = buf.split(|&b| b == b'\n').map(<[u8]>::to_vec).collect();
        let n = lines.len();
        match self.below(5) {
            0 if n > 1 => {
                let (a, b) = (self.below(n), self.below(n));
                lines.swap(a, b);
            }
            1 if n > 0 => {
                lines.remove(self.below(n));
            }
            2 if n > 0 => {
                let i = self.below(n);
                let l = lines[i].clone();
                lines.insert(self.below(n + 1), l);
            }
            3 if n > 1 => {
                let i = self.below(n);
                let l = lines.remove(i);
                lines.insert(self.below(n), l);
            }
            _ if !corpus.is_empty() => {
                let other = &corpus[self.below(corpus.len())];
                let others: Vec<&[u8]> = other.split(|&b| b == b'\n').collect();
                let l = self.pick(&others).to_vec();
                lines.insert(self.below(n + 1), l);
            }
            _ => {}
        }
        *buf = lines.join(&b'\n');
    }

    fn replace_number(&mut self, buf: &mut Vec<u8>) {
        let nums = number_ranges(buf);
        if nums.is_empty() {
            return;
        }
        let (a, b) = *self.pick(&nums);
        let with: Vec<u8> = if self.chance(0.85) {
            self.pick(&INTERESTING_NUMBERS).as_bytes().to_vec()
        } else {
            // a random magnitude / sign change
            let v: f64 = self.rng.gen_range(-1.0..1.0) * 10f64.powi(self.below(40) as i32 - 10);
            format!("{v}").into_bytes()
        };
        buf.splice(a..b, with);
    }

    fn replace_string(&mut self, buf: &mut Vec<u8>, corpus: &[Vec<u8>], xml: bool) {
        let quotes = string_ranges(buf, xml);
        if quotes.is_empty() {
            return;
        }
        let (a, b) = *self.pick(&quotes);
        let with: Vec<u8> = match self.below(5) {
            0 => {
                let n = *self.pick(&[64usize, 1000, 10_000, 100_000]);
                vec![b'A'; n.min(self.max_len.saturating_sub(buf.len()))]
            }
            1 => self.pick(&ODD_STRINGS).as_bytes().to_vec(),
            2 => self.pick(&ODD_CHARS).as_bytes().to_vec(),
            _ => {
                // another string of the corpus (a valid value in another field)
                let other = &corpus[self.below(corpus.len())];
                let theirs = string_ranges(other, xml);
                if theirs.is_empty() {
                    Vec::new()
                } else {
                    let (c, d) = *self.pick(&theirs);
                    other[c..d].to_vec()
                }
            }
        };
        buf.splice(a..b, with);
    }

    fn duplicate_key(&mut self, buf: &mut Vec<u8>, xml: bool) {
        if xml {
            // duplicate an attribute inside its tag
            let attrs = xml_attr_ranges(buf);
            if attrs.is_empty() {
                return;
            }
            let (a, b) = *self.pick(&attrs);
            let copy = buf[a..b].to_vec();
            buf.splice(b..b, copy);
        } else {
            let lines: Vec<(usize, usize)> = line_ranges(buf)
                .into_iter()
                .filter(|&(a, b)| buf[a..b].contains(&b'='))
                .collect();
            if lines.is_empty() {
                return;
            }
            let (a, b) = *self.pick(&lines);
            let mut copy = buf[a..b].to_vec();
            copy.push(b'\n');
            let at = if self.chance(0.7) {
                (b + 1).min(buf.len())
            } else {
                a
            };
            buf.splice(at..at, copy);
        }
    }

    fn unknown_key(&mut self, buf: &mut Vec<u8>, xml: bool) {
        if xml {
            let tags = find_all(buf, b"<");
            if tags.is_empty() {
                return;
            }
            let at = *self.pick(&tags);
            let end = buf[at..]
                .iter()
                .position(|&c| c == b' ' || c == b'>' || c == b'/')
                .map(|k| at + k)
                .unwrap_or(buf.len());
            let what: &[u8] = match self.below(4) {
                0 => b" fuzz=\"1\"",
                1 => b" name=\"\"",
                2 => b" class=\"myoleg_wrap\"",
                _ => b" quat=\"0 0 0 0\"",
            };
            buf.splice(end..end, what.iter().copied());
        } else {
            let what = *self.pick(&[
                "fuzz_unknown = 1\n",
                "fuzz_unknown = \"x\"\n",
                "[fuzz_unknown]\n",
                "fuzz.unknown = true\n",
                "name = \"dup\"\n",
                "weight = -1\n",
                "values = []\n",
                "n = 0\n",
            ]);
            let at = self.line_start(buf);
            buf.splice(at..at, what.bytes());
        }
    }

    fn deep_nesting(&mut self, buf: &mut Vec<u8>, xml: bool) {
        let d = *self.pick(&[10usize, 100, 1000, 5000, 20_000]);
        let mut v = Vec::new();
        if xml {
            let tag = *self.pick(&["body name=\"b\"", "a", "spatial", "general"]);
            let close = tag.split(' ').next().unwrap_or("a");
            for _ in 0..d {
                v.extend_from_slice(format!("<{tag}>").as_bytes());
            }
            if self.chance(0.7) {
                for _ in 0..d {
                    v.extend_from_slice(format!("</{close}>").as_bytes());
                }
            }
            // inside the root element if there is one
            let at = find_all(buf, b">")
                .get(1)
                .map(|&i| i + 1)
                .unwrap_or(buf.len());
            let at = if self.chance(0.6) {
                at
            } else {
                self.below(buf.len() + 1)
            };
            buf.splice(at..at, v);
        } else {
            match self.below(3) {
                0 => {
                    v.extend_from_slice(b"deep = ");
                    v.extend(std::iter::repeat_n(b'[', d));
                    v.push(b'1');
                    v.extend(std::iter::repeat_n(b']', d));
                }
                1 => {
                    v.extend_from_slice(b"deep = ");
                    for _ in 0..d {
                        v.extend_from_slice(b"{a=");
                    }
                    v.push(b'1');
                    v.extend(std::iter::repeat_n(b'}', d));
                }
                _ => {
                    v.push(b'[');
                    for k in 0..d {
                        if k > 0 {
                            v.push(b'.');
                        }
                        v.push(b'a');
                    }
                    v.push(b']');
                }
            }
            v.push(b'\n');
            let at = self.line_start(buf);
            buf.splice(at..at, v);
        }
    }

    fn token_splice(&mut self, buf: &mut Vec<u8>, corpus: &[Vec<u8>]) {
        let mine = word_ranges(buf);
        if mine.is_empty() || corpus.is_empty() {
            return;
        }
        let other = &corpus[self.below(corpus.len())];
        let theirs = word_ranges(other);
        if theirs.is_empty() {
            return;
        }
        let (a, b) = *self.pick(&mine);
        let (c, d) = *self.pick(&theirs);
        let w = other[c..d].to_vec();
        buf.splice(a..b, w);
    }

    fn swap_tokens(&mut self, buf: &mut Vec<u8>) {
        let words = word_ranges(buf);
        if words.len() < 2 {
            return;
        }
        let mut i = self.below(words.len());
        let mut j = self.below(words.len());
        if i == j {
            return;
        }
        if i > j {
            std::mem::swap(&mut i, &mut j);
        }
        let (a, b) = words[i];
        let (c, d) = words[j];
        let wi = buf[a..b].to_vec();
        let wj = buf[c..d].to_vec();
        buf.splice(c..d, wi);
        buf.splice(a..b, wj);
    }

    fn xml_special(&mut self, buf: &mut Vec<u8>) {
        let what: Vec<u8> = match self.below(7) {
            0 => b"<!-- c -->".to_vec(),
            1 => b"<![CDATA[ <body> ]]>".to_vec(),
            2 => b"&amp;&#x41;&#65;&unknown;&#x0;".to_vec(),
            3 => b"<?pi x?>".to_vec(),
            4 => {
                // an entity expanding to a big text, referenced a few times
                let mut v = b"<!DOCTYPE m [<!ENTITY a \"".to_vec();
                v.extend(std::iter::repeat_n(b'a', 1000));
                v.extend_from_slice(b"\"><!ENTITY b \"&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;\"><!ENTITY c \"&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;\">]>");
                // prolog position: at the very start or after the XML declaration
                let at = find_all(buf, b"?>").first().map(|&i| i + 2).unwrap_or(0);
                buf.splice(at..at, v);
                let tags = find_all(buf, b">");
                if let Some(&t) = tags.last() {
                    buf.splice(t + 1..t + 1, b"&c;".iter().copied());
                }
                return;
            }
            5 => {
                // close tags swapped / removed
                let closes = find_all(buf, b"</");
                if let Some(&i) = closes.get(self.below(closes.len().max(1))) {
                    let end = buf[i..]
                        .iter()
                        .position(|&c| c == b'>')
                        .map(|k| i + k + 1)
                        .unwrap_or(buf.len());
                    buf.drain(i..end);
                }
                return;
            }
            _ => b" xmlns:x=\"u\" x:a=\"1\"".to_vec(),
        };
        let at = self.below(buf.len() + 1);
        buf.splice(at..at, what);
    }
}

fn find_all(hay: &[u8], needle: &[u8]) -> Vec<usize> {
    if needle.is_empty() || hay.len() < needle.len() {
        return Vec::new();
    }
    (0..=hay.len() - needle.len())
        .filter(|&i| &hay[i..i + needle.len()] == needle)
        .collect()
}

/// `(start, end)` of each line, without its newline.
fn line_ranges(buf: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut a = 0;
    for (i, &c) in buf.iter().enumerate() {
        if c == b'\n' {
            out.push((a, i));
            a = i + 1;
        }
    }
    out.push((a, buf.len()));
    out
}

/// Numeric tokens: an optional sign, digits, `.`, exponent, `_` (not inside a word).
fn number_ranges(buf: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < buf.len() {
        let c = buf[i];
        let prev_word = i > 0 && (buf[i - 1].is_ascii_alphanumeric() || buf[i - 1] == b'_');
        let starts = c.is_ascii_digit()
            || ((c == b'-' || c == b'+' || c == b'.')
                && buf.get(i + 1).is_some_and(u8::is_ascii_digit));
        if starts && !prev_word {
            let a = i;
            i += 1;
            while i < buf.len()
                && (buf[i].is_ascii_digit()
                    || b"._eE".contains(&buf[i])
                    || ((buf[i] == b'-' || buf[i] == b'+') && b"eE".contains(&buf[i - 1])))
            {
                i += 1;
            }
            out.push((a, i));
        } else {
            i += 1;
        }
    }
    out
}

/// The contents of `"…"` strings (and `'…'` in XML), on one line.
fn string_ranges(buf: &[u8], xml: bool) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut open: Option<(usize, u8)> = None;
    for (i, &c) in buf.iter().enumerate() {
        match open {
            None if c == b'"' || (xml && c == b'\'') => open = Some((i + 1, c)),
            Some((a, q)) if c == q => {
                out.push((a, i));
                open = None;
            }
            Some(_) if c == b'\n' => open = None,
            _ => {}
        }
    }
    out
}

/// XML attributes ` name="value"` (with the leading space).
fn xml_attr_ranges(buf: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    for eq in find_all(buf, b"=\"") {
        let mut a = eq;
        while a > 0 && (buf[a - 1].is_ascii_alphanumeric() || b"_:-".contains(&buf[a - 1])) {
            a -= 1;
        }
        if a == 0 || buf[a - 1] != b' ' {
            continue;
        }
        if let Some(k) = buf[eq + 2..].iter().position(|&c| c == b'"') {
            out.push((a - 1, eq + 2 + k + 1));
        }
    }
    out
}

/// Identifier-like words.
fn word_ranges(buf: &[u8]) -> Vec<(usize, usize)> {
    let mut out = Vec::new();
    let mut i = 0;
    while i < buf.len() {
        if buf[i].is_ascii_alphabetic() || buf[i] == b'_' {
            let a = i;
            while i < buf.len() && (buf[i].is_ascii_alphanumeric() || buf[i] == b'_') {
                i += 1;
            }
            out.push((a, i));
        } else {
            i += 1;
        }
    }
    out
}

// ---------------------------------------------------------------------------------
// A light C3D parameter-chain walker (where the mutator aims), never trusting the file
// ---------------------------------------------------------------------------------

#[derive(Debug, Clone, Copy)]
struct DataRange {
    at: usize,
    len: usize,
    elem: usize,
}

#[derive(Debug, Clone, Copy)]
struct RecordAt {
    /// The name-length byte.
    at: usize,
    name_len: usize,
    /// The next-record offset field.
    next_at: usize,
    /// A parameter's type byte (then ndims, dims).
    type_at: Option<usize>,
    ndims: usize,
    data: Option<DataRange>,
}

fn c3d_processor(buf: &[u8]) -> Option<Processor> {
    let start = (*buf.first()? as usize).checked_sub(1)? * 512;
    match buf.get(start + 3)? {
        84 => Some(Processor::Intel),
        85 => Some(Processor::Dec),
        86 => Some(Processor::Mips),
        _ => None,
    }
}

fn c3d_records(buf: &[u8]) -> Vec<RecordAt> {
    let mut out = Vec::new();
    let Some(start) = buf
        .first()
        .and_then(|&b| (b as usize).checked_sub(1))
        .map(|b| b * 512)
    else {
        return out;
    };
    let big = c3d_processor(buf) == Some(Processor::Mips);
    let mut p = start + 4;
    for _ in 0..2000 {
        let (Some(&nl), Some(&id)) = (buf.get(p), buf.get(p + 1)) else {
            break;
        };
        let name_len = (nl as i8).unsigned_abs() as usize;
        if name_len == 0 || id == 0 {
            break;
        }
        let next_at = p + 2 + name_len;
        let Some(nb) = buf.get(next_at..next_at + 2) else {
            break;
        };
        let next = if big {
            u16::from_be_bytes([nb[0], nb[1]])
        } else {
            u16::from_le_bytes([nb[0], nb[1]])
        } as usize;
        let mut rec = RecordAt {
            at: p,
            name_len,
            next_at,
            type_at: None,
            ndims: 0,
            data: None,
        };
        if (id as i8) > 0 {
            let t = next_at + 2;
            if let (Some(&ty), Some(&nd)) = (buf.get(t), buf.get(t + 1)) {
                rec.type_at = Some(t);
                rec.ndims = nd as usize;
                let elem = match ty as i8 {
                    2 => 2,
                    4 => 4,
                    _ => 1,
                };
                if let Some(dims) = buf.get(t + 2..t + 2 + nd as usize) {
                    let count = dims
                        .iter()
                        .try_fold(1usize, |a, &d| a.checked_mul(d as usize))
                        .unwrap_or(0);
                    let at = t + 2 + nd as usize;
                    let len = (count * elem).min(buf.len().saturating_sub(at));
                    rec.data = Some(DataRange { at, len, elem });
                }
            }
        }
        out.push(rec);
        if next == 0 {
            break;
        }
        p = next_at + next;
    }
    out
}

// ---------------------------------------------------------------------------------
// Seeds
// ---------------------------------------------------------------------------------

/// The workspace root (the study crate's parent).
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("workspace root")
        .to_path_buf()
}

fn files_with(dir: &Path, ext: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|r| {
            r.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|e| e == ext))
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

/// A C3D cut to `frames` frames: the data section shortened, the header's last frame
/// patched (a `POINT:FRAMES` that no longer fits is the reader's tolerated case), the
/// file padded to whole 512-byte blocks. `None` if the file's layout does not read.
pub fn cut_c3d(bytes: &[u8], frames: usize) -> Option<Vec<u8>> {
    let params = ParamTable::parse(bytes).ok()?;
    let layout = DataLayout::new(bytes, &params).ok()?;
    let k = frames.min(layout.frames).max(1);
    let end = layout.data_offset + k * layout.bytes_per_frame();
    let mut out = bytes.get(..end)?.to_vec();
    out.resize(end.div_ceil(512) * 512, 0);
    let last = (layout.first_frame + k - 1) as u16;
    let b = match layout.processor {
        Processor::Mips => last.to_be_bytes(),
        _ => last.to_le_bytes(),
    };
    out[8] = b[0];
    out[9] = b[1];
    Some(out)
}

/// Every C3D in the repository (the bundled walk and the c3d.org samples; not
/// `data/external`, which is fetched on some machines only: the corpus, hence every
/// input, is the same everywhere), each cut to 3 and to 24 frames.
pub fn c3d_seeds() -> Vec<Vec<u8>> {
    let r = root().join("data");
    let mut paths = files_with(&r.join("gait"), "c3d");
    paths.extend(files_with(&r.join("c3d_samples"), "c3d"));
    let mut out = Vec::new();
    for p in paths {
        let bytes = std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        for frames in [3, 24] {
            if let Some(c) = cut_c3d(&bytes, frames) {
                if !out.contains(&c) {
                    out.push(c);
                }
            }
        }
    }
    assert!(!out.is_empty(), "no C3D seeds under {}", r.display());
    out
}

/// `studies/*.toml` and each kind's example spec.
pub fn study_seeds() -> Vec<Vec<u8>> {
    let mut out: Vec<Vec<u8>> = files_with(&root().join("studies"), "toml")
        .into_iter()
        .map(|p| std::fs::read(&p).expect("study file"))
        .collect();
    for k in i2s_study::kinds::REGISTRY {
        out.push(k.example_toml().as_bytes().to_vec());
    }
    out
}

/// The built-in marker sets.
pub fn marker_set_seeds() -> Vec<Vec<u8>> {
    files_with(&root().join("data/markersets"), "toml")
        .into_iter()
        .map(|p| std::fs::read(&p).expect("marker set"))
        .collect()
}

/// The five MyoLeg files, in [`MJCF_FILES`] order.
pub const MJCF_FILES: [&str; 5] = [
    "myolegs_chain.xml",
    "myolegs_tendon.xml",
    "myolegs_muscle.xml",
    "myolegs_assets.xml",
    "myolegs.xml",
];

pub fn mjcf_seeds() -> Vec<Vec<u8>> {
    let dir = root().join("data/models/myoleg");
    MJCF_FILES
        .iter()
        .map(|f| std::fs::read(dir.join(f)).expect("MyoLeg file"))
        .collect()
}

// ---------------------------------------------------------------------------------
// Targets
// ---------------------------------------------------------------------------------

/// One generated input: which corpus file it was made from, and its bytes.
pub struct Input {
    pub base: usize,
    pub bytes: Vec<u8>,
}

/// What a target needs besides the input (built once).
pub struct Shared {
    /// The MyoLeg files as text (the MJCF target mutates one of them).
    mjcf: Vec<String>,
    /// A marker-set file's text, supplied when a study names one.
    marker_set_text: Vec<u8>,
    /// A small trial (the bundled walk cut to 24 frames) for `missing_in`.
    small_trial: Trial,
}

/// The source name the targets give their inputs; errors should name it.
pub const C3D_NAME: &str = "fuzz_input.c3d";
pub const STUDY_NAME: &str = "fuzz_study.toml";
pub const MARKER_SET_NAME: &str = "fuzz_marker_set.toml";

pub struct Target {
    pub name: &'static str,
    pub format: Format,
    pub corpus: Vec<Vec<u8>>,
    pub max_len: usize,
    /// Runs one input; `Err` is a refused input (expected), a panic is a finding.
    pub run: fn(&Shared, &Input) -> Result<(), String>,
    /// What an error message should contain (the file name), if anything.
    pub names: Option<&'static str>,
}

fn run_c3d(shared: &Shared, input: &Input) -> Result<(), String> {
    let _ = shared;
    let opts = PipelineSettings::default().trial_options();
    let trial = Trial::from_c3d_bytes(&input.bytes, C3D_NAME, &opts).map_err(|e| e.to_string())?;
    // what `check_trials` and a job do next with a trial: choose / check the set
    for name in i2s_biomech::trial::markerset::BUILTIN {
        let set = MarkerSet::builtin(name).map_err(|e| e.to_string())?;
        let _ = set.missing_in(&trial);
    }
    let _ = MarkerSet::auto(&trial);
    Ok(())
}

fn run_study(shared: &Shared, input: &Input) -> Result<(), String> {
    let text = String::from_utf8_lossy(&input.bytes);
    // as `read_study_file`: parse, then read every input it names
    let parsed = spec::parse_spec(&text, STUDY_NAME).map_err(|e| e.to_string())?;
    let mut contents = BTreeMap::new();
    for p in &parsed.trials {
        contents.insert(p.display().to_string(), b"not read by prepare".to_vec());
    }
    for p in &parsed.model_files {
        contents.insert(p.display().to_string(), b"<mujoco/>".to_vec());
    }
    if let Ok(MarkerSetChoice::File(p)) = parsed.pipeline.marker_set_choice() {
        contents.insert(
            Path::new(p).display().to_string(),
            shared.marker_set_text.clone(),
        );
    }
    let prepared = spec::prepare(&text, STUDY_NAME, &contents).map_err(|e| e.to_string())?;
    if prepared.job_count <= 20_000 {
        let jobs = spec::enumerate(&prepared.spec);
        assert_eq!(
            jobs.len() as u64,
            prepared.job_count,
            "harness invariant: enumerate gives job_count jobs"
        );
    }
    Ok(())
}

fn run_marker_set(shared: &Shared, input: &Input) -> Result<(), String> {
    let text = String::from_utf8_lossy(&input.bytes);
    let set = MarkerSet::from_file_text(&text, MARKER_SET_NAME).map_err(|e| e.to_string())?;
    for m in set.markers.keys() {
        let _ = set.ik_weight(m);
    }
    let _ = (set.required(), set.all_foot_markers());
    let _ = set.missing_in(&shared.small_trial);
    Ok(())
}

fn run_mjcf(shared: &Shared, input: &Input) -> Result<(), String> {
    let mutated = String::from_utf8_lossy(&input.bytes);
    let text = |i: usize| -> &str {
        if i == input.base {
            &mutated
        } else {
            &shared.mjcf[i]
        }
    };
    let model = Model::from_xml_strs(text(0), text(1), text(2), &[text(3), text(4)])
        .map_err(|e| e.to_string())?;
    MuscleSet::from_xml(
        &model,
        XmlSource {
            name: MJCF_FILES[1],
            text: text(1),
        },
        XmlSource {
            name: MJCF_FILES[2],
            text: text(2),
        },
    )
    .map_err(|e| e.to_string())?;
    Ok(())
}

pub const TARGET_NAMES: [&str; 4] = ["c3d", "study", "marker_set", "mjcf"];

/// The shared state and the four targets with their corpora.
pub fn targets() -> (Shared, Vec<Target>) {
    let c3d = c3d_seeds();
    let sets = marker_set_seeds();
    let mjcf = mjcf_seeds();
    let gait =
        std::fs::read(root().join("data/gait/overground_pig_fullbody.c3d")).expect("bundled walk");
    let small = cut_c3d(&gait, 24).expect("bundled walk cuts");
    let small_trial =
        Trial::from_c3d_bytes(&small, "small.c3d", &TrialOptions::default()).expect("small trial");
    let marker_set_text =
        std::fs::read(root().join("data/markersets/plug_in_gait_lower_body.toml"))
            .expect("marker set");
    let shared = Shared {
        mjcf: mjcf
            .iter()
            .map(|b| String::from_utf8(b.clone()).expect("MyoLeg is UTF-8"))
            .collect(),
        marker_set_text,
        small_trial,
    };
    let targets = vec![
        Target {
            name: "c3d",
            format: Format::C3d,
            corpus: c3d,
            max_len: 1 << 20,
            run: run_c3d,
            names: Some(C3D_NAME),
        },
        Target {
            name: "study",
            format: Format::Toml,
            corpus: study_seeds(),
            max_len: 1 << 20,
            run: run_study,
            names: Some(STUDY_NAME),
        },
        Target {
            name: "marker_set",
            format: Format::Toml,
            corpus: sets,
            max_len: 1 << 20,
            run: run_marker_set,
            names: Some(MARKER_SET_NAME),
        },
        Target {
            name: "mjcf",
            format: Format::Xml,
            corpus: mjcf,
            max_len: 1 << 20,
            run: run_mjcf,
            names: None,
        },
    ];
    (shared, targets)
}

// ---------------------------------------------------------------------------------
// Running
// ---------------------------------------------------------------------------------

#[derive(Debug, Clone)]
pub struct Config {
    pub seed: u64,
    pub count: u64,
    /// An input taking longer than this is a finding (`0`: never).
    pub slow_ms: u64,
    /// An input running longer than this ends the process (the watchdog).
    pub hang_s: u64,
    /// Bytes an input may have live beyond what was live before it.
    pub alloc_limit: usize,
    /// Print each finding as it happens.
    pub verbose: bool,
    /// Print each input's number before running it (to name the input of a crash that
    /// ends the process: a stack overflow).
    pub trace: bool,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            seed: 1,
            count: 100_000,
            slow_ms: 2_000,
            hang_s: 60,
            alloc_limit: 512 << 20,
            verbose: true,
            trace: false,
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
pub enum FindingKind {
    Panic(String),
    Slow(Duration),
    HugeAllocation(usize),
}

#[derive(Debug, Clone)]
pub struct Finding {
    pub target: &'static str,
    pub seed: u64,
    pub iteration: u64,
    pub input_len: usize,
    pub kind: FindingKind,
}

impl std::fmt::Display for Finding {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let what = match &self.kind {
            FindingKind::Panic(m) => format!("PANIC {m}"),
            FindingKind::Slow(d) => format!("SLOW {:.2} s", d.as_secs_f64()),
            FindingKind::HugeAllocation(b) => format!("HUGE ALLOCATION {} MiB", b >> 20),
        };
        write!(
            f,
            "{} seed {} iteration {} ({} bytes): {what}  [repro: cargo run --release -p i2s-study --example fuzz -- --seed {} --repro {}:{}]",
            self.target, self.seed, self.iteration, self.input_len, self.seed, self.target, self.iteration
        )
    }
}

#[derive(Debug, Clone, Default)]
pub struct Stats {
    pub target: &'static str,
    pub runs: u64,
    pub ok: u64,
    pub err: u64,
    /// Errors whose message does not name the input file.
    pub err_unnamed: u64,
    pub panics: u64,
    pub slow: u64,
    pub huge_alloc: u64,
    pub elapsed: Duration,
    /// The slowest input (iteration, time).
    pub slowest: (u64, Duration),
    /// The largest allocation peak of an input (iteration, bytes).
    pub peak_alloc: (u64, usize),
    pub findings: Vec<Finding>,
    /// A few error messages lacking the file name (to judge them).
    pub unnamed_examples: Vec<String>,
}

impl Stats {
    pub fn rate(&self) -> f64 {
        self.runs as f64 / self.elapsed.as_secs_f64().max(1e-9)
    }
}

fn target_index(name: &str) -> u64 {
    TARGET_NAMES.iter().position(|n| *n == name).unwrap_or(99) as u64
}

/// Input `iteration` of `target` under `seed` (the unmutated seeds first).
pub fn input_for(target: &Target, seed: u64, iteration: u64) -> Input {
    let n = target.corpus.len() as u64;
    if iteration < n {
        return Input {
            base: iteration as usize,
            bytes: target.corpus[iteration as usize].clone(),
        };
    }
    let s = splitmix64(seed ^ splitmix64(target_index(target.name) ^ splitmix64(iteration)));
    let mut m = Mutator::new(s, target.max_len);
    let base = m.below(target.corpus.len());
    let mut bytes = target.corpus[base].clone();
    m.mutate(&mut bytes, &target.corpus, target.format);
    Input { base, bytes }
}

/// Runs one input under `catch_unwind`; `Err(message)` if it panicked. Also returns the
/// result, its time and the bytes it had live at its peak beyond the start.
pub fn run_one(
    target: &Target,
    shared: &Shared,
    input: &Input,
) -> (Result<Result<(), String>, String>, Duration, usize) {
    install_hook();
    let base = LIVE.with(Cell::get);
    PEAK.with(|p| p.set(base));
    CAPTURING.with(|c| c.set(true));
    let t0 = Instant::now();
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| (target.run)(shared, input)));
    let dt = t0.elapsed();
    CAPTURING.with(|c| c.set(false));
    let peak = PEAK.with(Cell::get).saturating_sub(base);
    let r = r.map_err(|_| {
        CAUGHT
            .with(|c| c.borrow_mut().take())
            .unwrap_or_else(|| "(panic)".into())
    });
    (r, dt, peak)
}

/// Runs `cfg.count` inputs of `target`, with a watchdog for hangs.
pub fn run_target(target: &Target, shared: &Shared, cfg: &Config) -> Stats {
    let mut st = Stats {
        target: target.name,
        ..Default::default()
    };
    // watchdog: the input being run and since when (ms since `epoch`, 0 = none)
    let epoch = Instant::now();
    let started = Arc::new(AtomicU64::new(0));
    let current = Arc::new(AtomicU64::new(0));
    let done = Arc::new(AtomicBool::new(false));
    let dog = {
        let (started, current, done) = (started.clone(), current.clone(), done.clone());
        let (name, seed, hang) = (target.name, cfg.seed, cfg.hang_s.max(1));
        std::thread::spawn(move || {
            while !done.load(Ordering::Relaxed) {
                std::thread::sleep(Duration::from_millis(100));
                let s = started.load(Ordering::Relaxed);
                let now = epoch.elapsed().as_millis() as u64 + 1;
                if s != 0 && now.saturating_sub(s) > hang * 1000 {
                    eprintln!(
                        "FUZZ HANG: {name} seed {seed} iteration {} has run for more than {hang} s; \
                         repro: cargo run --release -p i2s-study --example fuzz -- --seed {seed} --repro {name}:{}",
                        current.load(Ordering::Relaxed),
                        current.load(Ordering::Relaxed)
                    );
                    std::process::exit(3);
                }
            }
        })
    };
    let t0 = Instant::now();
    for i in 0..cfg.count {
        let input = input_for(target, cfg.seed, i);
        if cfg.trace {
            eprintln!(
                "FUZZ TRACE: {} seed {} iteration {i}",
                target.name, cfg.seed
            );
        }
        current.store(i, Ordering::Relaxed);
        CURRENT.with(|c| c.set((target_index(target.name) << 48) | i));
        started.store(epoch.elapsed().as_millis() as u64 + 1, Ordering::Relaxed);
        let (r, dt, peak) = run_one(target, shared, &input);
        started.store(0, Ordering::Relaxed);
        st.runs += 1;
        let mut finding = |kind: FindingKind| {
            let f = Finding {
                target: target.name,
                seed: cfg.seed,
                iteration: i,
                input_len: input.bytes.len(),
                kind,
            };
            if cfg.verbose {
                eprintln!("FUZZ FINDING: {f}");
            }
            st.findings.push(f);
        };
        match r {
            Ok(Ok(())) => st.ok += 1,
            Ok(Err(msg)) => {
                st.err += 1;
                if let Some(name) = target.names {
                    if !msg.contains(name) {
                        st.err_unnamed += 1;
                        if st.unnamed_examples.len() < 5 {
                            st.unnamed_examples.push(msg.chars().take(200).collect());
                        }
                    }
                }
            }
            Err(msg) => {
                st.panics += 1;
                finding(FindingKind::Panic(msg));
            }
        }
        if cfg.slow_ms > 0 && dt > Duration::from_millis(cfg.slow_ms) {
            st.slow += 1;
            finding(FindingKind::Slow(dt));
        }
        if peak > cfg.alloc_limit {
            st.huge_alloc += 1;
            finding(FindingKind::HugeAllocation(peak));
        }
        if dt > st.slowest.1 {
            st.slowest = (i, dt);
        }
        if peak > st.peak_alloc.1 {
            st.peak_alloc = (i, peak);
        }
    }
    st.elapsed = t0.elapsed();
    CURRENT.with(|c| c.set(u64::MAX));
    done.store(true, Ordering::Relaxed);
    let _ = dog.join();
    st
}

/// One line of figures per target.
pub fn summary(st: &Stats) -> String {
    format!(
        "{:<10} inputs {:>7}  ok {:>7}  err {:>7} (unnamed {:>5})  panics {:>3}  slow {:>2}  huge-alloc {:>2}  elapsed {:>7.1} s  {:>8.0} inputs/s  slowest #{} {:.3} s  peak alloc #{} {:.1} MiB",
        st.target,
        st.runs,
        st.ok,
        st.err,
        st.err_unnamed,
        st.panics,
        st.slow,
        st.huge_alloc,
        st.elapsed.as_secs_f64(),
        st.rate(),
        st.slowest.0,
        st.slowest.1.as_secs_f64(),
        st.peak_alloc.0,
        st.peak_alloc.1 as f64 / (1 << 20) as f64,
    )
}
