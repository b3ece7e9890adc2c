//! Writes a long flat-ellipsoid strip (SBET + binary observations + sensor file) for
//! measuring throughput and memory on production-sized inputs:
//!
//! ```sh
//! cargo run --release --example flat_strip -- /tmp/strip 125   # 125 s at 400 kHz = 50 M pulses
//! /usr/bin/time -v target/release/rigor georef --trajectory /tmp/strip/strip.out \
//!     --observations /tmp/strip/strip.obs --sensor /tmp/strip/sensor.toml -o /tmp/strip/strip.las
//! ```

use std::path::PathBuf;

use rigor::observations::binary::BinaryWriter;
use rigor::sensor::Sensor;
use rigor::simulate::flat::FlatLine;
use rigor::trajectory::sbet;

const SENSOR: &str = "[scanner]\nangle_factor = 2.0\nrange_offset_m = 0.02\n[mounting]\nboresight_deg = [0.01, -0.02, 0.05]\nlever_arm_m = [0.2, -0.1, -0.8]\n";

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let dir = PathBuf::from(args.get(1).map(String::as_str).unwrap_or("strip"));
    let seconds: f64 = args.get(2).map(|s| s.parse()).transpose()?.unwrap_or(10.0);
    std::fs::create_dir_all(&dir)?;
    let sensor = Sensor::from_toml(SENSOR).map_err(anyhow::Error::msg)?;
    std::fs::write(dir.join("sensor.toml"), SENSOR)?;
    let line = FlatLine::typical(seconds);
    let epochs = line.trajectory();
    sbet::write(&dir.join("strip.out"), epochs.iter().copied())?;
    let mut w = BinaryWriter::create(&dir.join("strip.obs"))?;
    let n = line.pulse_count();
    let chunk = 1 << 20;
    let mut first = 0;
    while first < n {
        let count = chunk.min(n - first);
        w.write(&line.pulses(&sensor, &epochs, first, count))?;
        first += count;
    }
    w.finish()?;
    println!("{}: {n} pulses over {seconds} s", dir.display());
    Ok(())
}
