//! The layout of a LAS/LAZ file checked against its size before the `las` crate reads it.
//!
//! The crate trusts the header: it sizes buffers from an EVLR's 64-bit length, a LAZ chunk
//! table's chunk count and the chunk sizes inside it. On a damaged or hostile file those are
//! gigabytes, so each is checked here first against the bytes the file actually holds.

use std::fs::File;
use std::io::{BufReader, Read, Seek, SeekFrom};
use std::path::Path;

use crate::{Error, Result};

/// Bytes of a VLR header; of an EVLR header.
const VLR_HEADER: u64 = 54;
const EVLR_HEADER: u64 = 60;
/// Largest decompressed LAZ chunk accepted (a standard chunk is 50 000 points, 1.5–3 MB).
const MAX_CHUNK_BYTES: u64 = 256 << 20;

/// Checks `path`'s header, VLRs, EVLR and (for LAZ) chunk table against its size.
pub fn check(path: &Path) -> Result<()> {
    let (file, len) = super::input::open_regular(path, "a LAS/LAZ file")?;
    let mut read = BufReader::new(file);
    let raw =
        las::raw::Header::read_from(&mut read).map_err(|e| super::las::las_read_err(path, e))?;
    let bad = |m: String| Err(Error::file(path, m));
    // Every coordinate is integer × scale + offset: a scale of 0 or one that is not finite, or
    // an offset that is not finite, places no point.
    for (axis, scale, offset) in [
        ("x", raw.x_scale_factor, raw.x_offset),
        ("y", raw.y_scale_factor, raw.y_offset),
        ("z", raw.z_scale_factor, raw.z_offset),
    ] {
        if !(scale.is_finite() && scale != 0.0) {
            return bad(format!(
                "header field '{axis}_scale_factor' is {scale}, not a finite non-zero number: \
                 the file is damaged"
            ));
        }
        if !offset.is_finite() {
            return bad(format!(
                "header field '{axis}_offset' is {offset}: the file is damaged"
            ));
        }
    }
    let header_size = u64::from(raw.header_size);
    let offset = u64::from(raw.offset_to_point_data);
    let record_len = u64::from(raw.point_data_record_length);
    if offset < header_size || offset > len {
        return bad(format!(
            "header field 'offset_to_point_data' is {offset} bytes, outside the header's \
             {header_size} and the file's {len} bytes: the file is damaged or not a LAS file"
        ));
    }
    let vlrs = u64::from(raw.number_of_variable_length_records);
    if vlrs * VLR_HEADER > offset - header_size {
        return bad(format!(
            "header field 'number_of_variable_length_records' is {vlrs}, more than the \
             {} bytes before the points can hold: the file is damaged",
            offset - header_size
        ));
    }
    let mut laszip = None;
    let mut at = header_size;
    for i in 0..vlrs {
        let head = bytes_at(&mut read, at, VLR_HEADER as usize).map_err(|e| Error::io(path, e))?;
        let size = u64::from(u16::from_le_bytes([head[20], head[21]]));
        let user = &head[2..18];
        let record_id = u16::from_le_bytes([head[18], head[19]]);
        if at + VLR_HEADER + size > offset {
            return bad(format!(
                "VLR {} of {vlrs} ({} bytes) runs past the start of the points at byte \
                 {offset}: the file is damaged",
                i + 1,
                size
            ));
        }
        if user.starts_with(b"laszip encoded") && record_id == 22204 {
            let data = bytes_at(&mut read, at + VLR_HEADER, size as usize)
                .map_err(|e| Error::io(path, e))?;
            laszip = Some(data);
        }
        at += VLR_HEADER + size;
    }
    // As the crate counts: the legacy count unless it is 0, then the 64-bit one.
    let points = match (raw.number_of_point_records, raw.large_file) {
        (0, Some(l)) => l.number_of_point_records,
        (n, _) => u64::from(n),
    };
    let compressed = raw.point_data_record_format & 0x80 != 0;
    let end_of_points = if compressed {
        len
    } else {
        let need = points
            .checked_mul(record_len)
            .and_then(|b| b.checked_add(offset));
        match need {
            Some(end) if end <= len => end,
            _ => {
                return bad(format!(
                    "the header says {points} points of {record_len} bytes from byte {offset}, \
                     more than the file's {len} bytes hold: it is truncated or damaged"
                ));
            }
        }
    };
    if let Some(evlr) = raw.evlr
        && evlr.number_of_evlrs > 0
        && evlr.start_of_first_evlr > 0
    {
        let start = evlr.start_of_first_evlr;
        let fits = start
            .checked_add(EVLR_HEADER)
            .is_some_and(|e| e <= len && (compressed || start >= end_of_points));
        if !fits {
            return bad(format!(
                "header field 'start_of_first_evlr' is {start}, not within the file's {len} \
                 bytes after the points: the file is damaged"
            ));
        }
        let head =
            bytes_at(&mut read, start, EVLR_HEADER as usize).map_err(|e| Error::io(path, e))?;
        let size = u64::from_le_bytes(head[20..28].try_into().expect("8 bytes"));
        if size > len - start - EVLR_HEADER {
            return bad(format!(
                "the EVLR at byte {start} says it holds {size} bytes, more than the file's \
                 {len} bytes hold: the file is damaged"
            ));
        }
    }
    if compressed {
        let Some(vlr) = laszip else {
            return bad("a compressed point format but no LASzip VLR: the file is damaged".into());
        };
        check_chunks(path, &mut read, &vlr, offset, len, points, record_len)?;
    }
    Ok(())
}

/// The LAZ chunk table: where it is, how many chunks, and what each says it holds.
fn check_chunks(
    path: &Path,
    read: &mut BufReader<File>,
    vlr: &[u8],
    offset: u64,
    len: u64,
    points: u64,
    record_len: u64,
) -> Result<()> {
    let bad = |m: String| Err(Error::file(path, m));
    let vlr = laz::LazVlr::read_from(vlr)
        .map_err(|e| Error::file(path, format!("its LASzip VLR is unreadable: {e}")))?;
    if vlr.items_size() != record_len {
        return bad(format!(
            "its LASzip VLR describes {}-byte points but the header says {record_len} bytes: \
             the file is damaged",
            vlr.items_size()
        ));
    }
    // The decompressor reads the chunk table even for no points.
    let io = |e| Error::io(path, e);
    if offset + 8 > len {
        return bad("the file ends before its LAZ chunk table offset".into());
    }
    let mut table = i64::from_le_bytes(
        bytes_at(read, offset, 8)
            .map_err(io)?
            .try_into()
            .expect("8"),
    );
    if table <= offset as i64 {
        // A writer that could not seek back stores the offset at the end instead.
        table = i64::from_le_bytes(
            bytes_at(read, len - 8, 8)
                .map_err(io)?
                .try_into()
                .expect("8"),
        );
    }
    let table = table as u64;
    if table <= offset || table.checked_add(8).is_none_or(|e| e > len) {
        return bad(format!(
            "its LAZ chunk table offset {table} is not within the file's {len} bytes after the \
             points' start {offset}: the file is truncated or damaged"
        ));
    }
    let head = bytes_at(read, table, 8).map_err(io)?;
    let chunks = u64::from(u32::from_le_bytes(head[4..8].try_into().expect("4")));
    // Each chunk starts with one point stored whole: no more chunks than the data can hold.
    let data = table - offset - 8;
    if chunks * record_len.max(1) > data {
        return bad(format!(
            "its LAZ chunk table lists {chunks} chunks, more than the {data} bytes of \
             compressed points can hold: the file is damaged"
        ));
    }
    let chunk_points = if vlr.uses_variable_size_chunks() {
        None
    } else {
        Some(u64::from(vlr.chunk_size()))
    };
    if let Some(n) = chunk_points
        && n.saturating_mul(record_len) > MAX_CHUNK_BYTES
    {
        return bad(format!(
            "its LASzip VLR says chunks of {n} points, more than rigor decompresses at once \
             ({} MiB): the file is damaged",
            MAX_CHUNK_BYTES >> 20
        ));
    }
    read.seek(SeekFrom::Start(table)).map_err(io)?;
    let entries = laz::laszip::ChunkTable::read(&mut *read, chunk_points.is_none())
        .map_err(|e| Error::file(path, format!("its LAZ chunk table is unreadable: {e}")))?;
    let (mut bytes, mut held) = (0u64, 0u64);
    for e in entries.as_ref() {
        let count = chunk_points.unwrap_or(e.point_count);
        bytes = bytes.saturating_add(e.byte_count);
        held = held.saturating_add(count);
        if count.saturating_mul(record_len) > MAX_CHUNK_BYTES {
            return bad(format!(
                "its LAZ chunk table lists a chunk of {} points, more than rigor decompresses \
                 at once: the file is damaged",
                count
            ));
        }
    }
    if bytes > data {
        return bad(format!(
            "its LAZ chunks add up to {bytes} bytes, more than the {data} bytes the file holds \
             for them: it is truncated or damaged"
        ));
    }
    let layers: u64 = vlr
        .items()
        .iter()
        .map(|item| match item.item_type() {
            laz::LazItemType::Point14 => 9,
            laz::LazItemType::RGB14 | laz::LazItemType::WavePacket14 => 1,
            laz::LazItemType::RGBNIR14 => 2,
            laz::LazItemType::Byte14(n) => u64::from(n),
            _ => 0,
        })
        .sum();
    if layers > 0 {
        check_layers(path, read, entries.as_ref(), offset + 8, record_len, layers)?;
    }
    if held < points {
        return bad(format!(
            "the header says {points} points but its LAZ chunks hold at most {held}: the file \
             is truncated or damaged"
        ));
    }
    Ok(())
}

/// A layered chunk (point formats 6–10) starts with its first point whole, its point count and
/// one u32 size per layer; the decompressor sizes a buffer from each size before reading it, so
/// each must fit its chunk.
fn check_layers(
    path: &Path,
    read: &mut BufReader<File>,
    chunks: &[laz::laszip::ChunkTableEntry],
    mut at: u64,
    record_len: u64,
    layers: u64,
) -> Result<()> {
    let head = record_len + 4;
    for (i, c) in chunks.iter().enumerate() {
        if c.byte_count >= head + 4 * layers {
            let b =
                bytes_at(read, at + head, 4 * layers as usize).map_err(|e| Error::io(path, e))?;
            let sizes = b
                .chunks_exact(4)
                .map(|s| u64::from(u32::from_le_bytes(s.try_into().expect("4"))));
            let total: u64 = sizes.sum();
            if total > c.byte_count {
                return Err(Error::file(
                    path,
                    format!(
                        "LAZ chunk {} of {} says its layers hold {total} bytes, more than its \
                         {} bytes: the file is damaged",
                        i + 1,
                        chunks.len(),
                        c.byte_count
                    ),
                ));
            }
        }
        at += c.byte_count;
    }
    Ok(())
}

/// `n` bytes at `at`.
fn bytes_at(read: &mut BufReader<File>, at: u64, n: usize) -> std::io::Result<Vec<u8>> {
    read.seek(SeekFrom::Start(at))?;
    let mut b = vec![0; n];
    read.read_exact(&mut b)?;
    Ok(b)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Inputs the fuzzer found (tests/fuzz), each once a panic or an allocation of gigabytes.
    #[test]
    fn found_layouts_are_refused_before_the_crate_reads_them() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/fuzz/las");
        for (name, says) in [
            ("found_items_size_mismatch.laz", "38-byte points"),
            ("found_layer_size_2gib.laz", "layers hold"),
            ("found_chunk_count_2e9.laz", "chunks"),
        ] {
            let msg = check(&dir.join(name)).unwrap_err().to_string();
            assert!(msg.contains(says), "{name}: {msg}");
        }
    }
}
