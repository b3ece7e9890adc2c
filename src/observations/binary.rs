//! The binary observation form: a versioned header with the field layout, then fixed-size
//! little-endian records. It is what `rigor simulate` writes and the fast path of `georef`.
//!
//! Layout, version 1 (all little-endian):
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 8 | magic `RIGOROBS` |
//! | 8 | 4 | u32 version = 1 |
//! | 12 | 4 | u32 header size in bytes (48 + 32 × field count) |
//! | 16 | 4 | u32 record size = 28 |
//! | 20 | 4 | u32 field count = 6 |
//! | 24 | 8 | u64 record count |
//! | 32 | 8 | f64 earliest time (s) |
//! | 40 | 8 | f64 latest time (s) |
//! | 48 | 32 × n | per field: name (24 bytes, NUL-padded), u32 offset in the record, u8 type (1 = f64, 2 = u8, 3 = u16), 3 reserved |
//!
//! Record (28 bytes): `time` f64 @0, `range` f64 @8, `scan_angle` f64 @16 (degrees, recorded),
//! `return_number` u8 @24, `number_of_returns` u8 @25, `intensity` u16 @26.

use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use super::{Pulse, PulseCheck};
use crate::io::atomic::AtomicFile;
use crate::{Error, Result};

/// The file's first bytes.
pub const MAGIC: &[u8; 8] = b"RIGOROBS";
/// The layout version this build reads and writes.
pub const VERSION: u32 = 1;
/// Bytes per record.
pub const RECORD_SIZE: usize = 28;

const FIXED_HEADER: usize = 48;
const FIELD_ENTRY: usize = 32;
const NAME_SIZE: usize = 24;
const FIELDS: [(&str, u32, u8); 6] = [
    ("time", 0, 1),
    ("range", 8, 1),
    ("scan_angle", 16, 1),
    ("return_number", 24, 2),
    ("number_of_returns", 25, 2),
    ("intensity", 26, 3),
];
const HEADER_SIZE: usize = FIXED_HEADER + FIELD_ENTRY * FIELDS.len();

/// What the header says.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BinaryHeader {
    pub count: u64,
    pub time_min: f64,
    pub time_max: f64,
}

fn encode_header(h: &BinaryHeader) -> Vec<u8> {
    let mut b = Vec::with_capacity(HEADER_SIZE);
    b.extend_from_slice(MAGIC);
    b.extend_from_slice(&VERSION.to_le_bytes());
    b.extend_from_slice(&(HEADER_SIZE as u32).to_le_bytes());
    b.extend_from_slice(&(RECORD_SIZE as u32).to_le_bytes());
    b.extend_from_slice(&(FIELDS.len() as u32).to_le_bytes());
    b.extend_from_slice(&h.count.to_le_bytes());
    b.extend_from_slice(&h.time_min.to_le_bytes());
    b.extend_from_slice(&h.time_max.to_le_bytes());
    for (name, offset, ty) in FIELDS {
        let mut n = [0u8; NAME_SIZE];
        n[..name.len()].copy_from_slice(name.as_bytes());
        b.extend_from_slice(&n);
        b.extend_from_slice(&offset.to_le_bytes());
        b.extend_from_slice(&[ty, 0, 0, 0]);
    }
    b
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    u32::from_le_bytes(b[at..at + 4].try_into().unwrap())
}

fn f64_at(b: &[u8], at: usize) -> f64 {
    f64::from_le_bytes(b[at..at + 8].try_into().unwrap())
}

/// True when the file starts with [`MAGIC`].
pub fn has_magic(path: &Path) -> Result<bool> {
    let (mut f, _) = crate::io::input::open_regular(path, "an observation file")?;
    let mut m = [0u8; 8];
    let mut got = 0;
    while got < 8 {
        match f.read(&mut m[got..]).map_err(|e| Error::io(path, e))? {
            0 => break,
            n => got += n,
        }
    }
    Ok(got == 8 && &m == MAGIC)
}

fn decode_header(path: &Path, b: &[u8], file_len: u64) -> Result<BinaryHeader> {
    let bad = |m: String| Error::file(path, m);
    if b.len() < FIXED_HEADER || &b[..8] != MAGIC {
        return Err(bad(
            "not a rigor binary observation file (magic RIGOROBS missing)".into(),
        ));
    }
    let version = u32_at(b, 8);
    if version != VERSION {
        return Err(bad(format!(
            "binary observation version {version} is not supported (this rigor reads version {VERSION}); convert the file with a matching rigor or export CSV"
        )));
    }
    if u32_at(b, 12) as usize != HEADER_SIZE
        || u32_at(b, 16) as usize != RECORD_SIZE
        || u32_at(b, 20) as usize != FIELDS.len()
        || b.len() < HEADER_SIZE
        || b[FIXED_HEADER..HEADER_SIZE]
            != encode_header(&BinaryHeader {
                count: 0,
                time_min: 0.0,
                time_max: 0.0,
            })[FIXED_HEADER..]
    {
        return Err(bad(
            "unsupported field layout in the header (expected time, range, scan_angle, return_number, number_of_returns, intensity as documented in the README)".into(),
        ));
    }
    let count = u64::from_le_bytes(b[24..32].try_into().unwrap());
    let expected = count
        .checked_mul(RECORD_SIZE as u64)
        .and_then(|n| n.checked_add(HEADER_SIZE as u64));
    if expected != Some(file_len) {
        let held = file_len.saturating_sub(HEADER_SIZE as u64) as f64 / RECORD_SIZE as f64;
        return Err(bad(format!(
            "header says {count} records of {RECORD_SIZE} bytes but the file holds {held:.2}: it is truncated or was not closed by its writer; re-export it"
        )));
    }
    Ok(BinaryHeader {
        count,
        time_min: f64_at(b, 32),
        time_max: f64_at(b, 40),
    })
}

/// Streams records in chunks through one reusable byte buffer.
pub struct BinaryReader {
    path: PathBuf,
    reader: BufReader<File>,
    header: BinaryHeader,
    next_record: u64,
    bytes: Vec<u8>,
    pub(super) check: PulseCheck,
}

impl BinaryReader {
    pub fn open(path: &Path) -> Result<BinaryReader> {
        let (file, len) = crate::io::input::open_regular(path, "an observation file")?;
        let mut reader = BufReader::with_capacity(1 << 20, file);
        let mut head = vec![0u8; HEADER_SIZE.min(len as usize)];
        reader
            .read_exact(&mut head)
            .map_err(|e| Error::io(path, e))?;
        let header = decode_header(path, &head, len)?;
        Ok(BinaryReader {
            path: path.to_path_buf(),
            reader,
            header,
            next_record: 0,
            bytes: Vec::new(),
            check: PulseCheck::default(),
        })
    }

    pub fn header(&self) -> &BinaryHeader {
        &self.header
    }

    /// Appends up to `max` records to `out`; returns how many.
    pub fn read_chunk(&mut self, out: &mut Vec<Pulse>, max: usize) -> Result<usize> {
        let n = (self.header.count - self.next_record).min(max as u64) as usize;
        self.bytes.resize(n * RECORD_SIZE, 0);
        self.reader
            .read_exact(&mut self.bytes)
            .map_err(|e| Error::io(&self.path, e))?;
        out.reserve(n);
        for (i, r) in self.bytes.chunks_exact(RECORD_SIZE).enumerate() {
            let p = Pulse {
                time: f64_at(r, 0),
                range: f64_at(r, 8),
                scan_angle_deg: f64_at(r, 16),
                along_track_deg: 0.0,
                return_number: r[24],
                number_of_returns: r[25],
                intensity: u16::from_le_bytes([r[26], r[27]]),
            };
            self.check
                .pulse(&self.path, self.next_record + i as u64 + 1, &p)?;
            out.push(p);
        }
        self.next_record += n as u64;
        Ok(n)
    }
}

/// Writes records; the header's count and time span are filled in by [`BinaryWriter::finish`].
pub struct BinaryWriter {
    file: AtomicFile,
    header: BinaryHeader,
    bytes: Vec<u8>,
}

impl BinaryWriter {
    pub fn create(path: &Path) -> Result<BinaryWriter> {
        let mut file = AtomicFile::create(path)?;
        let header = BinaryHeader {
            count: 0,
            time_min: f64::INFINITY,
            time_max: f64::NEG_INFINITY,
        };
        file.write_all(&encode_header(&header))
            .map_err(|e| Error::io(path, e))?;
        Ok(BinaryWriter {
            file,
            header,
            bytes: Vec::new(),
        })
    }

    pub fn write(&mut self, pulses: &[Pulse]) -> Result<()> {
        self.bytes.clear();
        for p in pulses {
            self.bytes.extend_from_slice(&p.time.to_le_bytes());
            self.bytes.extend_from_slice(&p.range.to_le_bytes());
            self.bytes
                .extend_from_slice(&p.scan_angle_deg.to_le_bytes());
            self.bytes
                .extend_from_slice(&[p.return_number, p.number_of_returns]);
            self.bytes.extend_from_slice(&p.intensity.to_le_bytes());
            self.header.time_min = self.header.time_min.min(p.time);
            self.header.time_max = self.header.time_max.max(p.time);
        }
        self.header.count += pulses.len() as u64;
        let path = self.file.target().to_path_buf();
        self.file
            .write_all(&self.bytes)
            .map_err(|e| Error::io(path, e))
    }

    /// Writes the final header and renames the file into place.
    pub fn finish(mut self) -> Result<u64> {
        let path = self.file.target().to_path_buf();
        if self.header.count == 0 {
            self.header.time_min = 0.0;
            self.header.time_max = 0.0;
        }
        let w = self.file.writer();
        w.seek(SeekFrom::Start(0))
            .and_then(|_| w.write_all(&encode_header(&self.header)))
            .map_err(|e| Error::io(&path, e))?;
        self.file.commit()?;
        Ok(self.header.count)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::observations::tests::sample;
    use proptest::prelude::*;

    fn write(path: &Path, pulses: &[Pulse]) {
        let mut w = BinaryWriter::create(path).unwrap();
        w.write(pulses).unwrap();
        w.finish().unwrap();
    }

    #[test]
    fn truncated_file_is_an_error_naming_the_counts() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.obs");
        write(&p, &sample(100));
        let bytes = std::fs::read(&p).unwrap();
        std::fs::write(&p, &bytes[..bytes.len() - 5]).unwrap();
        let err = BinaryReader::open(&p).err().unwrap().to_string();
        assert!(
            err.contains("100 records") && err.contains("truncated"),
            "{err}"
        );
    }

    #[test]
    fn bad_record_names_record_and_field() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("n.obs");
        let mut pulses = sample(10);
        pulses[6].range = f64::NAN;
        write(&p, &pulses);
        let mut r = BinaryReader::open(&p).unwrap();
        let err = r.read_chunk(&mut Vec::new(), 100).unwrap_err().to_string();
        assert!(err.contains("record 7") && err.contains("'range'"), "{err}");
    }

    #[test]
    fn empty_file_round_trips() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("e.obs");
        write(&p, &[]);
        let mut r = BinaryReader::open(&p).unwrap();
        assert_eq!(r.header().count, 0);
        assert_eq!(r.read_chunk(&mut Vec::new(), 100).unwrap(), 0);
    }

    proptest! {
        #[test]
        fn any_bytes_give_ok_or_err_never_a_panic(tail in proptest::collection::vec(any::<u8>(), 0..400), keep_header in any::<bool>()) {
            let dir = tempfile::tempdir().unwrap();
            let p = dir.path().join("f.obs");
            let mut bytes = if keep_header { encode_header(&BinaryHeader { count: (tail.len() / RECORD_SIZE) as u64, time_min: 0.0, time_max: 1.0 }) } else { Vec::new() };
            bytes.extend_from_slice(&tail);
            std::fs::write(&p, &bytes).unwrap();
            if let Ok(mut r) = BinaryReader::open(&p) {
                let mut out = Vec::new();
                while let Ok(n) = r.read_chunk(&mut out, 3) { if n == 0 { break; } }
            }
        }
    }
}
