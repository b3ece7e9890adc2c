//! LAZ from records already encoded in any extended point format (6–10), compressed on the
//! rayon pool ([`super::laz_chunks::ParChunkCompressor`]).
//!
//! `rigor tpu` keeps each delivered point's record (its attributes, the input's own extra
//! bytes) and only rewrites coordinates and σ, so it hands over bytes, not points; through
//! `las::Writer` those bytes are compressed on one thread. Here the header and VLRs go through
//! the `las` crate, the records through [`super::laz_chunks`] in slabs of whole chunks,
//! and the final header (counts by return, bounds) is computed from the records' stored
//! integers, as [`super::las::LasWriter`] does for its own records. Written by hand because
//! neither crate has a parallel writer for foreign records.

use std::io::{Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use super::las::{LAZ_CHUNK_POINTS, LAZ_CHUNKS_PER_SLAB, Stats, las_write_err};
use crate::{Error, Result};

/// A LAZ writer of raw extended-format records into `W`.
pub struct LazRecordWriter<W: Write + Seek + Send + Sync> {
    path: PathBuf,
    compressor: super::laz_chunks::ParChunkCompressor<W>,
    header: las::Header,
    record_len: usize,
    /// Records waiting for a whole slab.
    pending: Vec<u8>,
    stats: Stats,
}

impl<W: Write + Seek + Send + Sync> LazRecordWriter<W> {
    /// Writes `header` (its point format extended and compressed; its counts and bounds are
    /// replaced at [`LazRecordWriter::finish`]) and the LASzip VLR to `file`; `path` names the
    /// output in messages.
    pub fn new(mut file: W, mut header: las::Header, path: &Path) -> Result<Self> {
        let format = *header.point_format();
        if !format.is_extended || !format.is_compressed {
            return Err(Error::Internal(format!(
                "LAZ record writer: point format {format:?} is not an extended, compressed one"
            )));
        }
        let record_len = usize::from(format.len());
        let start = |file: &mut W, header: &mut las::Header| -> las::Result<laz::LazVlr> {
            header.clear();
            header.add_laz_vlr()?;
            header.write_to(file)?;
            header.laz_vlr()
        };
        let vlr = start(&mut file, &mut header).map_err(|e| las_write_err(path, e))?;
        let compressor = super::laz_chunks::ParChunkCompressor::new(file, vlr)
            .map_err(|e| las_write_err(path, e.into()))?;
        Ok(LazRecordWriter {
            path: path.to_path_buf(),
            compressor,
            header,
            record_len,
            pending: Vec::with_capacity(LAZ_CHUNK_POINTS * LAZ_CHUNKS_PER_SLAB * record_len),
            stats: Stats::EMPTY,
        })
    }

    /// Appends whole records (`record_len` bytes each).
    pub fn write(&mut self, records: &[u8]) -> Result<()> {
        if !records.len().is_multiple_of(self.record_len) {
            return Err(Error::Internal(format!(
                "LAZ record writer: {} bytes are not whole records of {}",
                records.len(),
                self.record_len
            )));
        }
        for r in records.chunks_exact(self.record_len) {
            let xyz = [0, 4, 8].map(|o| i32::from_le_bytes([r[o], r[o + 1], r[o + 2], r[o + 3]]));
            // Formats 6–10: the return number is the low nibble of byte 14.
            self.stats.add(xyz, r[14] & 0x0F);
        }
        self.pending.extend_from_slice(records);
        let slab = LAZ_CHUNK_POINTS * LAZ_CHUNKS_PER_SLAB * self.record_len;
        if self.pending.len() >= slab {
            let whole = self.pending.len() / slab * slab;
            self.compressor
                .compress_many(&self.pending[..whole])
                .map_err(|e| Error::io(&self.path, e))?;
            self.pending.drain(..whole);
        }
        Ok(())
    }

    /// Compresses what is left, writes the chunk table and the final header; returns the file.
    pub fn finish(mut self) -> Result<W> {
        let path = self.path.clone();
        if !self.pending.is_empty() {
            self.compressor
                .compress_many(&self.pending)
                .map_err(|e| Error::io(&path, e))?;
        }
        self.compressor
            .done()
            .map_err(|e| las_write_err(&path, e.into()))?;
        let mut raw = self
            .header
            .clone()
            .into_raw()
            .map_err(|e| las_write_err(&path, e))?;
        let t = self.header.transforms();
        let axis = [t.x, t.y, t.z];
        self.stats.finish_header(&mut raw, |k, n| axis[k].direct(n));
        let mut file = self.compressor.into_inner();
        file.seek(SeekFrom::Start(0))
            .map_err(|e| Error::io(&path, e))?;
        raw.write_to(&mut file)
            .map_err(|e| las_write_err(&path, e))?;
        Ok(file)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Records written here read back as the `las` crate's own writer gives them, with the
    /// same header counts and bounds; more than one slab, and returns numbered 0 to 3.
    #[test]
    fn records_read_back_as_las_writer_writes_them() {
        let d = tempfile::tempdir().unwrap();
        let mut header = las::Builder::from((1, 4));
        header.point_format = las::point::Format::new(6).unwrap();
        header.point_format.is_compressed = true;
        header.transforms = las::Vector {
            x: las::Transform {
                scale: 0.001,
                offset: 500_000.0,
            },
            y: las::Transform {
                scale: 0.001,
                offset: 5_000_000.0,
            },
            z: las::Transform {
                scale: 0.001,
                offset: 0.0,
            },
        };
        let header = header.into_header().unwrap();
        let n = 2 * LAZ_CHUNK_POINTS * LAZ_CHUNKS_PER_SLAB + 1234;
        let points: Vec<las::Point> = (0..n)
            .map(|i| {
                let f = i as f64;
                las::Point {
                    x: 500_000.0 + (f * 0.37) % 900.0,
                    y: 5_000_000.0 + (f * 0.11) % 700.0,
                    z: 400.0 + (f * 0.013).sin() * 20.0,
                    intensity: (i % 4096) as u16,
                    return_number: (i % 4) as u8,
                    number_of_returns: 3,
                    gps_time: Some(1000.0 + f * 1e-5),
                    classification: las::point::Classification::Ground,
                    ..Default::default()
                }
            })
            .collect();
        let want = d.path().join("want.laz");
        let mut w = las::Writer::from_path(&want, header.clone()).unwrap();
        for p in &points {
            w.write_point(p.clone()).unwrap();
        }
        w.close().unwrap();
        let records: Vec<u8> = {
            let mut b = Vec::new();
            for p in &points {
                p.clone()
                    .into_raw(header.transforms())
                    .unwrap()
                    .write_to(&mut b, header.point_format())
                    .unwrap();
            }
            b
        };
        let got = d.path().join("got.laz");
        let file = std::fs::File::create(&got).unwrap();
        let mut w = LazRecordWriter::new(std::io::BufWriter::new(file), header, &got).unwrap();
        for part in records.chunks(30 * 65_536) {
            w.write(part).unwrap();
        }
        w.finish().unwrap().flush().unwrap();
        let (mut a, mut b) = (
            las::Reader::from_path(&want).unwrap(),
            las::Reader::from_path(&got).unwrap(),
        );
        let (ha, hb) = (a.header().clone(), b.header().clone());
        assert_eq!(hb.number_of_points(), n as u64);
        assert_eq!(hb.number_of_points(), ha.number_of_points());
        // Bounds of the stored coordinates (`las::Writer` took them from the unrounded
        // input values, so they agree to the scale).
        let (lo, hi) = (hb.bounds().min, hb.bounds().max);
        let (la, ha_) = (ha.bounds().min, ha.bounds().max);
        for (x, y) in [
            (lo.x, la.x),
            (lo.y, la.y),
            (lo.z, la.z),
            (hi.x, ha_.x),
            (hi.y, ha_.y),
            (hi.z, ha_.z),
        ] {
            assert!((x - y).abs() <= 0.0011, "{x} vs {y}");
        }
        for r in 1..=3 {
            assert_eq!(
                hb.number_of_points_by_return(r),
                ha.number_of_points_by_return(r),
                "return {r}"
            );
        }
        let (pa, pb) = (
            a.read_points(n as u64).unwrap(),
            b.read_points(n as u64).unwrap(),
        );
        assert_eq!(pa.len(), n);
        assert_eq!(pa.raw_bytes(), pb.raw_bytes());
        let decoded: Vec<las::Point> = pb.points().map(|p| p.unwrap()).collect();
        let min_y = decoded.iter().map(|p| p.y).fold(f64::INFINITY, f64::min);
        let max_y = decoded
            .iter()
            .map(|p| p.y)
            .fold(f64::NEG_INFINITY, f64::max);
        assert_eq!((lo.y, hi.y), (min_y, max_y));
    }
}
