//! CSV observations to rigor's binary form, once: the binary form is read without parsing
//! (its records are fixed-size) and summarised from its header, so a strip that is
//! georeferenced, extracted and adjusted more than once pays the CSV's text parsing a single
//! time. Every record passes the readers' checks (time order, no repeated record, range > 0).

use std::path::Path;

use super::binary::BinaryWriter;
use super::{ObservationReader, csd};
use crate::{Error, Result};

/// Records per chunk: 64 Ki records, under 2 MB of pulses in flight.
const CHUNK: usize = 1 << 16;

/// Writes the records of `input` (CSV or binary) to `output` in the binary form; returns the
/// record count. `progress` gets the records done after each chunk. Nothing is written unless
/// every record is read and checked.
pub fn to_binary(input: &Path, output: &Path, progress: &dyn Fn(u64)) -> Result<u64> {
    if csd::is_csd(input)? {
        return Err(Error::file(
            input,
            "is an Optech CSD, which carries its own trajectory and calibration that the binary form cannot hold: georeference it directly (`rigor georef --observations` the CSD)",
        ));
    }
    let mut reader = ObservationReader::open(input)?;
    let mut writer = BinaryWriter::create(output)?;
    let mut chunk = Vec::with_capacity(CHUNK);
    let mut done = 0u64;
    loop {
        chunk.clear();
        if reader.read_chunk(&mut chunk, CHUNK)? == 0 {
            break;
        }
        writer.write(&chunk)?;
        done += chunk.len() as u64;
        progress(done);
    }
    if done == 0 {
        return Err(Error::file(
            input,
            "holds no observations (a header without records?): there is nothing to convert",
        ));
    }
    writer.finish()
}
