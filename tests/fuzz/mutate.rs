//! The mutator: seeded, structure-aware enough for the formats camreg reads. Binary mutations
//! (bit flips, interesting integers at random offsets, deleted, duplicated and truncated ranges,
//! splices of two seeds) reach length fields and offsets; text mutations (numbers replaced by
//! boundary values, words by the format's own keywords, lines deleted or repeated) reach the
//! headers and the JSON, where random bytes would only ever produce a parse error.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Numbers that sit on a boundary: zero, signs, overflow of 8/16/32/64-bit fields, denormals,
/// float specials and sizes large enough to blow up an allocation.
const NUMBERS: &[&str] = &[
    "0",
    "-1",
    "1",
    "-0",
    "2",
    "255",
    "256",
    "65535",
    "65536",
    "2147483647",
    "-2147483648",
    "4294967295",
    "4294967296",
    "9223372036854775807",
    "18446744073709551615",
    "99999999999999999999",
    "1e308",
    "-1e308",
    "1e-320",
    "nan",
    "NaN",
    "inf",
    "-inf",
    "1e9",
    "100000",
    "0.0000001",
    "",
];

/// Integers written as bytes over fixed-width fields.
const INTEGERS: &[u64] = &[
    0,
    1,
    0x7f,
    0x80,
    0xff,
    0x7fff,
    0x8000,
    0xffff,
    0x7fff_ffff,
    0x8000_0000,
    0xffff_ffff,
    0x7fff_ffff_ffff_ffff,
    u64::MAX,
    1 << 20,
    1 << 30,
    0x7ff8_0000_0000_0000, // f64 NaN
    0x7f80_0000,           // f32 inf
];

pub struct Mutator {
    rng: ChaCha8Rng,
    /// Words of the format (keywords, field names) to swap in for words of the input.
    dict: &'static [&'static str],
}

impl Mutator {
    pub fn new(seed: u64, dict: &'static [&'static str]) -> Self {
        Mutator {
            rng: ChaCha8Rng::seed_from_u64(seed),
            dict,
        }
    }

    /// One input: 1–4 stacked mutations of `seed` (with `other`, another seed, for splices),
    /// capped at `max_len` bytes.
    pub fn mutate(&mut self, seed: &[u8], other: &[u8], max_len: usize) -> Vec<u8> {
        let mut b = seed.to_vec();
        for _ in 0..self.rng.random_range(1..=4) {
            self.once(&mut b, other);
            b.truncate(max_len);
        }
        b
    }

    fn once(&mut self, b: &mut Vec<u8>, other: &[u8]) {
        let r = &mut self.rng;
        match r.random_range(0..12) {
            0 | 1 if !b.is_empty() => {
                for _ in 0..r.random_range(1..=8) {
                    let i = r.random_range(0..b.len());
                    b[i] ^= 1 << r.random_range(0..8);
                }
            }
            2 if !b.is_empty() => {
                let i = r.random_range(0..b.len());
                b[i] = [0u8, 0xff, 0x7f, 0x80, b'\n', b' ', b'-', b'9'][r.random_range(0..8)];
            }
            3 | 4 if b.len() >= 8 => {
                let v = INTEGERS[r.random_range(0..INTEGERS.len())];
                let w = [1usize, 2, 4, 8][r.random_range(0..4)];
                let at = r.random_range(0..=b.len() - w);
                let bytes = if r.random() {
                    v.to_le_bytes()
                } else {
                    v.to_be_bytes()
                };
                let src = if bytes[0] == 0 && w < 8 {
                    &bytes[8 - w..]
                } else {
                    &bytes[..w]
                };
                b[at..at + w].copy_from_slice(src);
            }
            5 if !b.is_empty() => {
                let at = r.random_range(0..b.len());
                let n = r.random_range(1..=(b.len() - at).min(256));
                b.drain(at..at + n);
            }
            6 if !b.is_empty() => {
                let at = r.random_range(0..b.len());
                let n = r.random_range(1..=(b.len() - at).min(256));
                let copy: Vec<u8> = b[at..at + n].to_vec();
                let to = r.random_range(0..=b.len());
                b.splice(to..to, copy);
            }
            7 if !b.is_empty() => {
                let at = r.random_range(0..b.len());
                b.truncate(at);
            }
            8 if !other.is_empty() && !b.is_empty() => {
                let (i, j) = (r.random_range(0..b.len()), r.random_range(0..other.len()));
                b.truncate(i);
                b.extend_from_slice(&other[j..]);
            }
            9 => self.replace_token(b, true),
            10 => self.replace_token(b, false),
            _ => self.lines(b),
        }
    }

    /// Replaces a number (or a word, when `number` is false) of the text with a boundary value
    /// (or one of the format's keywords).
    fn replace_token(&mut self, b: &mut Vec<u8>, number: bool) {
        let spans = tokens(b, number);
        if spans.is_empty() {
            return;
        }
        let (s, e) = spans[self.rng.random_range(0..spans.len())];
        let new: &str = if number || self.dict.is_empty() {
            NUMBERS[self.rng.random_range(0..NUMBERS.len())]
        } else {
            self.dict[self.rng.random_range(0..self.dict.len())]
        };
        b.splice(s..e, new.bytes());
    }

    /// Deletes, repeats or swaps lines.
    fn lines(&mut self, b: &mut Vec<u8>) {
        let mut lines: Vec<Vec<u8>> = b.split(|&c| c == b'\n').map(|l| l.to_vec()).collect();
        if lines.len() < 2 {
            return;
        }
        let i = self.rng.random_range(0..lines.len());
        match self.rng.random_range(0..3) {
            0 => {
                lines.remove(i);
            }
            1 => {
                let l = lines[i].clone();
                for _ in 0..self.rng.random_range(1..=50) {
                    lines.insert(i, l.clone());
                }
            }
            _ => {
                let j = self.rng.random_range(0..lines.len());
                lines.swap(i, j);
            }
        }
        *b = lines.join(&b'\n');
    }
}

/// Byte spans of numbers (`-12.5e3`) or of words (`[A-Za-z_]+`).
fn tokens(b: &[u8], number: bool) -> Vec<(usize, usize)> {
    let is = |c: u8| {
        if number {
            c.is_ascii_digit() || matches!(c, b'.' | b'e' | b'E' | b'+' | b'-')
        } else {
            c.is_ascii_alphabetic() || c == b'_'
        }
    };
    let starts = |c: u8| {
        if number {
            c.is_ascii_digit() || c == b'-'
        } else {
            is(c)
        }
    };
    let mut out = Vec::new();
    let mut i = 0;
    while i < b.len() {
        if starts(b[i]) {
            let s = i;
            while i < b.len() && is(b[i]) {
                i += 1;
            }
            out.push((s, i));
        } else {
            i += 1;
        }
    }
    out
}

#[test]
fn the_mutator_is_deterministic_and_changes_inputs() {
    let seed = b"ply\nformat ascii 1.0\nelement vertex 3\nend_header\n1 2 3\n";
    let run = |s| {
        let mut m = Mutator::new(s, &["vertex", "face"]);
        (0..200)
            .map(|_| m.mutate(seed, b"other", 1 << 16))
            .collect::<Vec<_>>()
    };
    let (a, b) = (run(7), run(7));
    assert_eq!(a, b, "same seed, same inputs");
    let changed = a.iter().filter(|x| x.as_slice() != seed).count();
    assert!(
        changed > 180,
        "only {changed} of 200 inputs differ from the seed"
    );
    assert_ne!(run(8), a, "another seed gives other inputs");
}
