//! Mutation fuzzing of every motion reader, on stable Rust and in CI: at least 20 000 mutants
//! of the C3D, ASF, AMC and BVH fixtures go through the public in-memory readers
//! ([`parse_c3d`] + [`C3dFile::into_motion`], [`parse_asf_amc`], [`parse_bvh`]), which must return
//! a motion or an error — never panic — and must not allocate more than the read budget
//! ([`read_budget`]: 64 bytes per input byte + 1 MiB for the frames) plus a fixed 8 MiB for
//! everything else (labels, warnings, line tables), measured by a counting allocator.
//!
//! Mutations: bit flips, random and boundary byte/word/float overwrites, insertions,
//! deletions, truncations, chunk duplication, and for the text formats token mutations
//! (a number replaced by a huge, negative, NaN, infinite, empty or malformed one; lines
//! duplicated, deleted or swapped; keywords replaced by other keywords of the format). Offsets
//! favour the structure (C3D header and parameters, BVH hierarchy, AMC preamble), and most
//! mutants start from a short copy of the fixture (C3D: the first frames with the header and
//! TRIAL range patched; AMC and BVH: the first frames) so the run stays fast; one in sixteen
//! mutates the whole file.
//!
//! Every mutant has its own seed. A failure names the file, the mutant index, its seed and the
//! mutations applied; `FUZZ_ONLY=<file>#<index>` runs just that mutant, `FUZZ_SEED=<n>` changes
//! the base seed and `FUZZ_SCALE=<n>` runs n times as many mutants.
//!
//! (This covers what tests/c3d_fuzz.rs's `truncated_and_corrupted_fixtures_never_panic` does —
//! truncations and header/parameter corruption of every C3D fixture — with many more mutants;
//! that file also pins specific error messages, which this one does not.)

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::io::Write;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::Path;
use std::time::Instant;

use common::{fixture, C3D_FIXTURES};
use mocap_retarget::mocap::asf::parse_asf_amc;
use mocap_retarget::mocap::bvh::parse_bvh;
use mocap_retarget::mocap::c3d::{parse_c3d, write_c3d};
use mocap_retarget::mocap::skeleton::read_budget;
use mocap_retarget::mocap::synth::synthesize;

// ---------------------------------------------------------------------------------------------
// A counting allocator: live and peak bytes per thread (tests run on several threads; each
// fuzz loop reads the counters of its own).

struct Counting;

thread_local! {
    static LIVE: Cell<isize> = const { Cell::new(0) };
    static PEAK: Cell<isize> = const { Cell::new(0) };
}

/// Records `add` bytes allocated (the peak counts them before `sub` bytes are freed, as a
/// moving `realloc` holds both) and `sub` bytes freed.
fn record(add: usize, sub: usize) {
    let _ = LIVE.try_with(|live| {
        let high = live.get() + add as isize;
        let _ = PEAK.try_with(|peak| peak.set(peak.get().max(high)));
        live.set(high - sub as isize);
    });
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc(layout) };
        if !p.is_null() {
            record(layout.size(), 0);
        }
        p
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        let p = unsafe { System.alloc_zeroed(layout) };
        if !p.is_null() {
            record(layout.size(), 0);
        }
        p
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) };
        record(0, layout.size());
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let p = unsafe { System.realloc(ptr, layout, new_size) };
        if !p.is_null() {
            record(new_size, layout.size());
        }
        p
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// Runs `f` and returns its result and the most bytes this thread had allocated at once while
/// it ran, above what was live when it started (the result, still held, is included).
fn peak_during<R>(f: impl FnOnce() -> R) -> (R, usize) {
    let start = LIVE.with(Cell::get);
    PEAK.with(|p| p.set(start));
    let r = f();
    let peak = PEAK.with(Cell::get);
    (r, (peak - start).max(0) as usize)
}

/// What a reader may allocate for `input` bytes: the read budget for the frames plus 8 MiB
/// for the rest (a C3D header may declare 65535 points with no frames: 65535 placeholder
/// labels, about 3 MB with the vector's growth).
fn memory_bound(input: usize) -> usize {
    read_budget(input) as usize + (8 << 20)
}

// ---------------------------------------------------------------------------------------------
// Seeded generator (SplitMix64) and the mutations.

struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }
    /// Uniform in `0..n` (0 when `n` is 0).
    fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            (self.next() % n as u64) as usize
        }
    }
    fn pick<'a, T>(&mut self, items: &'a [T]) -> &'a T {
        &items[self.below(items.len())]
    }
    /// True with probability 1/n.
    fn one_in(&mut self, n: usize) -> bool {
        self.below(n) == 0
    }
}

/// The seed of mutant `index` of `file`.
fn mutant_seed(base: u64, file: &str, index: usize) -> u64 {
    // FNV-1a of the name, so each file has its own sequence whatever the order of the list.
    let name = file.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ b as u64).wrapping_mul(0x100_0000_01b3)
    });
    let mut r = Rng(base ^ name ^ (index as u64).wrapping_mul(0xd6e8_feb8_6659_fd93));
    r.next()
}

/// Bytes that matter to binary and text parsers alike.
const BYTES: &[u8] = &[
    0, 1, 2, 0x7f, 0x80, 0xfe, 0xff, b'\n', b'\r', b' ', b'\t', b'0', b'9', b'-', b'+', b'.', b'e',
    b'#', b':', b'{', b'}', b'(', b')', 0x50, 84, 85, 86,
];
/// 16-bit values that matter to C3D counts, offsets and block numbers.
const WORDS: &[u16] = &[
    0, 1, 2, 3, 0x00ff, 0x0100, 0x01ff, 0x0200, 0x7ffe, 0x7fff, 0x8000, 0x8001, 0xfffe, 0xffff,
];
/// 32-bit floats that matter to C3D scales and rates.
const FLOATS: &[f32] = &[
    0.0,
    -0.0,
    1.0,
    -1.0,
    0.1,
    -0.1,
    f32::NAN,
    f32::INFINITY,
    f32::NEG_INFINITY,
    f32::MAX,
    f32::MIN,
    f32::MIN_POSITIVE,
    1e-45,
    65535.0,
    65536.0,
    4.3e9,
];
/// Replacements for a number token.
const NUMBERS: &[&str] = &[
    "1e308",
    "-1e308",
    "1e999",
    "-1e999",
    "nan",
    "NaN",
    "inf",
    "-inf",
    "infinity",
    "",
    "-0",
    "0",
    "-1",
    "65535",
    "65536",
    "4294967295",
    "4294967296",
    "9223372036854775807",
    "-9223372036854775808",
    "18446744073709551616",
    "99999999999999999999999",
    "1e-320",
    "+",
    "-",
    ".",
    "1.5e",
    "0x10",
    "1,5",
    "\u{663}",
];
const ASF_WORDS: &[&str] = &[
    ":version",
    ":name",
    ":units",
    ":documentation",
    ":root",
    ":bonedata",
    ":hierarchy",
    ":bogus",
    "begin",
    "end",
    "id",
    "name",
    "direction",
    "length",
    "axis",
    "dof",
    "limits",
    "order",
    "position",
    "orientation",
    "mass",
    "angle",
    "deg",
    "rad",
    "rx",
    "ry",
    "rz",
    "tx",
    "l",
    "XYZ",
    "ZYX",
    "XXY",
    "XY",
    "root",
    "lfemur",
    "(",
    ")",
    "(-inf",
    "inf)",
    "#",
];
const AMC_WORDS: &[&str] = &[
    ":FULLY-SPECIFIED",
    ":DEGREES",
    ":RADIANS",
    ":BOGUS",
    "root",
    "lfemur",
    "rhumerus",
    "head",
    "lhipjoint",
    "1",
    "-1",
    "+",
    "2",
    "0",
    "#",
];
const BVH_WORDS: &[&str] = &[
    "HIERARCHY",
    "ROOT",
    "JOINT",
    "End",
    "Site",
    "{",
    "}",
    "OFFSET",
    "CHANNELS",
    "0",
    "3",
    "6",
    "7",
    "Xposition",
    "Yposition",
    "Zposition",
    "Xrotation",
    "Yrotation",
    "Zrotation",
    "Wrotation",
    "MOTION",
    "Frames:",
    "Frame",
    "Time:",
    "Hips",
];

/// What a mutant starts from and how it is mutated.
struct Base {
    /// File name, for messages, seeds and `FUZZ_ONLY`.
    name: String,
    bytes: Vec<u8>,
    /// Offsets below this (the header and parameters, the hierarchy, the preamble) are where
    /// three mutations in four go.
    hot: usize,
    /// Keywords of a text format (token mutations on), or `None` for binary C3D (word and float
    /// overwrites on).
    words: Option<&'static [&'static str]>,
}

fn is_space(b: u8) -> bool {
    matches!(b, b' ' | b'\t' | b'\n' | b'\r')
}

/// An offset in `0..len`, in the hot region three times in four.
fn offset(rng: &mut Rng, len: usize, hot: usize) -> usize {
    if hot > 0 && !rng.one_in(4) {
        rng.below(hot.min(len))
    } else {
        rng.below(len)
    }
}

/// The whitespace-separated token at or after `at` (looking at most 4 kB on), as a range.
fn token_at(b: &[u8], at: usize) -> Option<std::ops::Range<usize>> {
    let mut start = at.min(b.len());
    let limit = (start + 4096).min(b.len());
    while start < limit && is_space(b[start]) {
        start += 1;
    }
    if start >= b.len() || is_space(b[start]) {
        return None;
    }
    while start > 0 && !is_space(b[start - 1]) {
        start -= 1;
    }
    let mut end = start;
    while end < b.len() && !is_space(b[end]) {
        end += 1;
    }
    Some(start..end)
}

/// The line holding `at`, with its `\n`, as a range.
fn line_at(b: &[u8], at: usize) -> std::ops::Range<usize> {
    let at = at.min(b.len());
    let start = b[..at]
        .iter()
        .rposition(|&c| c == b'\n')
        .map_or(0, |i| i + 1);
    let end = b[at..]
        .iter()
        .position(|&c| c == b'\n')
        .map_or(b.len(), |i| at + i + 1);
    start..end
}

fn looks_numeric(t: &[u8]) -> bool {
    std::str::from_utf8(t).is_ok_and(|s| s.parse::<f64>().is_ok())
}

/// Mutants never grow more than this beyond their base.
const MAX_GROWTH: usize = 64 << 10;

/// Applies one random mutation to `b` and says what it did.
fn mutate(rng: &mut Rng, b: &mut Vec<u8>, base: &Base) -> String {
    let len = b.len();
    if len == 0 {
        let bytes: Vec<u8> = (0..1 + rng.below(8)).map(|_| *rng.pick(BYTES)).collect();
        b.extend_from_slice(&bytes);
        return format!("insert {bytes:?} into the empty file");
    }
    let hot = base.hot;
    let text_kinds = if base.words.is_some() { 6 } else { 0 };
    let binary_kinds = if base.words.is_none() { 2 } else { 0 };
    let kind = rng.below(8 + text_kinds + binary_kinds);
    let at = offset(rng, len, hot);
    match kind {
        0 => {
            let bit = rng.below(8);
            b[at] ^= 1 << bit;
            format!("flip bit {bit} of byte {at}")
        }
        1 => {
            let v = rng.next() as u8;
            b[at] = v;
            format!("byte {at} = {v}")
        }
        2 => {
            let v = *rng.pick(BYTES);
            b[at] = v;
            format!("byte {at} = {v}")
        }
        3 => {
            let n = 1 + rng.below(16);
            let bytes: Vec<u8> = (0..n)
                .map(|_| {
                    if rng.one_in(2) {
                        *rng.pick(BYTES)
                    } else {
                        rng.next() as u8
                    }
                })
                .collect();
            b.splice(at..at, bytes.iter().copied());
            format!("insert {bytes:?} at {at}")
        }
        4 => {
            let most = if rng.one_in(4) { 2048 } else { 16 };
            let n = (1 + rng.below(most)).min(len - at);
            b.drain(at..at + n);
            format!("delete {n} bytes at {at}")
        }
        5 => {
            b.truncate(at);
            format!("truncate to {at} bytes")
        }
        6 => {
            let from = rng.below(len);
            let most = if rng.one_in(4) { 4096 } else { 64 };
            let n = (1 + rng.below(most)).min(len - from);
            let chunk = b[from..from + n].to_vec();
            b.splice(at..at, chunk);
            format!("copy {n} bytes from {from} to {at}")
        }
        7 => {
            let n = (1 + rng.below(64)).min(len - at);
            let to = rng.below(len - n + 1);
            let chunk = b[at..at + n].to_vec();
            b[to..to + n].copy_from_slice(&chunk);
            format!("overwrite {n} bytes at {to} with those at {at}")
        }
        // Binary: boundary words and floats, either byte order, often word-aligned.
        k if binary_kinds > 0 && k == 8 => {
            let at = if rng.one_in(2) { at & !1 } else { at };
            let v = *rng.pick(WORDS);
            let bytes = if rng.one_in(2) {
                v.to_le_bytes()
            } else {
                v.to_be_bytes()
            };
            let end = (at + 2).min(len);
            b[at..end].copy_from_slice(&bytes[..end - at]);
            format!("word at {at} = {v:#x} ({bytes:?})")
        }
        k if binary_kinds > 0 && k == 9 => {
            let at = if rng.one_in(2) { at & !3 } else { at };
            let v = *rng.pick(FLOATS);
            let bytes = if rng.one_in(2) {
                v.to_le_bytes()
            } else {
                v.to_be_bytes()
            };
            let end = (at + 4).min(len);
            b[at..end].copy_from_slice(&bytes[..end - at]);
            format!("float at {at} = {v} ({bytes:?})")
        }
        // Text: tokens and lines.
        k => {
            let words = base.words.unwrap_or(&[]);
            match k - 8 {
                0 => {
                    // A number (the first numeric token from `at` on) → a special value.
                    let mut pos = at;
                    let mut range = None;
                    for _ in 0..64 {
                        match token_at(b, pos) {
                            Some(r) if looks_numeric(&b[r.clone()]) => {
                                range = Some(r);
                                break;
                            }
                            Some(r) => pos = r.end,
                            None => break,
                        }
                    }
                    let Some(r) = range.or_else(|| token_at(b, at)) else {
                        return "no token to replace".into();
                    };
                    let with = *rng.pick(NUMBERS);
                    let old = String::from_utf8_lossy(&b[r.clone()]).into_owned();
                    let start = r.start;
                    b.splice(r, with.bytes());
                    format!("number `{old}` at {start} → `{with}`")
                }
                1 => {
                    // A token → a keyword of the format.
                    let Some(r) = token_at(b, at) else {
                        return "no token to replace".into();
                    };
                    let with = *rng.pick(words);
                    let old = String::from_utf8_lossy(&b[r.clone()]).into_owned();
                    let start = r.start;
                    b.splice(r, with.bytes());
                    format!("token `{old}` at {start} → `{with}`")
                }
                2 => {
                    let r = line_at(b, at);
                    let line = b[r.clone()].to_vec();
                    let times = if rng.one_in(4) { 1 + rng.below(50) } else { 1 };
                    let start = r.start;
                    for _ in 0..times {
                        b.splice(r.end..r.end, line.iter().copied());
                    }
                    format!("repeat the line at {start} {times} more times")
                }
                3 => {
                    let r = line_at(b, at);
                    let start = r.start;
                    let n = r.len();
                    b.drain(r);
                    format!("delete the {n}-byte line at {start}")
                }
                4 => {
                    let r = line_at(b, at);
                    if r.end >= b.len() {
                        return "no next line to swap".into();
                    }
                    let next = line_at(b, r.end);
                    let first = b[r.clone()].to_vec();
                    let second = b[next.clone()].to_vec();
                    let start = r.start;
                    b.splice(r.start..next.end, second.into_iter().chain(first));
                    format!("swap the lines at {start}")
                }
                _ => {
                    // A token → a token from elsewhere in the file.
                    let (Some(r), Some(s)) = (token_at(b, at), token_at(b, rng.below(len))) else {
                        return "no token to replace".into();
                    };
                    let with = b[s].to_vec();
                    let start = r.start;
                    let shown = String::from_utf8_lossy(&with).into_owned();
                    b.splice(r, with);
                    format!("token at {start} → `{shown}` from the file")
                }
            }
        }
    }
}

/// A mutant of `base` from `seed`: one to three mutations, sometimes eight.
fn mutant(base: &Base, seed: u64) -> (Vec<u8>, Vec<String>) {
    let mut rng = Rng(seed);
    let mut b = base.bytes.clone();
    let n = if rng.one_in(16) { 8 } else { 1 + rng.below(3) };
    let mut done = Vec::with_capacity(n);
    for _ in 0..n {
        done.push(mutate(&mut rng, &mut b, base));
        b.truncate(base.bytes.len() + MAX_GROWTH);
    }
    (b, done)
}

/// The base seed CI runs with.
const DEFAULT_SEED: u64 = 0x6d6f_6361_7021;

/// Settings from the environment: base seed, scale, and the one mutant to run.
struct Settings {
    seed: u64,
    scale: usize,
    only: Option<(String, usize)>,
}

fn settings() -> Settings {
    let seed = std::env::var("FUZZ_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(DEFAULT_SEED);
    let scale = std::env::var("FUZZ_SCALE")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(1usize)
        .max(1);
    let only = std::env::var("FUZZ_ONLY").ok().and_then(|s| {
        let (file, i) = s.rsplit_once('#')?;
        Some((file.to_string(), i.parse().ok()?))
    });
    Settings { seed, scale, only }
}

/// Tallies of one fuzz loop.
#[derive(Default)]
struct Tally {
    mutants: usize,
    ok: usize,
    errors: usize,
    /// Largest share of [`memory_bound`] a mutant's peak allocation took, and that mutant.
    worst_share: f64,
    worst: String,
    /// Largest peak allocation, bytes.
    largest: usize,
}

/// A reader under test: gets a mutant and whether it comes from the whole file, returns the
/// size of all its input and whether it parsed.
type ReadMutant<'a> = &'a dyn Fn(&[u8], bool) -> (usize, bool);

/// Runs `count` mutants, of `short` 15 times in 16 and of `whole` (the whole file) once,
/// through `read`. Panics with the mutant's identity on a reader panic or an allocation over
/// [`memory_bound`].
fn fuzz(what: &str, short: &Base, whole: &Base, count: usize, read: ReadMutant, tally: &mut Tally) {
    let s = settings();
    for index in 0..count * s.scale {
        if let Some((file, i)) = &s.only {
            if file != &whole.name || *i != index {
                continue;
            }
        }
        let seed = mutant_seed(s.seed, &whole.name, index);
        let from_whole = Rng(seed ^ 1).one_in(16);
        let base = if from_whole { whole } else { short };
        let (bytes, mutations) = mutant(base, seed);
        let id = || {
            format!(
                "{what} mutant {}#{index} (seed {seed:#018x}, {} bytes, {} base of {} bytes): {}; \
                 rerun it alone with FUZZ_ONLY='{}#{index}'{}",
                whole.name,
                bytes.len(),
                if from_whole { "whole" } else { "short" },
                base.bytes.len(),
                mutations.join("; "),
                whole.name,
                if s.seed == DEFAULT_SEED {
                    String::new()
                } else {
                    format!(" FUZZ_SEED={}", s.seed)
                }
            )
        };
        let outcome = catch_unwind(AssertUnwindSafe(|| {
            peak_during(|| read(&bytes, from_whole))
        }));
        let ((input, parsed), peak) = match outcome {
            Ok(r) => r,
            Err(_) => panic!("the reader panicked on {}", id()),
        };
        assert!(
            peak <= memory_bound(input),
            "the reader allocated {peak} bytes at once for {input} bytes of input (bound {}) on {}",
            memory_bound(input),
            id()
        );
        tally.mutants += 1;
        if parsed {
            tally.ok += 1;
        } else {
            tally.errors += 1;
        }
        let share = peak as f64 / memory_bound(input) as f64;
        if share > tally.worst_share {
            tally.worst_share = share;
            tally.worst = format!("{}#{index}: {peak} bytes for {input}", whole.name);
        }
        tally.largest = tally.largest.max(peak);
    }
}

/// Prints a loop's tallies to the terminal even while the test harness captures output, so
/// the CI log shows how many mutants ran and how long they took.
fn report(what: &str, files: usize, tally: &Tally, started: Instant) {
    let _ = writeln!(
        std::io::stderr(),
        "fuzz_mutants: {what}: {} mutants of {files} file(s) in {:.2} s ({} parsed, {} errors); \
         largest peak allocation {:.1} MiB; closest to the bound {:.1}% ({})",
        tally.mutants,
        started.elapsed().as_secs_f64(),
        tally.ok,
        tally.errors,
        tally.largest as f64 / (1 << 20) as f64,
        100.0 * tally.worst_share,
        tally.worst
    );
}

/// Checks the full run's count (not when `FUZZ_ONLY` picks one mutant).
fn assert_count(tally: &Tally, expected: usize) {
    if settings().only.is_none() {
        assert!(
            tally.mutants >= expected,
            "{} mutants ran, {expected} expected",
            tally.mutants
        );
    }
}

// Mutants per fixture file; together at least 20 000.
const C3D_MUTANTS: usize = 1_100;
const ASF_MUTANTS: usize = 3_000;
const AMC_MUTANTS: usize = 4_000;
const BVH_MUTANTS: usize = 4_200;
const _: () =
    assert!(C3D_MUTANTS * C3D_FIXTURES.len() + ASF_MUTANTS + AMC_MUTANTS + BVH_MUTANTS >= 20_000);

// ---------------------------------------------------------------------------------------------
// Short bases.

/// Frames a short base keeps.
const SHORT_FRAMES: usize = 24;

fn u16_at(b: &[u8], at: usize, big_endian: bool) -> usize {
    let w = [b[at], b[at + 1]];
    (if big_endian {
        u16::from_be_bytes(w)
    } else {
        u16::from_le_bytes(w)
    }) as usize
}

/// The first [`SHORT_FRAMES`] frames of a C3D file: the header's last frame set to match, a
/// TRIAL:ACTUAL_END_FIELD zeroed (so the header's range is used) and the data cut after them.
/// `None` if the result does not read back as exactly the file's first frames.
fn short_c3d(name: &str, bytes: &[u8]) -> Option<Vec<u8>> {
    let path = Path::new(name);
    let full = parse_c3d(path, bytes).ok()?;
    let pstart = (bytes[0] as usize - 1) * 512;
    let big = bytes[pstart + 3] == 86;
    let points = u16_at(bytes, 2, big);
    let analog = u16_at(bytes, 4, big);
    let first = u16_at(bytes, 6, big);
    let data_start = (u16_at(bytes, 16, big).max(1) - 1) * 512;
    let word = if full.scale < 0.0 { 4 } else { 2 };
    let keep = SHORT_FRAMES.min(full.frames);
    let end = data_start + keep * (points * 4 + analog) * word;
    let mut b = bytes.get(..end)?.to_vec();
    let last = (first + keep - 1) as u16;
    b[8..10].copy_from_slice(&if big {
        last.to_be_bytes()
    } else {
        last.to_le_bytes()
    });
    if let Some(at) = b[..data_start]
        .windows(16)
        .position(|w| w == b"ACTUAL_END_FIELD")
    {
        let body = at + 16 + 2;
        let data = body + 2 + b[body + 1] as usize;
        b[data..data + 4].fill(0);
    }
    let short = parse_c3d(path, &b).ok()?;
    let k = full.labels.len();
    (short.frames == keep && short.points[..] == full.points[..keep * k]).then_some(b)
}

/// An AMC cut before its frame `SHORT_FRAMES + 1`.
fn short_amc(text: &str) -> String {
    let marker = format!("\n{}\n", SHORT_FRAMES + 1);
    let cut = text.find(&marker).map_or(text.len(), |i| i + 1);
    text[..cut].to_string()
}

/// A BVH with its first `SHORT_FRAMES` frames.
fn short_bvh(text: &str) -> String {
    let mut out = String::new();
    let mut lines = text.split_inclusive('\n');
    for line in lines.by_ref() {
        if line.trim_start().starts_with("Frames:") {
            out.push_str(&format!("Frames: {SHORT_FRAMES}\n"));
            break;
        }
        out.push_str(line);
    }
    // The Frame Time line, then the frames.
    for line in lines.take(1 + SHORT_FRAMES) {
        out.push_str(line);
    }
    out
}

const ASF: &str = "HDM_mm.asf";
const AMC: &str = "HDM_mm_throwBasketball_011_120.amc";
const BVH: &str = "dataset-2_wave-right-hand_normal_001.bvh";

fn read(name: &str) -> Vec<u8> {
    std::fs::read(fixture(name)).unwrap_or_else(|e| panic!("{name}: {e}"))
}

// ---------------------------------------------------------------------------------------------
// The fuzz loops.

#[test]
fn c3d_mutants_never_panic_and_allocate_within_bounds() {
    let started = Instant::now();
    let mut tally = Tally::default();
    for name in C3D_FIXTURES {
        let bytes = read(name);
        let path = Path::new(name);
        let hot =
            (u16_at(&bytes, 16, bytes[(bytes[0] as usize - 1) * 512 + 3] == 86).max(1) - 1) * 512;
        let short = short_c3d(name, &bytes);
        assert!(short.is_some(), "{name}: no short base");
        let whole = Base {
            name: name.to_string(),
            bytes,
            hot,
            words: None,
        };
        let short = Base {
            name: name.to_string(),
            bytes: short.unwrap(),
            hot,
            words: None,
        };
        fuzz(
            "C3D",
            &short,
            &whole,
            C3D_MUTANTS,
            &|b, _| {
                let ok = parse_c3d(path, b).and_then(|f| f.into_motion(path, None));
                (b.len(), ok.is_ok())
            },
            &mut tally,
        );
    }
    report("C3D", C3D_FIXTURES.len(), &tally, started);
    assert_count(&tally, C3D_MUTANTS * C3D_FIXTURES.len());
}

#[test]
fn asf_mutants_never_panic_and_allocate_within_bounds() {
    let started = Instant::now();
    let mut tally = Tally::default();
    let asf = read(ASF);
    let amc = read(AMC);
    let amc_short = short_amc(&String::from_utf8_lossy(&amc)).into_bytes();
    let (asf_path, amc_path) = (Path::new(ASF), Path::new(AMC));
    // The ASF is small: the short and whole bases are the same ASF, and the short one is read
    // with the short AMC.
    let base = Base {
        name: ASF.to_string(),
        bytes: asf,
        hot: usize::MAX,
        words: Some(ASF_WORDS),
    };
    fuzz(
        "ASF",
        &base,
        &base,
        ASF_MUTANTS,
        &|b, whole| {
            let amc = if whole { &amc } else { &amc_short };
            let ok = parse_asf_amc(asf_path, b, amc_path, amc, None);
            (b.len() + amc.len(), ok.is_ok())
        },
        &mut tally,
    );
    report("ASF", 1, &tally, started);
    assert_count(&tally, ASF_MUTANTS);
}

#[test]
fn amc_mutants_never_panic_and_allocate_within_bounds() {
    let started = Instant::now();
    let mut tally = Tally::default();
    let asf = read(ASF);
    let amc = read(AMC);
    let short = short_amc(&String::from_utf8_lossy(&amc)).into_bytes();
    let (asf_path, amc_path) = (Path::new(ASF), Path::new(AMC));
    assert!(parse_asf_amc(asf_path, &asf, amc_path, &short, None).is_ok());
    let whole = Base {
        name: AMC.to_string(),
        bytes: amc,
        hot: 2048,
        words: Some(AMC_WORDS),
    };
    let short = Base {
        name: AMC.to_string(),
        bytes: short,
        hot: 2048,
        words: Some(AMC_WORDS),
    };
    fuzz(
        "AMC",
        &short,
        &whole,
        AMC_MUTANTS,
        &|b, _| {
            let ok = parse_asf_amc(asf_path, &asf, amc_path, b, None);
            (asf.len() + b.len(), ok.is_ok())
        },
        &mut tally,
    );
    report("AMC", 1, &tally, started);
    assert_count(&tally, AMC_MUTANTS);
}

#[test]
fn bvh_mutants_never_panic_and_allocate_within_bounds() {
    let started = Instant::now();
    let mut tally = Tally::default();
    let bvh = read(BVH);
    let short = short_bvh(&String::from_utf8_lossy(&bvh)).into_bytes();
    let path = Path::new(BVH);
    let m = parse_bvh(path, &short, None).unwrap();
    assert_eq!(m.frames, SHORT_FRAMES);
    let hot = bvh.windows(6).position(|w| w == b"MOTION").unwrap() + 64;
    let whole = Base {
        name: BVH.to_string(),
        bytes: bvh,
        hot,
        words: Some(BVH_WORDS),
    };
    let short = Base {
        name: BVH.to_string(),
        bytes: short,
        hot,
        words: Some(BVH_WORDS),
    };
    fuzz(
        "BVH",
        &short,
        &whole,
        BVH_MUTANTS,
        &|b, _| {
            let units = if b.len() % 2 == 0 { None } else { Some("cm") };
            (b.len(), parse_bvh(path, b, units).is_ok())
        },
        &mut tally,
    );
    report("BVH", 1, &tally, started);
    assert_count(&tally, BVH_MUTANTS);
}

// ---------------------------------------------------------------------------------------------
// Regression tests: hostile inputs found by reading the readers and by this harness.

/// The error message of `result`, which must be an error.
fn error_of<T>(result: mocap_retarget::Result<T>) -> String {
    match result {
        Err(e) => e.to_string(),
        Ok(_) => panic!("expected an error"),
    }
}

#[test]
fn c3d_overlapping_parameter_records_are_refused_without_copying_the_file_over_and_over() {
    // Records 9 bytes apart (name `A`, `next` 6), each claiming a 255 × 8 float array that
    // runs over the next 906 records: each record copied 8 kB, 80 MB in all for this 90 kB
    // file (quadratic: a 1 MB file of them would copy 21 GB with 255 × 255 arrays).
    let mut b = vec![0u8; 512];
    b[0] = 2;
    b[1] = 0x50;
    b.extend_from_slice(&[0, 0, 1, 84]);
    for _ in 0..10_000 {
        b.extend_from_slice(&[1, 1, b'A', 6, 0, 4, 2, 255, 8]);
    }
    let (result, peak) = peak_during(|| parse_c3d(Path::new("overlap.c3d"), &b).map(|_| ()));
    let e = error_of(result);
    assert!(e.contains("overlap") && e.contains("overlap.c3d"), "{e}");
    assert!(
        peak <= 2 * b.len(),
        "{peak} bytes allocated for a {}-byte file",
        b.len()
    );
}

#[test]
fn c3d_group_id_minus_128_does_not_overflow() {
    // The first group record's id byte 0x80 is group −128, whose negation overflows an i8 (a
    // panic where overflow checks are on, as in debug builds; the harness found it so).
    let mut b = write_c3d(&synthesize(10, 3, 60.0, 0));
    assert_eq!(&b[512 + 4 + 2..512 + 4 + 7], b"POINT");
    b[512 + 4 + 1] = 0x80;
    let _ = parse_c3d(Path::new("group.c3d"), &b);
}

#[test]
fn c3d_trial_range_of_2_to_the_32_frames_is_refused() {
    // TRIAL:ACTUAL_START_FIELD 0 and ACTUAL_END_FIELD 2^32 − 1: 2^32 frames, which overflowed
    // the u32 frame count (wrapping to 0 in release builds, so the range was silently ignored).
    let mut b = write_c3d(&synthesize(10, 3, 60.0, 0));
    for (name, value) in [
        (&b"ACTUAL_START_FIELD"[..], [0u8; 4]),
        (&b"ACTUAL_END_FIELD"[..], [0xff; 4]),
    ] {
        let at = b.windows(name.len()).position(|w| w == name).unwrap();
        let data = at + name.len() + 2 + 2 + 1; // name, offset, type, ndims, dim
        b[data..data + 4].copy_from_slice(&value);
    }
    let e = error_of(parse_c3d(Path::new("range.c3d"), &b));
    assert!(e.contains("4294967296 frames"), "{e}");
}

#[test]
fn asf_with_10000_extra_bones_stays_within_the_memory_bound() {
    // The hardening issue's case (tests/asf_bvh.rs checks the message): 10 000 bones appended
    // to the fixture ASF, read with the fixture AMC, needed 270 MB of frames.
    let mut asf = String::from_utf8(read(ASF)).unwrap();
    asf.push_str("\n:bonedata\n");
    for i in 0..10_000 {
        asf.push_str(&format!(
            "begin\nname extra{i}\ndirection 1 0 0\nlength 1\naxis 0 0 0 XYZ\ndof rx ry rz\nend\n"
        ));
    }
    asf.push_str(":hierarchy\nbegin\nroot");
    for i in 0..10_000 {
        asf.push_str(&format!(" extra{i}"));
    }
    asf.push_str("\nend\n");
    let amc = read(AMC);
    let (result, peak) = peak_during(|| {
        parse_asf_amc(Path::new(ASF), asf.as_bytes(), Path::new(AMC), &amc, None).map(|_| ())
    });
    let e = error_of(result);
    assert!(
        e.contains("10031 markers") && e.contains("561 frames"),
        "{e}"
    );
    let input = asf.len() + amc.len();
    assert!(
        peak <= memory_bound(input) && peak < 32 << 20,
        "{peak} bytes allocated for {input} bytes of input"
    );
}
