//! LAS 1.4 / LAZ point cloud output (point format 6) with named float32 extra dimensions and a
//! WKT CRS, plus a header reader for `rigor info` and a point reader for verification.
//!
//! The `las` crate owns the header, the VLRs, the final header rewrite and LAZ compression.
//! Two things are done by hand, on purpose:
//!
//! - **Extra-bytes descriptors.** The crate has no typed extra-bytes API: it only knows how many
//!   extra bytes a record has. Readers (laspy, PDAL, CloudCompare) need the LAS 1.4 Extra Bytes
//!   VLR (`LASF_Spec`/4, one 192-byte descriptor per field, R15 Table 24) to see named
//!   dimensions, so `extra_bytes_vlr` writes those descriptors and `parse_extra_bytes` reads
//!   them back.
//! - **Point records.** `las::Point` carries `extra_bytes: Vec<u8>` (an allocation per point) and
//!   goes through a generic field-by-field encoder, and even the crate's bulk path
//!   (`Writer::write_points`) decodes every record again for the header statistics. The writer
//!   encodes the fixed 30-byte format-6 record and its extra bytes into a reused slab and keeps
//!   the statistics itself. Uncompressed slabs go straight to the file after the header and VLRs
//!   the crate wrote; LAZ slabs go to the crate's writer, which compresses them. Either way the
//!   final header is the crate's raw header with our counts and bounds.
//!
//! Output goes to a temporary file beside the target and is renamed into place by
//! [`LasWriter::finish`]; a writer dropped unfinished removes it, so a failed run never leaves a
//! half-written point cloud under the requested name.

use std::fs::File;
use std::io::{BufWriter, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use las::point::Format;
use las::{Builder, Transform, Vector, Version, Vlr};

use super::writeback::Writeback;
use crate::crs::Crs;
use crate::crs::geotiff::GeoKeys;
use crate::{Error, Result};

/// Bytes of a format-6 record before the extra bytes.
const FORMAT6_LEN: usize = 30;
/// Points encoded before a slab goes to the file.
const SLAB_POINTS: usize = 65_536;
/// Points per LAZ chunk (the laz crate's default, LASzip's too).
pub(crate) const LAZ_CHUNK_POINTS: usize = 50_000;
/// LAZ chunks per slab: laz-rs compresses the whole chunks of a slab in parallel on the rayon
/// pool, so a slab of one chunk (as 65 536 points were) compresses on one core.
pub(crate) const LAZ_CHUNKS_PER_SLAB: usize = 4;
/// LAS 1.4 scan angle unit, degrees.
const SCAN_ANGLE_UNIT_DEG: f64 = 0.006;
/// LAS 1.4 valid scan angle range in units (±180°).
const SCAN_ANGLE_MAX_UNITS: f64 = 30_000.0;
/// Extra Bytes descriptor length (LAS 1.4 R15, Table 24).
const DESCRIPTOR_LEN: usize = 192;
/// Extra Bytes data type for a float32.
const DATA_TYPE_F32: u8 = 9;
/// Extra Bytes data type for a signed 32-bit integer.
const DATA_TYPE_I32: u8 = 6;

/// How an extra dimension is stored ([`LasWriter::create_typed`]); its values are always given
/// to [`LasWriter::write`] as f32.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ExtraType {
    #[default]
    F32,
    /// A signed 32-bit integer, the f32 value truncated toward zero: exact for integers up to
    /// 2²⁴ in magnitude (ids, counts).
    I32,
}

/// One point as written to (and read back from) the point cloud.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct LasPoint {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    /// Seconds, in the trajectory's time base (written as GPS week time, global encoding bit 0
    /// clear).
    pub gps_time: f64,
    pub intensity: u16,
    /// 1..=15; 0 is written as 1.
    pub return_number: u8,
    /// return_number..=15; smaller values are written as `return_number`.
    pub number_of_returns: u8,
    /// LAS 1.4 scan angle, degrees, positive toward the right wing (see [`las_scan_angle_deg`]);
    /// stored in 0.006° units, rounded, clamped to ±180°.
    pub scan_angle_deg: f32,
    /// The strip number.
    pub point_source_id: u16,
    /// ASPRS class; 0 = never classified.
    pub classification: u8,
}

/// ASPRS classes that are measurement noise: 7 (low point) and 18 (high noise, LAS 1.4). A low
/// point under a roof or the ground, or a high one in the air, is no surface: plane extraction
/// and verification leave such points out (their records stay in every file rigor writes).
pub const NOISE_CLASSES: [u8; 2] = [7, 18];

impl LasPoint {
    /// Whether its class is one of the [`NOISE_CLASSES`].
    pub fn is_noise(&self) -> bool {
        NOISE_CLASSES.contains(&self.classification)
    }
}

/// The LAS scan angle field of a beam with MODEL.md's deflection θ (rad): −θ in degrees. LAS 1.4
/// counts counter-clockwise seen from behind the sensor looking along the flight, i.e. positive
/// toward the right wing; MODEL.md's θ is positive toward the left wing (FORMATS.md "Point
/// cloud output"). PDAL's readers.optech gives −14.555° for the first pulse of its sample.csd,
/// whose θ is +14.555°.
#[inline]
pub fn las_scan_angle_deg(beam_angle: f64) -> f32 {
    (-beam_angle.to_degrees()) as f32
}

/// A float32 extra dimension, in metres.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct ExtraDim {
    /// At most 32 ASCII bytes (the descriptor's field size), unique within a file.
    pub name: String,
    /// At most 32 ASCII bytes.
    pub description: String,
}

impl ExtraDim {
    pub fn new(name: impl Into<String>, description: impl Into<String>) -> Self {
        ExtraDim {
            name: name.into(),
            description: description.into(),
        }
    }
}

/// How to write a point cloud.
#[derive(Debug, Clone, PartialEq)]
pub struct LasOptions {
    /// OGC WKT of the output CRS; empty writes no CRS VLR.
    pub crs_wkt: String,
    /// Coordinate offsets (m); choose them from the data so that the i32 range covers the strip.
    pub offset: [f64; 3],
    /// Coordinate scales (m), e.g. 0.001.
    pub scale: [f64; 3],
    pub extra_dims: Vec<ExtraDim>,
    /// Header field, at most 32 bytes (longer is cut).
    pub system_identifier: String,
    /// Header field, at most 32 bytes (longer is cut).
    pub generating_software: String,
}

impl Default for LasOptions {
    fn default() -> Self {
        LasOptions {
            crs_wkt: String::new(),
            offset: [0.0; 3],
            scale: [0.001; 3],
            extra_dims: Vec::new(),
            system_identifier: String::new(),
            generating_software: format!("rigor {}", env!("CARGO_PKG_VERSION")),
        }
    }
}

/// What [`LasWriter::finish`] wrote.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LasSummary {
    pub points: u64,
    /// Bounds of the stored (quantised) coordinates; all zero when no point was written.
    pub min: [f64; 3],
    pub max: [f64; 3],
}

/// What a LAS/LAZ header says.
#[derive(Debug, Clone, PartialEq)]
pub struct LasInfo {
    pub version: (u8, u8),
    pub point_format: u8,
    pub points: u64,
    pub scale: [f64; 3],
    pub offset: [f64; 3],
    pub min: [f64; 3],
    pub max: [f64; 3],
    pub crs_wkt: Option<String>,
    /// The CRS the file declares ([`read_crs`]); `None` when it declares none or
    /// [`LasInfo::crs_error`] says why it could not be read.
    pub crs: Option<Crs>,
    /// Why the declared CRS could not be read (a bad WKT, unsupported GeoTIFF keys, a CRS PROJ
    /// does not know).
    pub crs_error: Option<String>,
    /// Names of the typed extra dimensions, in record order.
    pub extra_dims: Vec<String>,
    pub system_identifier: String,
    pub generating_software: String,
    pub compressed: bool,
}

/// A streaming LAS 1.4 (or LAZ, by a `.laz` file name) point format 6 writer.
pub struct LasWriter {
    path: PathBuf,
    tmp: PathBuf,
    /// `None` once finished.
    backend: Option<Backend>,
    /// Encoded records of the current slab (`slab_points` records long).
    slab: Vec<u8>,
    in_slab: usize,
    slab_points: usize,
    encoder: RecordEncoder,
    stats: Stats,
    /// A slab could not be written: the file is incomplete and `finish` must not rename it.
    failed: bool,
    /// Renamed into place; until then `Drop` removes the temporary file.
    committed: bool,
}

/// Where the encoded slabs go.
enum Backend {
    /// Uncompressed: the crate writes the header and VLRs, the slabs go straight to the file, and
    /// the final header comes from the crate's raw header with our counts and bounds. This skips
    /// `Header::add_point_data`, which decodes every coordinate again and hashes every return
    /// number (about 40 % of the time of writing through `las::Writer`).
    Las {
        file: BufWriter<Writeback>,
        header: Box<las::Header>,
    },
    /// LAZ: the crate writes the header and VLRs (the LASzip one included), the parallel
    /// compressor of [`super::laz_chunks`] takes the slabs, and the final header comes from the
    /// crate's raw header as for LAS. Driving the compressor directly skips `las::Writer`'s
    /// copy of every slab into its point data and its `add_point_data` decoding (about 5 % of
    /// a LAZ run).
    Laz {
        compressor: Box<super::laz_chunks::ParChunkCompressor<BufWriter<Writeback>>>,
        header: Box<las::Header>,
    },
}

/// Header statistics, kept on the stored integers.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Stats {
    pub(crate) points: u64,
    pub(crate) by_return: [u64; 15],
    pub(crate) min: [i32; 3],
    pub(crate) max: [i32; 3],
}

impl Stats {
    pub(crate) const EMPTY: Stats = Stats {
        points: 0,
        by_return: [0; 15],
        min: [i32::MAX; 3],
        max: [i32::MIN; 3],
    };

    /// Puts the final counts and bounds into `raw`: the LAS 1.4 counts, and the legacy ones 0
    /// (formats 6+ are not legacy compatible); the bounds are the stored integers' extremes
    /// as `world(axis, integer)` decodes them (0 without points).
    pub(crate) fn finish_header(
        &self,
        raw: &mut las::raw::Header,
        world: impl Fn(usize, i32) -> f64,
    ) {
        raw.number_of_point_records = 0;
        raw.number_of_points_by_return = [0; 5];
        raw.large_file = Some(las::raw::header::LargeFile {
            number_of_point_records: self.points,
            number_of_points_by_return: self.by_return,
        });
        let (min, max) = if self.points == 0 {
            ([0.0; 3], [0.0; 3])
        } else {
            (
                [0, 1, 2].map(|k| world(k, self.min[k])),
                [0, 1, 2].map(|k| world(k, self.max[k])),
            )
        };
        [raw.min_x, raw.min_y, raw.min_z] = min;
        [raw.max_x, raw.max_y, raw.max_z] = max;
    }

    /// A point; a return number outside 1–15 (0 in a foreign record) counts under none.
    #[inline]
    pub(crate) fn add(&mut self, raw: [i32; 3], return_number: u8) {
        self.points += 1;
        if let Some(n) = self
            .by_return
            .get_mut(usize::from(return_number).wrapping_sub(1))
        {
            *n += 1;
        }
        for (k, &r) in raw.iter().enumerate() {
            self.min[k] = self.min[k].min(r);
            self.max[k] = self.max[k].max(r);
        }
    }

    fn merge(&mut self, o: &Stats) {
        self.points += o.points;
        for (a, b) in self.by_return.iter_mut().zip(o.by_return) {
            *a += b;
        }
        for k in 0..3 {
            self.min[k] = self.min[k].min(o.min[k]);
            self.max[k] = self.max[k].max(o.max[k]);
        }
    }
}

/// Turns points into a [`LasWriter`]'s records on any thread ([`LasWriter::encoder`]), so that
/// the encoding runs beside the computation and the writer only appends bytes
/// ([`LasWriter::write_records`]).
#[derive(Debug, Clone)]
pub struct RecordEncoder {
    record_len: usize,
    extra_count: usize,
    /// Positions of the extra dims stored as i32.
    int_dims: Vec<usize>,
    scale: [f64; 3],
    /// 1 / scale: a multiplication instead of a division per coordinate. It can differ from the
    /// division only at exact rounding ties, so points stay within scale/2 of their input.
    inv_scale: [f64; 3],
    offset: [f64; 3],
}

/// Encoded records with their header statistics, from [`RecordEncoder::push`].
#[derive(Debug, Clone)]
pub struct Records {
    bytes: Vec<u8>,
    stats: Stats,
}

impl Records {
    /// Records encoded so far.
    pub fn len(&self) -> usize {
        self.stats.points as usize
    }

    pub fn is_empty(&self) -> bool {
        self.stats.points == 0
    }
}

impl RecordEncoder {
    /// An empty set of records with room for `n`.
    pub fn records(&self, n: usize) -> Records {
        Records {
            bytes: Vec::with_capacity(n * self.record_len),
            stats: Stats::EMPTY,
        }
    }

    /// Appends one point's record. A coordinate outside the i32 range of the scale and offset
    /// is refused with its axis (0, 1, 2), and `extras` of another length than the extra dims
    /// with 3; nothing is appended then.
    #[inline]
    pub fn push(
        &self,
        to: &mut Records,
        point: &LasPoint,
        extras: &[f32],
    ) -> std::result::Result<(), usize> {
        if extras.len() != self.extra_count {
            return Err(3);
        }
        let start = to.bytes.len();
        to.bytes.resize(start + self.record_len, 0);
        match self.encode(&mut to.bytes[start..], point, extras) {
            Ok((raw, r)) => {
                to.stats.add(raw, r);
                Ok(())
            }
            Err(k) => {
                to.bytes.truncate(start);
                Err(k)
            }
        }
    }

    /// Encodes one record into `record` (`record_len` bytes); returns the stored coordinates
    /// and the return number, or the axis that does not fit.
    #[inline]
    fn encode(
        &self,
        record: &mut [u8],
        point: &LasPoint,
        extras: &[f32],
    ) -> std::result::Result<([i32; 3], u8), usize> {
        let xyz = [point.x, point.y, point.z];
        let mut raw = [0i32; 3];
        for (k, r) in raw.iter_mut().enumerate() {
            *r = round_to_i32((xyz[k] - self.offset[k]) * self.inv_scale[k]).ok_or(k)?;
        }
        let return_number = point.return_number.clamp(1, 15);
        let number_of_returns = point.number_of_returns.clamp(return_number, 15);
        let scan_angle = round_to_i32(
            (f64::from(point.scan_angle_deg) * (1.0 / SCAN_ANGLE_UNIT_DEG))
                .clamp(-SCAN_ANGLE_MAX_UNITS, SCAN_ANGLE_MAX_UNITS),
        )
        .unwrap_or(0) as i16; // NaN → 0

        let (fixed, extra) = record.split_at_mut(FORMAT6_LEN);
        fixed[0..4].copy_from_slice(&raw[0].to_le_bytes());
        fixed[4..8].copy_from_slice(&raw[1].to_le_bytes());
        fixed[8..12].copy_from_slice(&raw[2].to_le_bytes());
        fixed[12..14].copy_from_slice(&point.intensity.to_le_bytes());
        fixed[14] = return_number | (number_of_returns << 4);
        // Classification flags, scanner channel, scan direction, edge of flight line: all 0.
        fixed[15] = 0;
        fixed[16] = point.classification;
        fixed[17] = 0; // user data
        fixed[18..20].copy_from_slice(&scan_angle.to_le_bytes());
        fixed[20..22].copy_from_slice(&point.point_source_id.to_le_bytes());
        fixed[22..30].copy_from_slice(&point.gps_time.to_le_bytes());
        debug_assert_eq!(extras.len(), self.extra_count);
        put_f32s(extra, extras);
        for &i in &self.int_dims {
            let v = extras.get(i).map_or(0, |&v| v as i32);
            extra[4 * i..4 * i + 4].copy_from_slice(&v.to_le_bytes());
        }
        Ok((raw, return_number))
    }
}

impl std::fmt::Debug for LasWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LasWriter")
            .field("path", &self.path)
            .field("tmp", &self.tmp)
            .field("points_written", &self.stats.points)
            .finish_non_exhaustive()
    }
}

impl LasWriter {
    /// Writes to a temporary file beside `path`; `finish` renames it into place.
    pub fn create(path: &Path, options: LasOptions) -> Result<LasWriter> {
        let types = vec![ExtraType::F32; options.extra_dims.len()];
        LasWriter::create_typed(path, options, &types)
    }

    /// [`LasWriter::create`] with a storage type per extra dimension (`types[i]` for
    /// `options.extra_dims[i]`).
    pub fn create_typed(
        path: &Path,
        options: LasOptions,
        types: &[ExtraType],
    ) -> Result<LasWriter> {
        check_options(&options)?;
        if types.len() != options.extra_dims.len() {
            return Err(Error::Internal(format!(
                "LAS writer: {} extra types for {} extra dimensions",
                types.len(),
                options.extra_dims.len()
            )));
        }
        let compressed = path
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| e.eq_ignore_ascii_case("laz"));
        if path.file_name().is_none() {
            return Err(Error::file(path, "not a file name"));
        }

        let mut format = Format::new(6).map_err(|e| internal("point format 6", e))?;
        format.extra_bytes = (4 * options.extra_dims.len()) as u16;
        format.is_compressed = compressed;
        let header = build_header(&options, format, types)?;
        let record_len = usize::from(format.len());
        debug_assert_eq!(record_len, FORMAT6_LEN + 4 * options.extra_dims.len());

        let (tmp, file) = super::temps::create(path, false)?;
        let file = BufWriter::with_capacity(1 << 20, Writeback::new(file));
        let backend = if compressed {
            start_laz(file, header)
        } else {
            start_las(file, header)
        };
        let slab_points = if compressed {
            LAZ_CHUNK_POINTS * LAZ_CHUNKS_PER_SLAB
        } else {
            SLAB_POINTS
        };
        let backend = backend.map_err(|e| {
            super::temps::discard(&tmp);
            las_write_err(&tmp, e)
        })?;
        Ok(LasWriter {
            path: path.to_path_buf(),
            tmp,
            backend: Some(backend),
            slab: vec![0; slab_points * record_len],
            in_slab: 0,
            slab_points,
            encoder: RecordEncoder {
                record_len,
                extra_count: options.extra_dims.len(),
                int_dims: (0..types.len())
                    .filter(|&i| types[i] == ExtraType::I32)
                    .collect(),
                scale: options.scale,
                inv_scale: options.scale.map(|s| 1.0 / s),
                offset: options.offset,
            },
            stats: Stats::EMPTY,
            failed: false,
            committed: false,
        })
    }

    /// `extras.len()` must equal the number of extra dims, in their order. A coordinate that does
    /// not fit the i32 range with the scale and offset is an error naming the point and the
    /// coordinate; the point is then not written.
    #[inline]
    pub fn write(&mut self, point: &LasPoint, extras: &[f32]) -> Result<()> {
        self.check_extras(extras.len())?;
        let len = self.encoder.record_len;
        let start = self.in_slab * len;
        let record = &mut self.slab[start..start + len];
        let (raw, return_number) = self
            .encoder
            .encode(record, point, extras)
            .map_err(|k| self.range_error(k, [point.x, point.y, point.z][k]))?;
        self.stats.add(raw, return_number);
        self.in_slab += 1;
        if self.in_slab == self.slab_points {
            self.flush_slab()?;
        }
        Ok(())
    }

    /// An encoder of this file's records, for [`LasWriter::write_records`].
    pub fn encoder(&self) -> RecordEncoder {
        self.encoder.clone()
    }

    /// Appends records encoded by this writer's [`encoder`](Self::encoder), in order.
    pub fn write_records(&mut self, records: &Records) -> Result<()> {
        let len = self.encoder.record_len;
        let mut bytes = records.bytes.as_slice();
        // Uncompressed, an empty slab has nothing to keep in order with: the bytes go straight
        // to the file (the slab exists for LAZ's whole chunks).
        if self.in_slab == 0
            && let Some(Backend::Las { file, .. }) = self.backend.as_mut()
        {
            let written = file.write_all(bytes).map_err(|e| Error::io(&self.tmp, e));
            self.failed |= written.is_err();
            written?;
            self.stats.merge(&records.stats);
            return Ok(());
        }
        while !bytes.is_empty() {
            let room = (self.slab_points - self.in_slab) * len;
            let take = room.min(bytes.len());
            let start = self.in_slab * len;
            self.slab[start..start + take].copy_from_slice(&bytes[..take]);
            self.in_slab += take / len;
            bytes = &bytes[take..];
            if self.in_slab == self.slab_points {
                self.flush_slab()?;
            }
        }
        self.stats.merge(&records.stats);
        Ok(())
    }

    fn check_extras(&self, given: usize) -> Result<()> {
        if given == self.encoder.extra_count {
            return Ok(());
        }
        Err(Error::Internal(format!(
            "LAS writer for {}: {given} extra values given, {} extra dimensions declared",
            self.path.display(),
            self.encoder.extra_count
        )))
    }

    /// Points accepted so far.
    pub fn points_written(&self) -> u64 {
        self.stats.points
    }

    /// Writes the remaining points, the final header (counts, bounds) and the LAZ chunk table,
    /// syncs, then renames the temporary file to the target path. On any error (including an
    /// earlier failed `write`) the temporary file is removed and the target left untouched.
    pub fn finish(mut self) -> Result<LasSummary> {
        self.flush_slab()?;
        if self.failed {
            return Err(Error::file(
                &self.path,
                "not written: an earlier write to the temporary file failed",
            ));
        }
        let tmp = self.tmp.clone();
        let file = match self.backend.take() {
            None => return Err(Error::Internal("LAS writer already finished".into())),
            Some(Backend::Las { file, header }) => {
                let raw = header.into_raw().map_err(|e| las_write_err(&tmp, e))?;
                let file = file
                    .into_inner()
                    .map_err(|e| Error::io(&tmp, e.into_error()))?
                    .finish()
                    .map_err(|e| Error::io(&tmp, e))?;
                (file, raw)
            }
            Some(Backend::Laz {
                mut compressor,
                header,
            }) => {
                compressor
                    .done()
                    .map_err(|e| las_write_err(&tmp, e.into()))?;
                let raw = header.into_raw().map_err(|e| las_write_err(&tmp, e))?;
                let file = compressor
                    .into_inner()
                    .into_inner()
                    .map_err(|e| Error::io(&tmp, e.into_error()))?
                    .finish()
                    .map_err(|e| Error::io(&tmp, e))?;
                (file, raw)
            }
        };
        let (mut file, mut raw) = file;
        let summary = self.summary();
        self.stats.finish_header(&mut raw, |k, n| self.world(k, n));
        file.seek(SeekFrom::Start(0))
            .map_err(|e| Error::io(&tmp, e))?;
        raw.write_to(&mut file)
            .map_err(|e| las_write_err(&tmp, e))?;
        // As `io::atomic` does: the data is on disk before the name appears.
        file.sync_all().map_err(|e| Error::io(&tmp, e))?;
        drop(file);
        self.committed = true;
        super::temps::commit(&tmp, &self.path)?;
        Ok(summary)
    }

    fn summary(&self) -> LasSummary {
        let s = &self.stats;
        if s.points == 0 {
            return LasSummary {
                points: 0,
                min: [0.0; 3],
                max: [0.0; 3],
            };
        }
        LasSummary {
            points: s.points,
            min: [0, 1, 2].map(|k| self.world(k, s.min[k])),
            max: [0, 1, 2].map(|k| self.world(k, s.max[k])),
        }
    }

    /// A stored integer of axis `k` in the CRS: the crate's own decoding formula, so that
    /// readers get exactly these values back.
    fn world(&self, k: usize, n: i32) -> f64 {
        self.encoder.scale[k] * f64::from(n) + self.encoder.offset[k]
    }

    fn flush_slab(&mut self) -> Result<()> {
        if self.in_slab == 0 {
            return Ok(());
        }
        let bytes = &self.slab[..self.in_slab * self.encoder.record_len];
        self.in_slab = 0;
        let result = match self.backend.as_mut() {
            None => Err(Error::Internal("LAS writer already finished".into())),
            Some(Backend::Las { file, .. }) => {
                file.write_all(bytes).map_err(|e| Error::io(&self.tmp, e))
            }
            Some(Backend::Laz { compressor, .. }) => compressor
                .compress_many(bytes)
                .map_err(|e| Error::io(&self.tmp, e)),
        };
        self.failed |= result.is_err();
        result
    }

    fn range_error(&self, k: usize, value: f64) -> Error {
        let axis = ["x", "y", "z"][k];
        if value.is_nan() {
            return Error::record(
                &self.path,
                self.stats.points + 1,
                axis,
                "the coordinate is not a number: the output CRS has no coordinates for this \
                 point (PROJ could not transform it, e.g. outside the projection's domain)",
            );
        }
        let (s, o) = (self.encoder.scale[k], self.encoder.offset[k]);
        let lo = o + s * f64::from(i32::MIN);
        let hi = o + s * f64::from(i32::MAX);
        Error::record(
            &self.path,
            self.stats.points + 1,
            axis,
            format!(
                "coordinate {value} m does not fit a LAS coordinate with scale {s} and offset {o} \
                 (representable: {lo:.3} to {hi:.3} m): either an input value that produced \
                 this point is implausible, or the data span more than the scale allows (then \
                 choose the offset from the data or a coarser scale)"
            ),
        )
    }
}

impl Drop for LasWriter {
    /// Not finished: the temporary file is removed and the target is left untouched.
    fn drop(&mut self) {
        if !self.committed {
            super::temps::discard(&self.tmp);
        }
    }
}

/// Writes the header and VLRs (with the LASzip VLR) through the crate, then starts the
/// parallel compressor after them.
fn start_laz(mut file: BufWriter<Writeback>, mut header: las::Header) -> las::Result<Backend> {
    header.clear();
    header.add_laz_vlr()?;
    header.write_to(&mut file)?;
    let compressor = super::laz_chunks::ParChunkCompressor::new(file, header.laz_vlr()?)?;
    Ok(Backend::Laz {
        compressor: Box::new(compressor),
        header: Box::new(header),
    })
}

/// Writes the header and VLRs through the crate, for the uncompressed backend.
fn start_las(mut file: BufWriter<Writeback>, mut header: las::Header) -> las::Result<Backend> {
    header.clear();
    header.write_to(&mut file)?;
    let at = file.stream_position()?;
    let expected = header.clone().into_raw()?.offset_to_point_data;
    if at != u64::from(expected) {
        return Err(las::Error::Io(std::io::Error::other(format!(
            "header and VLRs end at byte {at}, the header says {expected}"
        ))));
    }
    Ok(Backend::Las {
        file,
        header: Box::new(header),
    })
}

/// `v` rounded half away from zero (as `f64::round`), when it fits an i32; `None` also for NaN.
/// Avoids the libm `round` call (baseline x86-64 has no rounding instruction), which took a
/// tenth of the writing time.
#[inline]
/// Whether `value` fits a LAS coordinate of `scale` and `offset` (as [`LasWriter::write`]
/// stores it).
pub fn representable(value: f64, scale: f64, offset: f64) -> bool {
    round_to_i32((value - offset) * (1.0 / scale)).is_some()
}

fn round_to_i32(v: f64) -> Option<i32> {
    if !(v > -2_147_483_648.5 && v < 2_147_483_647.5) {
        return None;
    }
    let t = v as i64; // truncates toward zero
    let f = v - t as f64; // exact
    Some((t + i64::from(f >= 0.5) - i64::from(f <= -0.5)) as i32)
}

/// Little-endian `values` into `dst` (4 bytes each). A plain loop becomes a libc `memcpy` call
/// for a handful of bytes, about a tenth of the writing time; fixed counts compile to a few moves.
#[inline]
fn put_f32s(dst: &mut [u8], values: &[f32]) {
    #[inline(always)]
    fn fixed<const N: usize>(dst: &mut [u8], values: &[f32]) {
        let values: &[f32; N] = values.try_into().expect("N values");
        for (d, v) in dst[..4 * N].chunks_exact_mut(4).zip(values) {
            d.copy_from_slice(&v.to_le_bytes());
        }
    }
    match values.len() {
        0 => {}
        5 => fixed::<5>(dst, values),
        6 => fixed::<6>(dst, values),
        7 => fixed::<7>(dst, values),
        _ => {
            for (d, v) in dst.chunks_exact_mut(4).zip(values) {
                d.copy_from_slice(&v.to_le_bytes());
            }
        }
    }
}

fn check_options(options: &LasOptions) -> Result<()> {
    for (k, (&s, &o)) in options.scale.iter().zip(&options.offset).enumerate() {
        if !(s.is_finite() && s > 0.0 && o.is_finite()) {
            return Err(Error::Internal(format!(
                "LAS {} scale {s} / offset {o}: the scale must be positive and both finite",
                ["x", "y", "z"][k]
            )));
        }
    }
    for (i, dim) in options.extra_dims.iter().enumerate() {
        let ok = |s: &str| s.is_ascii() && s.len() <= 32 && !s.contains('\0');
        if dim.name.is_empty() || !ok(&dim.name) || !ok(&dim.description) {
            return Err(Error::Internal(format!(
                "LAS extra dimension '{}' ('{}'): name and description must be ASCII, at most \
                 32 bytes, and the name non-empty",
                dim.name, dim.description
            )));
        }
        if options.extra_dims[..i].iter().any(|d| d.name == dim.name) {
            return Err(Error::Internal(format!(
                "LAS extra dimension '{}' declared twice",
                dim.name
            )));
        }
    }
    if options.crs_wkt.len() >= usize::from(u16::MAX) {
        // It would need an EVLR after the points, which the uncompressed path does not write.
        return Err(Error::Internal(format!(
            "CRS WKT of {} bytes: longer than a LAS VLR holds",
            options.crs_wkt.len()
        )));
    }
    if options.extra_dims.len() * 4 > usize::from(u16::MAX) - FORMAT6_LEN {
        return Err(Error::Internal("too many LAS extra dimensions".into()));
    }
    Ok(())
}

fn build_header(options: &LasOptions, format: Format, types: &[ExtraType]) -> Result<las::Header> {
    // Going through a raw header is the crate's only way to set the creation date without a
    // chrono dependency of our own.
    let (year, day) = today_utc();
    let raw = las::raw::Header {
        file_creation_year: year,
        file_creation_day_of_year: day,
        ..Default::default()
    };
    let mut builder = Builder::new(raw).map_err(|e| internal("LAS header", e))?;
    builder.version = Version::new(1, 4);
    builder.point_format = format;
    builder.system_identifier = cut32(&options.system_identifier);
    builder.generating_software = cut32(&options.generating_software);
    let t = |k: usize| Transform {
        scale: options.scale[k],
        offset: options.offset[k],
    };
    builder.transforms = Vector {
        x: t(0),
        y: t(1),
        z: t(2),
    };
    // LAS 1.4 requires global-encoding bit 4 (WKT) for formats 6+; the crate also forces it for
    // extended formats. GPS time type stays "week time" (bit 0 clear): trajectory time bases
    // (SBET) are seconds of the week.
    builder.has_wkt_crs = true;
    if !options.crs_wkt.is_empty() {
        let mut data = options.crs_wkt.as_bytes().to_vec();
        data.push(0);
        builder.vlrs.push(Vlr {
            user_id: "LASF_Projection".into(),
            record_id: 2112,
            description: "OGC Transformation Record".into(),
            data,
        });
    }
    if !options.extra_dims.is_empty() {
        builder
            .vlrs
            .push(extra_bytes_vlr(&options.extra_dims, types));
    }
    builder.into_header().map_err(|e| internal("LAS header", e))
}

/// The Extra Bytes VLR: one 192-byte descriptor per float32 or int32 field (LAS 1.4 R15,
/// Table 24).
fn extra_bytes_vlr(dims: &[ExtraDim], types: &[ExtraType]) -> Vlr {
    let mut data = vec![0u8; DESCRIPTOR_LEN * dims.len()];
    for ((d, dim), t) in data.chunks_exact_mut(DESCRIPTOR_LEN).zip(dims).zip(types) {
        // 0..2 reserved; 3 options = 0: no no_data, min, max, scale or offset.
        d[2] = match t {
            ExtraType::F32 => DATA_TYPE_F32,
            ExtraType::I32 => DATA_TYPE_I32,
        };
        d[4..4 + dim.name.len()].copy_from_slice(dim.name.as_bytes());
        d[160..160 + dim.description.len()].copy_from_slice(dim.description.as_bytes());
    }
    Vlr {
        user_id: "LASF_Spec".into(),
        record_id: 4,
        description: "Extra Bytes Record".into(),
        data,
    }
}

/// One typed extra dimension as its descriptor says.
struct ExtraField {
    name: String,
    data_type: u8,
    offset: usize,
    scale: Option<f64>,
    add: Option<f64>,
}

/// Bytes per point of an Extra Bytes field (LAS 1.4 R15 Table 24): `options` for an untyped
/// field, the type's size, LAS 1.4 R13's deprecated arrays (11–30) two or three of their base
/// type; `None` for codes LAS does not define.
pub(crate) fn extra_field_size(data_type: u8, options: u8) -> Option<usize> {
    match data_type {
        0 => Some(usize::from(options)),
        1 | 2 => Some(1),
        3 | 4 => Some(2),
        5 | 6 | 9 => Some(4),
        7 | 8 | 10 => Some(8),
        11..=30 => {
            let base = (data_type - 11) % 10 + 1;
            let count = if data_type <= 20 { 2 } else { 3 };
            extra_field_size(base, 0).map(|s| s * count)
        }
        _ => None,
    }
}

/// Reads the Extra Bytes descriptors; untyped (data type 0) fields are skipped but their bytes
/// counted, so the offsets of the typed fields stay right.
fn parse_extra_bytes(header: &las::Header) -> Vec<ExtraField> {
    let Some(vlr) = header
        .all_vlrs()
        .find(|v| v.user_id == "LASF_Spec" && v.record_id == 4)
    else {
        return Vec::new();
    };
    let f64_at =
        |d: &[u8], at: usize| f64::from_le_bytes(d[at..at + 8].try_into().expect("8 bytes"));
    let mut fields = Vec::new();
    let mut offset = 0;
    // Descriptors beyond the record's extra bytes describe nothing that is there.
    let room = usize::from(header.point_format().extra_bytes);
    for d in vlr.data.chunks_exact(DESCRIPTOR_LEN) {
        let (data_type, options) = (d[2], d[3]);
        // Deprecated array types are counted; unknown codes leave the layout unknowable.
        let Some(size) = extra_field_size(data_type, options) else {
            break;
        };
        if offset + size > room {
            break;
        }
        if (1..=10).contains(&data_type) {
            fields.push(ExtraField {
                name: c_string(&d[4..36]),
                data_type,
                offset,
                scale: (options & 8 != 0).then(|| f64_at(d, 112)),
                add: (options & 16 != 0).then(|| f64_at(d, 136)),
            });
        }
        offset += size;
    }
    fields
}

impl ExtraField {
    fn value(&self, bytes: &[u8]) -> f32 {
        let b = &bytes[self.offset..];
        let raw = match self.data_type {
            1 => f64::from(b[0]),
            2 => f64::from(b[0] as i8),
            3 => f64::from(u16::from_le_bytes([b[0], b[1]])),
            4 => f64::from(i16::from_le_bytes([b[0], b[1]])),
            5 => f64::from(u32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            6 => f64::from(i32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            // Exact for float32, the common case; scaled or offset values go through f64.
            9 if self.scale.is_none() && self.add.is_none() => {
                return f32::from_le_bytes([b[0], b[1], b[2], b[3]]);
            }
            9 => f64::from(f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
            7 => u64::from_le_bytes(b[..8].try_into().expect("8 bytes")) as f64,
            8 => i64::from_le_bytes(b[..8].try_into().expect("8 bytes")) as f64,
            _ => f64::from_le_bytes(b[..8].try_into().expect("8 bytes")),
        };
        (raw * self.scale.unwrap_or(1.0) + self.add.unwrap_or(0.0)) as f32
    }
}

/// What a LAS/LAZ header says, without reading the points.
pub fn read_info(path: &Path) -> Result<LasInfo> {
    super::las_bounds::check(path)?;
    let file = File::open(path).map_err(|e| Error::io(path, e))?;
    let mut read = std::io::BufReader::new(file);
    // The raw header has the version as stored (the crate's `Header` may upgrade it).
    let raw = las::raw::Header::read_from(&mut read).map_err(|e| las_read_err(path, e))?;
    read.seek(SeekFrom::Start(0))
        .map_err(|e| Error::io(path, e))?;
    let header = las::Header::new(&mut read).map_err(|e| las_read_err(path, e))?;
    let t = header.transforms();
    let b = header.bounds();
    let format = header.point_format();
    let (crs, crs_error) = match crs_of(&header) {
        Ok(c) => (c, None),
        Err(e) => (None, Some(e)),
    };
    Ok(LasInfo {
        version: (raw.version.major, raw.version.minor),
        point_format: format.to_u8().map_err(|e| las_read_err(path, e))?,
        points: header.number_of_points(),
        scale: [t.x.scale, t.y.scale, t.z.scale],
        offset: [t.x.offset, t.y.offset, t.z.offset],
        min: [b.min.x, b.min.y, b.min.z],
        max: [b.max.x, b.max.y, b.max.z],
        crs_wkt: header.get_wkt_crs_bytes().map(c_string),
        crs,
        crs_error,
        extra_dims: parse_extra_bytes(&header)
            .into_iter()
            .map(|f| f.name)
            .collect(),
        system_identifier: header.system_identifier().to_string(),
        generating_software: header.generating_software().to_string(),
        compressed: format.is_compressed,
    })
}

/// The CRS a LAS/LAZ file declares (FORMATS.md "Delivered points"): its WKT record
/// (LASF_Projection 2112) when it has one, else its GeoTIFF keys (LASF_Projection 34735
/// GeoKeyDirectoryTag with 34736 doubles and 34737 ASCII, [`crate::crs::geotiff`]), as LAS 1.0–1.3
/// files and legacy point formats carry it. `Ok(None)`: the file declares no CRS; an error
/// (bad input) when it declares one rigor cannot read.
pub fn read_crs(path: &Path) -> Result<Option<Crs>> {
    super::las_bounds::check(path)?;
    let file = File::open(path).map_err(|e| Error::io(path, e))?;
    let header =
        las::Header::new(std::io::BufReader::new(file)).map_err(|e| las_read_err(path, e))?;
    crs_of(&header).map_err(|e| Error::file(path, e))
}

/// [`read_crs`] of a header already read; the message says which record is unreadable.
pub fn crs_of(header: &las::Header) -> std::result::Result<Option<Crs>, String> {
    let record = |id: u16| {
        header
            .all_vlrs()
            .find(|v| v.user_id.eq_ignore_ascii_case("LASF_Projection") && v.record_id == id)
            .map(|v| v.data.as_slice())
    };
    if let Some(w) = record(2112) {
        let wkt = c_string(w);
        if !wkt.trim().is_empty() {
            return wkt
                .parse::<Crs>()
                .map(Some)
                .map_err(|e| format!("its WKT record (LASF_Projection 2112): {e}"));
        }
    }
    let Some(directory) = record(34735) else {
        return Ok(None);
    };
    let keys = GeoKeys::parse(directory, record(34736), record(34737))
        .map_err(|e| format!("its GeoTIFF keys (LASF_Projection 34735): {e}"))?;
    keys.crs().map_err(|e| {
        format!(
            "its GeoTIFF keys (LASF_Projection 34735{}): {e}",
            keys.citation()
                .map(|c| format!(", citation \"{c}\""))
                .unwrap_or_default()
        )
    })
}

/// Opens a LAS/LAZ reader once its layout is checked against the file's size
/// ([`super::las_bounds`]).
pub fn open_reader(path: &Path) -> Result<las::Reader> {
    super::las_bounds::check(path)?;
    guarded_read(path, || las::Reader::from_path(path))
}

/// Up to `n` points from `reader`, a panic of its LAZ decompressor included as bad input
/// ([`guarded_read`]).
pub fn read_points_from(reader: &mut las::Reader, path: &Path, n: u64) -> Result<las::PointData> {
    guarded_read(path, || reader.read_points(n))
}

/// Runs a read of `path` through the `las` crate, its errors as bad input. laz-rs indexes its
/// decoding tables with decoded values and panics where a corrupt chunk takes them out of
/// range (found by the `tpu` fuzz target); that panic, too, becomes bad input naming the file,
/// and the reader is not used again.
pub fn guarded_read<T>(path: &Path, read: impl FnOnce() -> las::Result<T>) -> Result<T> {
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(read)) {
        Ok(r) => r.map_err(|e| las_read_err(path, e)),
        Err(_) => Err(Error::file(
            path,
            "its compressed points are corrupt: the LAZ decompressor failed on them",
        )),
    }
}

/// Whether a panic at `at` came from inside laz-rs (the panics [`guarded_read`] turns into bad
/// input), for panic hooks that keep those quiet.
pub fn panicked_in_laz(at: &std::panic::Location<'_>) -> bool {
    at.file().contains("/laz-")
}

/// Reads all points back (tests and verification). The second vector holds, per point, the
/// typed extra dimensions in the order of [`LasInfo::extra_dims`], as f32.
pub fn read_points(path: &Path) -> Result<(Vec<LasPoint>, Vec<Vec<f32>>)> {
    // A LAZ's count is not bounded by its size: reserve a bounded part, grow past it.
    let n = usize::try_from(read_info(path)?.points)
        .unwrap_or(0)
        .min(1 << 20);
    let (mut points, mut extras) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for_each_point(path, |_, p, e| {
        points.push(*p);
        extras.push(e.to_vec());
        Ok(())
    })?;
    Ok((points, extras))
}

/// Points per read from a LAS/LAZ file: four LAZ chunks, which the `las` crate's reader
/// (laz-rs, `laz-parallel`) decompresses in parallel on the rayon pool; 65 536 points were
/// barely more than one chunk, so LAZ reading ran on one core.
pub const READ_POINTS: u64 = 4 * LAZ_CHUNK_POINTS as u64;

/// Calls `f(record, point, extras)` for every point in file order (`record` 1-based, extras as
/// in [`read_points`]), decoding [`READ_POINTS`] points at a time: memory does not grow with the
/// file.
pub fn for_each_point(
    path: &Path,
    mut f: impl FnMut(u64, &LasPoint, &[f32]) -> Result<()>,
) -> Result<()> {
    let mut chunks = PointChunks::open(path)?;
    let dims = chunks.dims();
    let (mut points, mut extras) = (Vec::new(), Vec::new());
    while chunks.next_chunk(READ_POINTS, &mut points, &mut extras)? > 0 {
        let first = chunks.record() - points.len() as u64;
        for (k, p) in points.iter().enumerate() {
            f(first + k as u64 + 1, p, &extras[k * dims..(k + 1) * dims])?;
        }
    }
    Ok(())
}

/// A LAS/LAZ file read in chunks of points, in file order, each point decoded and checked as
/// [`for_each_point`] does: memory is one chunk's.
pub struct PointChunks {
    path: std::path::PathBuf,
    reader: las::Reader,
    fields: Vec<ExtraField>,
    record: u64,
}

impl PointChunks {
    pub fn open(path: &Path) -> Result<PointChunks> {
        let reader = open_reader(path)?;
        let fields = parse_extra_bytes(reader.header());
        Ok(PointChunks {
            path: path.to_path_buf(),
            reader,
            fields,
            record: 0,
        })
    }

    /// Typed extra dimensions per point ([`LasInfo::extra_dims`]).
    pub fn dims(&self) -> usize {
        self.fields.len()
    }

    /// Points read so far.
    pub fn record(&self) -> u64 {
        self.record
    }

    /// Replaces `points` with up to `n` more points and `extras` with their extra dimensions
    /// ([`PointChunks::dims`] per point, as f32); returns how many (0: the end).
    pub fn next_chunk(
        &mut self,
        n: u64,
        points: &mut Vec<LasPoint>,
        extras: &mut Vec<f32>,
    ) -> Result<usize> {
        crate::cancel::check()?;
        points.clear();
        extras.clear();
        let path = &self.path;
        let data = read_points_from(&mut self.reader, path, n)?;
        for p in data.points() {
            self.record += 1;
            let p = p.map_err(|e| Error::record(path, self.record, "point", e.to_string()))?;
            points.push(LasPoint {
                x: p.x,
                y: p.y,
                z: p.z,
                gps_time: p.gps_time.unwrap_or(0.0),
                intensity: p.intensity,
                return_number: p.return_number,
                number_of_returns: p.number_of_returns,
                scan_angle_deg: p.scan_angle,
                point_source_id: p.point_source_id,
                classification: u8::from(p.classification),
            });
            extras.extend(self.fields.iter().map(|f| f.value(&p.extra_bytes)));
        }
        Ok(points.len())
    }
}

fn c_string(bytes: &[u8]) -> String {
    let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
    String::from_utf8_lossy(&bytes[..end]).into_owned()
}

/// At most 32 bytes, cut at a character boundary.
fn cut32(s: &str) -> String {
    let mut end = s.len().min(32);
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    s[..end].to_string()
}

/// (year, day of year starting at 1), UTC, for the header's creation date.
fn today_utc() -> (u16, u16) {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs());
    let mut days = secs / 86_400;
    let mut year = 1970u64;
    loop {
        let leap =
            (year.is_multiple_of(4) && !year.is_multiple_of(100)) || year.is_multiple_of(400);
        let len = if leap { 366 } else { 365 };
        if days < len {
            return (year as u16, days as u16 + 1);
        }
        days -= len;
        year += 1;
    }
}

fn internal(what: &str, e: las::Error) -> Error {
    Error::Internal(format!("{what}: {e}"))
}

/// A `las` error while writing `path`: its I/O errors are the user's (disk, permissions),
/// anything else is rigor's.
pub(crate) fn las_write_err(path: &Path, e: las::Error) -> Error {
    match e {
        las::Error::Io(io) => Error::io(path, io),
        other => Error::Internal(format!("writing {}: {other}", path.display())),
    }
}

/// A `las` error while reading `path`: bad input.
pub(crate) fn las_read_err(path: &Path, e: las::Error) -> Error {
    match e {
        las::Error::Io(io) => Error::io(path, io),
        other => Error::file(path, format!("not a readable LAS/LAZ file: {other}")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const EPSG_4978_WKT: &str = r#"GEOCCS["WGS 84",DATUM["WGS_1984",SPHEROID["WGS 84",6378137,298.257223563,AUTHORITY["EPSG","7030"]],AUTHORITY["EPSG","6326"]],PRIMEM["Greenwich",0,AUTHORITY["EPSG","8901"]],UNIT["metre",1,AUTHORITY["EPSG","9001"]],AXIS["Geocentric X",OTHER],AXIS["Geocentric Y",OTHER],AXIS["Geocentric Z",NORTH],AUTHORITY["EPSG","4978"]]"#;
    const DIMS: [&str; 5] = ["sigma_x", "sigma_y", "sigma_z", "total_thu", "total_tvu"];

    fn options(offset: [f64; 3]) -> LasOptions {
        LasOptions {
            crs_wkt: EPSG_4978_WKT.into(),
            offset,
            scale: [0.001; 3],
            extra_dims: DIMS
                .iter()
                .map(|n| ExtraDim::new(*n, format!("{n} (1 sigma), m")))
                .collect(),
            system_identifier: "rigor test".into(),
            generating_software: "rigor io::las tests".into(),
        }
    }

    /// ECEF-like coordinates around a point in Europe, with varied attributes.
    fn sample(i: usize) -> (LasPoint, [f32; 5]) {
        let f = i as f64;
        let point = LasPoint {
            x: 3_900_000.0 + (f * 0.37).sin() * 400.0,
            y: 300_000.0 + f * 0.731,
            z: 5_000_000.0 - (f * 0.11).cos() * 250.0,
            gps_time: 345_600.0 + f * 1e-5,
            intensity: (i * 37 % 65_536) as u16,
            return_number: (i % 4) as u8, // 0 must come out as 1
            number_of_returns: 3,
            scan_angle_deg: -30.0 + (i % 601) as f32 * 0.1,
            point_source_id: 7,
            classification: 0,
        };
        let s = 0.01 + i as f32 * 1e-5;
        (
            point,
            [s, s * 1.5, s * 2.0, s * 2.5, std::f32::consts::PI * s],
        )
    }

    const OFFSET: [f64; 3] = [3_900_000.0, 300_000.0, 5_000_000.0];

    /// Records encoded apart (in blocks, as georef's compute stage does) and appended with
    /// `write_records` give the same file as point-by-point `write`, LAS and LAZ, over more
    /// than one slab; a point off the grid or a wrong extras count is refused by `push`.
    #[test]
    fn encoded_records_write_the_same_file_as_points() {
        let dir = tempfile::tempdir().unwrap();
        let n = 4 * LAZ_CHUNK_POINTS + 12_345;
        for ext in ["las", "laz"] {
            let (a, b) = (
                dir.path().join(format!("a.{ext}")),
                dir.path().join(format!("b.{ext}")),
            );
            let mut w = LasWriter::create(&a, options(OFFSET)).unwrap();
            for i in 0..n {
                let (p, e) = sample(i);
                w.write(&p, &e).unwrap();
            }
            w.finish().unwrap();
            let mut w = LasWriter::create(&b, options(OFFSET)).unwrap();
            let enc = w.encoder();
            for block in (0..n).collect::<Vec<_>>().chunks(16_384) {
                let mut r = enc.records(block.len());
                for &i in block {
                    let (p, e) = sample(i);
                    enc.push(&mut r, &p, &e).unwrap();
                }
                assert_eq!(r.len(), block.len());
                w.write_records(&r).unwrap();
            }
            assert_eq!(w.points_written(), n as u64);
            w.finish().unwrap();
            assert!(
                std::fs::read(&a).unwrap() == std::fs::read(&b).unwrap(),
                "{ext}"
            );
        }
        let w = LasWriter::create(&dir.path().join("c.las"), options(OFFSET)).unwrap();
        let enc = w.encoder();
        let mut r = enc.records(2);
        let (mut p, e) = sample(1);
        p.y = 1e12;
        assert_eq!(enc.push(&mut r, &p, &e), Err(1));
        assert_eq!(enc.push(&mut r, &sample(2).0, &e[..4]), Err(3));
        assert!(r.is_empty());
    }

    fn round_trip(name: &str) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(name);
        let mut writer = LasWriter::create(&path, options(OFFSET)).unwrap();
        let n = 1000;
        let mut min = [f64::INFINITY; 3];
        let mut max = [f64::NEG_INFINITY; 3];
        for i in 0..n {
            let (p, e) = sample(i);
            writer.write(&p, &e).unwrap();
            for (k, v) in [p.x, p.y, p.z].into_iter().enumerate() {
                min[k] = min[k].min(v);
                max[k] = max[k].max(v);
            }
        }
        assert_eq!(writer.points_written(), n as u64);
        assert!(!path.exists(), "target must not exist before finish");
        let summary = writer.finish().unwrap();
        assert_eq!(summary.points, n as u64);
        for k in 0..3 {
            assert!((summary.min[k] - min[k]).abs() <= 0.0005 + 1e-9);
            assert!((summary.max[k] - max[k]).abs() <= 0.0005 + 1e-9);
        }
        let leftovers: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(leftovers.len(), 1, "only the target remains: {leftovers:?}");

        let info = read_info(&path).unwrap();
        assert_eq!(info.version, (1, 4));
        assert_eq!(info.point_format, 6);
        assert_eq!(info.points, n as u64);
        assert_eq!(info.compressed, name.to_lowercase().ends_with(".laz"));
        assert_eq!(info.scale, [0.001; 3]);
        assert_eq!(info.offset, OFFSET);
        assert_eq!(info.min, summary.min);
        assert_eq!(info.max, summary.max);
        assert_eq!(info.crs_wkt.as_deref(), Some(EPSG_4978_WKT));
        assert_eq!(info.extra_dims, DIMS);
        assert_eq!(info.system_identifier, "rigor test");
        assert_eq!(info.generating_software, "rigor io::las tests");

        let (points, extras) = read_points(&path).unwrap();
        assert_eq!(points.len(), n);
        assert_eq!(extras.len(), n);
        for i in 0..n {
            let (p, e) = sample(i);
            let q = points[i];
            assert!((q.x - p.x).abs() <= 0.0005 + 1e-9, "x of point {i}");
            assert!((q.y - p.y).abs() <= 0.0005 + 1e-9, "y of point {i}");
            assert!((q.z - p.z).abs() <= 0.0005 + 1e-9, "z of point {i}");
            assert_eq!(q.gps_time, p.gps_time);
            assert_eq!(q.intensity, p.intensity);
            assert_eq!(q.return_number, p.return_number.max(1));
            assert_eq!(q.number_of_returns, 3);
            assert!((q.scan_angle_deg - p.scan_angle_deg).abs() <= 0.003 + 1e-5);
            assert_eq!(q.point_source_id, 7);
            assert_eq!(q.classification, 0);
            assert_eq!(extras[i], e, "extras of point {i}");
        }
    }

    #[test]
    fn round_trip_las() {
        round_trip("strip.las");
    }

    #[test]
    fn round_trip_laz() {
        round_trip("strip.LAZ");
    }

    #[test]
    fn more_points_than_one_slab() {
        let dir = tempfile::tempdir().unwrap();
        for name in ["big.las", "big.laz"] {
            let path = dir.path().join(name);
            let mut writer = LasWriter::create(&path, options(OFFSET)).unwrap();
            let n = SLAB_POINTS * 2 + 17;
            for i in 0..n {
                let (p, e) = sample(i);
                writer.write(&p, &e).unwrap();
            }
            assert_eq!(writer.finish().unwrap().points, n as u64);
            let (points, extras) = read_points(&path).unwrap();
            assert_eq!(points.len(), n);
            let (p, e) = sample(n - 1);
            assert!((points[n - 1].y - p.y).abs() <= 0.0005 + 1e-9);
            assert_eq!(extras[n - 1], e);
        }
    }

    #[test]
    fn returns_and_scan_angle_limits() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("limits.las");
        let mut writer = LasWriter::create(&path, LasOptions::default()).unwrap();
        let base = LasPoint::default();
        let cases = [
            (0, 0, 200.0, 1, 1, 180.0),
            (5, 2, -200.0, 5, 5, -180.0),
            (15, 15, 0.0031, 15, 15, 0.006),
            (20, 30, -0.0029, 15, 15, 0.0),
        ];
        for &(rn, nr, angle, ..) in &cases {
            let p = LasPoint {
                return_number: rn,
                number_of_returns: nr,
                scan_angle_deg: angle,
                classification: 2,
                ..base
            };
            writer.write(&p, &[]).unwrap();
        }
        writer.finish().unwrap();
        let (points, extras) = read_points(&path).unwrap();
        assert!(extras.iter().all(Vec::is_empty));
        for (q, &(_, _, _, rn, nr, angle)) in points.iter().zip(&cases) {
            assert_eq!((q.return_number, q.number_of_returns), (rn, nr));
            assert!((q.scan_angle_deg - angle).abs() < 1e-4, "{q:?}");
            assert_eq!(q.classification, 2);
        }
        let info = read_info(&path).unwrap();
        assert_eq!(info.crs_wkt, None);
        assert!(info.extra_dims.is_empty());
    }

    #[test]
    fn writer_is_send() {
        // The pipeline hands the writer to its own thread.
        fn send<T: Send>() {}
        send::<LasWriter>();
    }

    #[test]
    fn drop_without_finish_leaves_no_file() {
        let dir = tempfile::tempdir().unwrap();
        for name in ["gone.las", "gone.laz"] {
            let path = dir.path().join(name);
            let mut writer = LasWriter::create(&path, options(OFFSET)).unwrap();
            for i in 0..SLAB_POINTS + 10 {
                let (p, e) = sample(i);
                writer.write(&p, &e).unwrap();
            }
            drop(writer);
        }
        // An existing target is left untouched too.
        let path = dir.path().join("kept.las");
        std::fs::write(&path, b"previous").unwrap();
        let mut writer = LasWriter::create(&path, options(OFFSET)).unwrap();
        writer.write(&sample(0).0, &sample(0).1).unwrap();
        drop(writer);
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(names, ["kept.las"]);
        assert_eq!(std::fs::read(&path).unwrap(), b"previous");
    }

    #[test]
    fn out_of_range_coordinate_is_an_error() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("far.las");
        let mut writer = LasWriter::create(&path, options(OFFSET)).unwrap();
        let (p, e) = sample(0);
        writer.write(&p, &e).unwrap();
        // 3 000 km from the offset: beyond ±2 147 km at 1 mm.
        let far = LasPoint {
            y: OFFSET[1] + 3.0e6,
            ..p
        };
        let err = writer.write(&far, &e).unwrap_err();
        let msg = err.to_string();
        assert!(err.is_bad_input());
        assert!(msg.contains("record 2") && msg.contains("'y'"), "{msg}");
        assert!(
            msg.contains("the data span more than the scale allows"),
            "{msg}"
        );
        let nan = LasPoint { z: f64::NAN, ..p };
        assert!(writer.write(&nan, &e).is_err());
        assert!(writer.write(&p, &e[..4]).is_err(), "wrong extras count");
        assert_eq!(writer.points_written(), 1);
        assert_eq!(writer.finish().unwrap().points, 1);
    }

    #[test]
    fn empty_file_has_zero_bounds() {
        let dir = tempfile::tempdir().unwrap();
        for name in ["empty.las", "empty.laz"] {
            let path = dir.path().join(name);
            let summary = LasWriter::create(&path, options(OFFSET))
                .unwrap()
                .finish()
                .unwrap();
            assert_eq!(summary.points, 0);
            let info = read_info(&path).unwrap();
            assert_eq!((info.points, info.min, info.max), (0, [0.0; 3], [0.0; 3]));
            assert!(read_points(&path).unwrap().0.is_empty());
        }
    }

    #[test]
    fn bad_options_are_rejected() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("bad.las");
        let mut o = options(OFFSET);
        o.scale[2] = 0.0;
        assert!(LasWriter::create(&path, o).is_err());
        let mut o = options(OFFSET);
        o.extra_dims.push(ExtraDim::new("sigma_x", "again"));
        assert!(LasWriter::create(&path, o).is_err());
        let mut o = options(OFFSET);
        o.extra_dims.push(ExtraDim::new("x".repeat(33), ""));
        assert!(LasWriter::create(&path, o).is_err());
        assert!(std::fs::read_dir(dir.path()).unwrap().next().is_none());
    }

    /// This thread's CPU time in seconds (Linux), to tell the writer's cost from time lost to
    /// other processes on a busy machine.
    fn thread_cpu_s() -> Option<f64> {
        let stat = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
        Some(stat.split_whitespace().next()?.parse::<f64>().ok()? * 1e-9)
    }

    /// Writes 5 M points and prints points/s: `cargo test --release -- --ignored --nocapture
    /// write_speed`.
    fn write_speed(name: &str) {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join(name);
        let n = 5_000_000;
        let samples: Vec<_> = (0..1024).map(sample).collect();
        let cpu = thread_cpu_s();
        let start = std::time::Instant::now();
        let mut writer = LasWriter::create(&path, options(OFFSET)).unwrap();
        for i in 0..n {
            let (mut p, e) = samples[i % 1024];
            p.gps_time += i as f64 * 1e-5;
            writer.write(&p, &e).unwrap();
        }
        let written = start.elapsed().as_secs_f64();
        writer.finish().unwrap();
        let secs = start.elapsed().as_secs_f64();
        let cpu = thread_cpu_s().zip(cpu).map_or(f64::NAN, |(b, a)| b - a);
        let size = std::fs::metadata(&path).unwrap().len();
        println!(
            "{name}: {n} points in {secs:.3} s = {:.2} M points/s ({written:.3} s writing, \
             {:.3} s finish incl. fsync); thread CPU {cpu:.3} s = {:.2} M points/s; {:.1} MB",
            n as f64 / secs / 1e6,
            secs - written,
            n as f64 / cpu / 1e6,
            size as f64 / 1e6
        );
    }

    #[test]
    #[ignore]
    fn write_speed_las() {
        write_speed("speed.las");
    }

    #[test]
    #[ignore]
    fn write_speed_laz() {
        write_speed("speed.laz");
    }
}
