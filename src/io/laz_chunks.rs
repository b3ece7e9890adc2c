//! LAZ chunks compressed on the rayon pool, with the extra bytes encoded layer by layer.
//!
//! # Why
//!
//! rigor's points carry σ as five f32 extra bytes, 20 bytes a point. In LAZ 1.4 (point formats
//! 6–10, item `Byte14` version 3) each of those bytes is a layer of its own: its own adaptive
//! arithmetic coder and model, coding the difference from the previous point's byte. laz-rs
//! runs them point by point, cycling through 20 coders and 20 models of 2 KB each, so every
//! symbol meets a model that has left the L1 cache; the low mantissa bytes of a σ are noise,
//! 8 bits a symbol, and their coding was a quarter of a LAZ run's CPU. Here the chunk's extra
//! bytes are kept as the points pass and each layer is coded in one pass at the chunk's end,
//! by `LayerCoder`, a replica of LASzip's coder for 256-symbol models: the same arithmetic,
//! so the same bytes (tests below, against laz-rs, on every path), in ~60 % of the time
//! (50 000 σ points: 6.2–6.8 ms against 10.3–10.9 ms on one core of this 2-core VM). Every
//! other item (the point itself, RGB, NIR, wave packets, version-4 items) is laz-rs's own
//! compressor, and the chunk layout, the chunk table and its offset are laz-rs's too.
//!
//! Where a chunk's points change scanner channel, LASzip switches the extra bytes' models and
//! predictions with it; such a chunk is handed to laz-rs's own extra-bytes compressor, point by
//! point, as before. Written by hand because no crate codes layers one at a time; the parallel
//! driver is laz-rs's `ParLasZipCompressor` with the chunk compressor swapped.
//!
//! One difference from laz-rs, which cannot show in practice: laz-rs propagates a carry
//! within its 8 KB output ring only, so a carry through more than 4 096 output bytes of 0xFF in
//! a row would wrap into stale bytes there; here it reaches the bytes it belongs to.

use std::io::{Seek, SeekFrom, Write};

use laz::laszip::{ChunkTable, ChunkTableEntry};
use laz::record::{LayeredFieldCompressor, LayeredPointRecordCompressor, RecordCompressor};
use laz::{LazItemType, LazVlr};
use rayon::prelude::*;

/// LASzip's adaptive model for 256 symbols, as its encoder uses it (no decoder table).
struct Model {
    distribution: [u32; 256],
    symbol_count: [u32; 256],
    total_count: u32,
    update_cycle: u32,
    symbols_until_update: u32,
}

const LENGTH_SHIFT: u32 = 15;
const MAX_COUNT: u32 = 1 << LENGTH_SHIFT;
const MIN_LENGTH: u32 = 0x0100_0000;

impl Model {
    /// `ArithmeticModel::new(256, …, &[])`: every count 1.
    fn new() -> Model {
        let mut m = Model {
            distribution: [0; 256],
            symbol_count: [1; 256],
            total_count: 0,
            update_cycle: 256,
            symbols_until_update: 0,
        };
        m.update();
        m.symbols_until_update = (256 + 6) >> 1;
        m.update_cycle = (256 + 6) >> 1;
        m
    }

    /// The distribution from the counts, halved past `MAX_COUNT`; the next update later.
    #[cold]
    fn update(&mut self) {
        self.total_count += self.update_cycle;
        if self.total_count > MAX_COUNT {
            self.total_count = 0;
            for c in &mut self.symbol_count {
                *c = (*c + 1) >> 1;
                self.total_count += *c;
            }
        }
        let scale = 0x8000_0000u32 / self.total_count;
        let mut sum = 0u32;
        for (d, c) in self.distribution.iter_mut().zip(&self.symbol_count) {
            *d = (scale * sum) >> (31 - LENGTH_SHIFT);
            sum += *c;
        }
        self.update_cycle = ((5 * self.update_cycle) >> 2).min((256 + 6) << 3);
        self.symbols_until_update = self.update_cycle;
    }
}

/// LASzip's arithmetic encoder into a growing buffer.
struct LayerCoder {
    base: u32,
    length: u32,
    out: Vec<u8>,
}

impl LayerCoder {
    fn new(capacity: usize) -> LayerCoder {
        LayerCoder {
            base: 0,
            length: u32::MAX,
            out: Vec::with_capacity(capacity),
        }
    }

    #[inline]
    fn encode(&mut self, m: &mut Model, symbol: u8) {
        let s = usize::from(symbol);
        let start = self.base;
        if s == 255 {
            let x = m.distribution[s] * (self.length >> LENGTH_SHIFT);
            self.base = self.base.wrapping_add(x);
            self.length -= x;
        } else {
            self.length >>= LENGTH_SHIFT;
            let x = m.distribution[s] * self.length;
            self.base = self.base.wrapping_add(x);
            self.length = m.distribution[s + 1] * self.length - x;
        }
        if start > self.base {
            self.carry();
        }
        self.renormalise();
        m.symbol_count[s] += 1;
        m.symbols_until_update -= 1;
        if m.symbols_until_update == 0 {
            m.update();
        }
    }

    #[inline]
    fn renormalise(&mut self) {
        while self.length < MIN_LENGTH {
            self.out.push((self.base >> 24) as u8);
            self.base <<= 8;
            self.length <<= 8;
        }
    }

    #[cold]
    fn carry(&mut self) {
        for b in self.out.iter_mut().rev() {
            if *b == 0xFF {
                *b = 0;
            } else {
                *b += 1;
                return;
            }
        }
    }

    /// The final bytes, as `ArithmeticEncoder::done`.
    fn finish(mut self) -> Vec<u8> {
        let start = self.base;
        let another_byte = self.length > 2 * MIN_LENGTH;
        if another_byte {
            self.base = self.base.wrapping_add(MIN_LENGTH);
            self.length = MIN_LENGTH >> 1;
        } else {
            self.base = self.base.wrapping_add(MIN_LENGTH >> 1);
            self.length = MIN_LENGTH >> 9;
        }
        if start > self.base {
            self.carry();
        }
        self.renormalise();
        self.out.extend_from_slice(&[0, 0]);
        if another_byte {
            self.out.push(0);
        }
        self.out
    }
}

/// Layer `i` of `count` extra bytes per point in `bytes` (point after point, the first point
/// the prediction of the second): whether any byte changed, and the coded layer.
fn code_layer(bytes: &[u8], count: usize, i: usize) -> (bool, Vec<u8>) {
    let mut column = bytes.iter().skip(i).step_by(count);
    let Some(&first) = column.next() else {
        return (false, Vec::new());
    };
    let mut coder = LayerCoder::new(bytes.len() / count + 16);
    let mut model = Model::new();
    let (mut last, mut changed) = (first, false);
    for &b in column {
        let diff = b.wrapping_sub(last);
        coder.encode(&mut model, diff);
        changed |= diff != 0;
        last = b;
    }
    (changed, coder.finish())
}

/// The extra-bytes field (`Byte14`, version 3) of one chunk: collected as the points pass,
/// coded at the chunk's end.
struct ExtraByteLayers {
    count: usize,
    bytes: Vec<u8>,
    /// Each point's context (scanner channel), for a chunk that changes it.
    contexts: Vec<u8>,
    mixed: bool,
    /// The coded layers, once the chunk is done.
    layers: Vec<(bool, Vec<u8>)>,
    /// laz-rs's own compressor, for a chunk that changes context.
    fallback: Option<laz::las::extra_bytes::v3::LasExtraByteCompressor>,
}

impl ExtraByteLayers {
    fn new(count: usize, points: usize) -> ExtraByteLayers {
        ExtraByteLayers {
            count,
            bytes: Vec::with_capacity(count * points),
            contexts: Vec::with_capacity(points),
            mixed: false,
            layers: Vec::new(),
            fallback: None,
        }
    }
}

impl<W: Write> LayeredFieldCompressor<W> for ExtraByteLayers {
    fn size_of_field(&self) -> usize {
        self.count
    }

    fn init_first_point(
        &mut self,
        dst: &mut W,
        first_point: &[u8],
        context: &mut usize,
    ) -> std::io::Result<()> {
        dst.write_all(first_point)?;
        self.bytes.extend_from_slice(first_point);
        self.contexts.push(*context as u8);
        Ok(())
    }

    fn compress_field_with(
        &mut self,
        current_point: &[u8],
        context: &mut usize,
    ) -> std::io::Result<()> {
        self.bytes.extend_from_slice(current_point);
        self.mixed |= *context != usize::from(self.contexts[0]);
        self.contexts.push(*context as u8);
        Ok(())
    }

    fn write_layers_sizes(&mut self, dst: &mut W) -> std::io::Result<()> {
        if self.mixed {
            let mut laz = laz::las::extra_bytes::v3::LasExtraByteCompressor::new(self.count);
            let mut points = self.bytes.chunks_exact(self.count).zip(&self.contexts);
            if let Some((first, &c)) = points.next() {
                let mut context = usize::from(c);
                LayeredFieldCompressor::<Vec<u8>>::init_first_point(
                    &mut laz,
                    &mut Vec::new(),
                    first,
                    &mut context,
                )?;
            }
            for (point, &c) in points {
                let mut context = usize::from(c);
                LayeredFieldCompressor::<W>::compress_field_with(&mut laz, point, &mut context)?;
            }
            LayeredFieldCompressor::<W>::write_layers_sizes(&mut laz, dst)?;
            self.fallback = Some(laz);
            return Ok(());
        }
        self.layers = (0..self.count)
            .map(|i| code_layer(&self.bytes, self.count, i))
            .collect();
        for (changed, layer) in &self.layers {
            let size = if *changed { layer.len() as u32 } else { 0 };
            dst.write_all(&size.to_le_bytes())?;
        }
        Ok(())
    }

    fn write_layers(&mut self, dst: &mut W) -> std::io::Result<()> {
        if let Some(laz) = &mut self.fallback {
            return LayeredFieldCompressor::<W>::write_layers(laz, dst);
        }
        for (changed, layer) in &self.layers {
            if *changed {
                dst.write_all(layer)?;
            }
        }
        Ok(())
    }
}

/// One chunk of `records` compressed as laz-rs does for `vlr`'s items, the version-3 extra
/// bytes layer by layer.
fn compress_chunk(records: &[u8], vlr: &LazVlr) -> laz::Result<Vec<u8>> {
    let points = records.len() / (vlr.items_size() as usize).max(1);
    let mut out = Vec::with_capacity(records.len() / 2);
    {
        let mut compressor = LayeredPointRecordCompressor::new(&mut out);
        for item in vlr.items() {
            match (item.item_type(), item.version()) {
                (LazItemType::Byte14(n), 3) => {
                    compressor.add_field_compressor(ExtraByteLayers::new(usize::from(n), points))
                }
                _ => compressor.set_fields_from(&vec![*item])?,
            }
        }
        compressor.compress_many(records)?;
        compressor.done()?;
    }
    Ok(out)
}

/// Whether [`ParChunkCompressor`] can take `vlr`: fixed-size chunks of LAS 1.4 items
/// (versions 3 and 4, the layered compressor), as the `las` crate writes point formats 6–10.
fn supported(vlr: &LazVlr) -> bool {
    !vlr.uses_variable_size_chunks()
        && vlr.items_size() > 0
        && vlr.items().iter().all(|i| {
            matches!(i.version(), 3 | 4)
                && matches!(
                    i.item_type(),
                    LazItemType::Point14
                        | LazItemType::RGB14
                        | LazItemType::RGBNIR14
                        | LazItemType::Byte14(_)
                        | LazItemType::WavePacket14
                )
        })
}

/// laz-rs's `ParLasZipCompressor` (fixed-size chunks, compressed on the rayon pool, written in
/// order) with `compress_chunk` for each chunk.
pub struct ParChunkCompressor<W> {
    vlr: LazVlr,
    chunk_table: ChunkTable,
    /// Where the offset to the chunk table goes (the first 8 bytes of the point data).
    table_offset: Option<u64>,
    /// The records of an unfinished chunk.
    rest: Vec<u8>,
    dest: W,
}

impl<W: Write + Seek> ParChunkCompressor<W> {
    /// A compressor writing after the header and VLRs already in `dest`; `vlr` must describe
    /// layered chunks of a fixed size.
    pub fn new(dest: W, vlr: LazVlr) -> laz::Result<Self> {
        if !supported(&vlr) {
            return Err(std::io::Error::other(format!(
                "LAZ chunk compressor: items {:?} are not fixed-size layered chunks",
                vlr.items()
            ))
            .into());
        }
        Ok(ParChunkCompressor {
            vlr,
            chunk_table: ChunkTable::default(),
            table_offset: None,
            rest: Vec::new(),
            dest,
        })
    }

    fn chunk_bytes(&self) -> usize {
        self.vlr.chunk_size() as usize * self.vlr.items_size() as usize
    }

    /// Where the chunk table's offset goes, reserved on the first call (as laz-rs: the current
    /// position is written there, and replaced at [`done`](Self::done)).
    fn reserve_offset(&mut self) -> std::io::Result<u64> {
        if let Some(at) = self.table_offset {
            return Ok(at);
        }
        let at = self.dest.stream_position()?;
        self.dest.write_all(&(at as i64).to_le_bytes())?;
        self.table_offset = Some(at);
        Ok(at)
    }

    /// Compresses `records` in chunks of the chunk size (the last may be shorter) in parallel
    /// and writes them in order.
    fn write_chunks(&mut self, records: &[u8]) -> std::io::Result<()> {
        let chunk = self.chunk_bytes();
        let vlr = &self.vlr;
        let compressed: Vec<Vec<u8>> = records
            .par_chunks(chunk)
            .map(|c| compress_chunk(c, vlr))
            .collect::<laz::Result<_>>()
            .map_err(std::io::Error::other)?;
        for c in compressed {
            self.dest.write_all(&c)?;
            self.chunk_table.push(ChunkTableEntry {
                point_count: u64::from(self.vlr.chunk_size()),
                byte_count: c.len() as u64,
            });
        }
        Ok(())
    }

    /// Appends whole records; whole chunks are compressed now, the rest waits.
    pub fn compress_many(&mut self, points: &[u8]) -> std::io::Result<()> {
        self.reserve_offset()?;
        let chunk = self.chunk_bytes();
        let mut points = points;
        if !self.rest.is_empty() {
            let take = (chunk - self.rest.len()).min(points.len());
            self.rest.extend_from_slice(&points[..take]);
            points = &points[take..];
            if self.rest.len() < chunk {
                return Ok(());
            }
            let full = std::mem::take(&mut self.rest);
            self.write_chunks(&full)?;
        }
        let whole = points.len() / chunk * chunk;
        self.rest.extend_from_slice(&points[whole..]);
        if whole > 0 {
            self.write_chunks(&points[..whole])?;
        }
        Ok(())
    }

    /// Compresses the last chunk, writes the chunk table and its offset.
    pub fn done(&mut self) -> laz::Result<()> {
        let offset_at = self.reserve_offset()?;
        if !self.rest.is_empty() {
            let rest = std::mem::take(&mut self.rest);
            self.write_chunks(&rest)?;
        }
        let table_at = self.dest.stream_position()?;
        self.dest.seek(SeekFrom::Start(offset_at))?;
        self.dest.write_all(&(table_at as i64).to_le_bytes())?;
        self.dest.seek(SeekFrom::Start(table_at))?;
        self.chunk_table.write_to(&mut self.dest, &self.vlr)?;
        Ok(())
    }

    pub fn into_inner(self) -> W {
        self.dest
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use laz::{LazVlrBuilder, ParLasZipCompressor};
    use proptest::prelude::*;
    use rand::rngs::StdRng;
    use rand::{RngCore, SeedableRng};
    use std::io::Cursor;

    /// `n` records of point format `format` (6, or 7 and 8 with their 6 bytes of RGB or 8 of
    /// RGB and NIR after the 30 of format 6) plus `extra` bytes: coordinates on a walk, GPS
    /// time rising, returns 1–3 of 3, σ-like f32 extra bytes (noisy mantissas) and, when
    /// `channels`, a scanner channel that changes now and then.
    fn records(format: u8, extra: usize, n: usize, channels: bool, seed: u64) -> Vec<u8> {
        let mut rng = StdRng::seed_from_u64(seed);
        let tail = match format {
            6 => 0,
            7 => 6,
            8 => 8,
            _ => unreachable!(),
        };
        let len = 30 + tail + extra;
        let mut out = Vec::with_capacity(n * len);
        let (mut x, mut y, mut z, mut channel) = (1_000_000i32, 2_000_000i32, 50_000i32, 0u8);
        for i in 0..n {
            x += (rng.next_u64() % 2001) as i32 - 1000;
            y += (rng.next_u64() % 201) as i32 - 100;
            z += (rng.next_u64() % 61) as i32 - 30;
            if channels && rng.next_u64().is_multiple_of(97) {
                channel = (rng.next_u64() % 4) as u8;
            }
            let returns = 3u8;
            let number = 1 + (i % 3) as u8;
            out.extend_from_slice(&x.to_le_bytes());
            out.extend_from_slice(&y.to_le_bytes());
            out.extend_from_slice(&z.to_le_bytes());
            out.extend_from_slice(&((rng.next_u64() % 4096) as u16).to_le_bytes());
            out.push(number | (returns << 4));
            out.push(channel << 4 | ((i % 2) as u8) << 6);
            out.push((rng.next_u64() % 3) as u8);
            out.push(0);
            out.extend_from_slice(&((rng.next_u64() % 30000) as i16 - 15000).to_le_bytes());
            out.extend_from_slice(&7u16.to_le_bytes());
            out.extend_from_slice(&(345_600.0 + i as f64 * 1e-5).to_le_bytes());
            for _ in 0..tail {
                out.push((rng.next_u64() % 256) as u8);
            }
            for k in 0..extra / 4 {
                let sigma = 0.02 + 0.001 * k as f32 + (rng.next_u64() % 1000) as f32 * 1e-7;
                out.extend_from_slice(&sigma.to_le_bytes());
            }
            for _ in 0..extra % 4 {
                out.push(if i % 500 < 250 { 3 } else { 200 });
            }
        }
        out
    }

    fn vlr(format: u8, extra: usize, chunk: u32) -> LazVlr {
        LazVlrBuilder::default()
            .with_point_format(format, extra as u16)
            .unwrap()
            .with_fixed_chunk_size(chunk)
            .build()
    }

    /// `records` through laz-rs's parallel compressor and through [`ParChunkCompressor`], fed
    /// in pieces of `piece` records.
    fn both(records: &[u8], vlr: &LazVlr, piece: usize) -> (Vec<u8>, Vec<u8>) {
        let len = vlr.items_size() as usize;
        let mut theirs = ParLasZipCompressor::new(Cursor::new(Vec::new()), vlr.clone()).unwrap();
        let mut ours = ParChunkCompressor::new(Cursor::new(Vec::new()), vlr.clone()).unwrap();
        for p in records.chunks(piece * len) {
            theirs.compress_many(p).unwrap();
            ours.compress_many(p).unwrap();
        }
        theirs.done().unwrap();
        ours.done().unwrap();
        (
            theirs.into_inner().into_inner(),
            ours.into_inner().into_inner(),
        )
    }

    /// Byte for byte laz-rs's file body (chunks, chunk table, its offset) for point formats 6,
    /// 7 and 8 with 0, 5 and 20 extra bytes, one scanner channel or several (laz-rs's own
    /// extra-bytes path), whole chunks and a last partial one, fed in pieces that do and do
    /// not end on a chunk; and the points decompress to the records.
    #[test]
    fn chunks_are_laz_rs_chunks_byte_for_byte() {
        for (format, extra, channels, n, piece) in [
            (6, 20, false, 10_500, 4_000),
            (6, 20, true, 10_500, 1_000),
            (6, 5, false, 3_001, 3_001),
            (6, 0, false, 2_500, 700),
            (7, 20, false, 4_321, 1_234),
            (8, 5, true, 4_321, 999),
            (6, 20, false, 1, 1),
        ] {
            let vlr = vlr(format, extra, 1_000);
            let records = records(format, extra, n, channels, n as u64 + extra as u64);
            let (theirs, ours) = both(&records, &vlr, piece);
            assert!(
                theirs == ours,
                "format {format}, {extra} extra bytes, channels {channels}: {} vs {} bytes",
                theirs.len(),
                ours.len()
            );
            let mut back = vec![0u8; records.len()];
            let mut d = laz::LasZipDecompressor::new(Cursor::new(ours), vlr).unwrap();
            d.decompress_many(&mut back).unwrap();
            assert!(
                back == records,
                "format {format}: points differ after the round trip"
            );
        }
    }

    /// An empty file and a VLR this compressor does not take.
    #[test]
    fn no_points_and_foreign_vlrs() {
        let vlr = vlr(6, 20, 50_000);
        let (theirs, ours) = both(&[], &vlr, 1);
        assert_eq!(theirs, ours);
        let legacy = LazVlrBuilder::default()
            .with_point_format(3, 0)
            .unwrap()
            .build();
        assert!(ParChunkCompressor::new(Cursor::new(Vec::new()), legacy).is_err());
        let variable = LazVlrBuilder::default()
            .with_point_format(6, 0)
            .unwrap()
            .with_variable_chunk_size()
            .build();
        assert!(ParChunkCompressor::new(Cursor::new(Vec::new()), variable).is_err());
    }

    /// An extra-bytes field compressor over `bytes` (`count` a point, one context): the first
    /// point, the layer sizes and the layers.
    fn run_field(
        mut c: impl LayeredFieldCompressor<Vec<u8>>,
        bytes: &[u8],
        count: usize,
    ) -> (Vec<u8>, Vec<u8>, Vec<u8>) {
        let (mut first, mut sizes, mut layers) = (Vec::new(), Vec::new(), Vec::new());
        let mut points = bytes.chunks_exact(count);
        let mut context = 0;
        if let Some(p) = points.next() {
            c.init_first_point(&mut first, p, &mut context).unwrap();
        }
        for p in points {
            c.compress_field_with(p, &mut context).unwrap();
        }
        c.write_layers_sizes(&mut sizes).unwrap();
        c.write_layers(&mut layers).unwrap();
        (first, sizes, layers)
    }

    proptest! {
        /// The layer coder is laz-rs's coder on any bytes: constant layers, rare changes,
        /// small steps and noise (long runs of one symbol and 8-bit symbols both), up to
        /// 40 000 points (past the models' count halving).
        #[test]
        fn layers_code_as_laz_rs_codes_them(
            count in 1usize..9,
            points in 1usize..40_000,
            kind in prop::collection::vec(0u8..4, 8),
            seed in any::<u64>(),
        ) {
            let mut rng = StdRng::seed_from_u64(seed);
            let mut bytes = Vec::with_capacity(count * points);
            let mut state = vec![0u8; count];
            for _ in 0..points {
                for (k, s) in state.iter_mut().enumerate() {
                    *s = match kind[k] {
                        1 if rng.next_u64().is_multiple_of(1000) => rng.next_u64() as u8,
                        0 | 1 => *s,
                        2 => s.wrapping_add((rng.next_u64() % 3) as u8).wrapping_sub(1),
                        _ => rng.next_u64() as u8,
                    };
                    bytes.push(*s);
                }
            }
            let laz = laz::las::extra_bytes::v3::LasExtraByteCompressor::new(count);
            let (first, sizes, layers) = run_field(laz, &bytes, count);
            let (our_first, our_sizes, our_layers) =
                run_field(ExtraByteLayers::new(count, points), &bytes, count);
            prop_assert_eq!(first, our_first);
            prop_assert_eq!(sizes, our_sizes);
            prop_assert!(layers == our_layers, "{} vs {} bytes", layers.len(), our_layers.len());
        }
    }
}
