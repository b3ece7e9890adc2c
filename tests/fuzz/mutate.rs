//! Mutations of the seeds: bit flips, byte sets, inserts, deletes, duplications, splices of two
//! seeds, truncations, and interesting integers written at the target's header offsets (counts,
//! sizes and offsets are where readers trust a file).

use std::path::Path;

use rand::Rng;
use rand::rngs::SmallRng;
use rand::seq::IndexedRandom;

use super::targets::Target;

/// The seed files of one target, in name order.
pub fn load_corpus(dir: &Path) -> Vec<Vec<u8>> {
    let mut paths: Vec<_> = std::fs::read_dir(dir)
        .map(|d| d.flatten().map(|e| e.path()).collect())
        .unwrap_or_default();
    paths.sort();
    paths
        .iter()
        .filter(|p| p.is_file())
        .map(|p| std::fs::read(p).expect("a seed"))
        .collect()
}

/// Values that break counts, sizes and offsets: zero, one, sign and width edges, and for
/// floats NaN, infinities and huge magnitudes.
const INTEGERS: [u64; 16] = [
    0,
    1,
    2,
    0x7f,
    0x80,
    0xff,
    0x100,
    0x7fff,
    0xffff,
    0x1_0000,
    0x7fff_ffff,
    0x8000_0000,
    0xffff_ffff,
    0x1_0000_0000,
    i64::MAX as u64,
    u64::MAX,
];
const FLOATS: [f64; 8] = [
    f64::NAN,
    f64::INFINITY,
    f64::NEG_INFINITY,
    0.0,
    -0.0,
    1e300,
    -1e300,
    f64::MIN_POSITIVE,
];
/// Bytes that matter to the text formats.
const TEXT: &[u8] = b",\n\r#.-+e0123456789 =[]\"'{}:\t\xef\xbb\xbf\xff\x00";

/// One to four stacked mutations of a random seed.
pub fn mutant(corpus: &[Vec<u8>], target: &Target, rng: &mut SmallRng) -> Vec<u8> {
    let mut b = corpus.choose(rng).expect("seeds").clone();
    for _ in 0..rng.random_range(1..=4) {
        mutate_once(&mut b, corpus, target, rng);
    }
    b
}

fn mutate_once(b: &mut Vec<u8>, corpus: &[Vec<u8>], target: &Target, rng: &mut SmallRng) {
    let len = b.len();
    let pos = |rng: &mut SmallRng| {
        if len == 0 {
            0
        } else {
            rng.random_range(0..len)
        }
    };
    match rng.random_range(0..10) {
        0 if len > 0 => {
            let i = pos(rng);
            b[i] ^= 1 << rng.random_range(0..8);
        }
        1 if len > 0 => {
            let i = pos(rng);
            b[i] = if target.text && rng.random_bool(0.7) {
                *TEXT.choose(rng).expect("text bytes")
            } else {
                rng.random()
            };
        }
        2 => {
            let i = if len == 0 {
                0
            } else {
                rng.random_range(0..=len)
            };
            let n = rng.random_range(1..=16);
            let bytes: Vec<u8> = (0..n)
                .map(|_| {
                    if target.text {
                        *TEXT.choose(rng).expect("text bytes")
                    } else {
                        rng.random()
                    }
                })
                .collect();
            b.splice(i..i, bytes);
        }
        3 if len > 0 => {
            let i = pos(rng);
            let n = rng.random_range(1..=(len - i).min(64));
            b.drain(i..i + n);
        }
        4 if len > 0 => {
            // Duplicate a stretch (repeats records and lines).
            let i = pos(rng);
            let n = rng.random_range(1..=(len - i).min(256));
            let copy = b[i..i + n].to_vec();
            let at = rng.random_range(0..=len);
            b.splice(at..at, copy);
        }
        5 => {
            // Splice: this one's head, another seed's tail.
            let other = corpus.choose(rng).expect("seeds");
            let cut = if len == 0 {
                0
            } else {
                rng.random_range(0..=len)
            };
            let from = if other.is_empty() {
                0
            } else {
                rng.random_range(0..=other.len())
            };
            b.truncate(cut);
            b.extend_from_slice(&other[from..]);
        }
        6 if len > 0 => {
            b.truncate(pos(rng));
        }
        7 | 8 if !target.text => {
            // An interesting value at a header offset (or, sometimes, anywhere aligned).
            let offsets = (target.offsets)(b);
            let at = match offsets.choose(rng) {
                Some(&o) if rng.random_bool(0.8) => o,
                _ => pos(rng) & !7,
            };
            let width = *[1usize, 2, 4, 8].choose(rng).expect("widths");
            let value: [u8; 8] = if width == 8 && rng.random_bool(0.3) {
                FLOATS.choose(rng).expect("floats").to_le_bytes()
            } else {
                let v = *INTEGERS.choose(rng).expect("integers");
                let v = if rng.random_bool(0.2) {
                    v.wrapping_add(rng.random_range(0..3)).wrapping_sub(1)
                } else {
                    v
                };
                v.to_le_bytes()
            };
            if at + width <= len {
                b[at..at + width].copy_from_slice(&value[..width]);
            }
        }
        _ if target.text && len > 0 => {
            // Text: repeat or drop a line.
            let lines: Vec<&[u8]> = b.split_inclusive(|&c| c == b'\n').collect();
            let i = rng.random_range(0..lines.len());
            let mut out: Vec<u8> = Vec::with_capacity(len + 64);
            for (k, l) in lines.iter().enumerate() {
                if k != i || rng.random_bool(0.5) {
                    out.extend_from_slice(l);
                }
                if k == i {
                    out.extend_from_slice(l);
                }
            }
            *b = out;
        }
        _ => {
            if len > 0 {
                let i = pos(rng);
                b[i] = rng.random();
            }
        }
    }
}
