//! `rigor info`: what a file holds — a trajectory's span and rate, an observation file's count
//! and time span, a LAS/LAZ header.

use std::path::{Path, PathBuf};

use crate::io::las::read_info;
use crate::observations::{binary, csd, summarize};
use crate::trajectory::{Trajectory, smrmsg};
use anyhow::Result;

/// Describe a trajectory, accuracy, observation or LAS/LAZ file.
#[derive(clap::Args)]
#[command(
    after_help = "Examples:\n  rigor info L01.out\n  rigor info L01.obs\n  rigor info L01.csd\n  rigor info L01.laz\n  rigor info --device"
)]
pub struct Args {
    /// The file to describe.
    #[arg(required_unless_present = "device")]
    file: Option<PathBuf>,
    /// Describe the GPU adapters instead: the one `--device gpu` would use, its backend,
    /// limits and features.
    #[arg(long)]
    device: bool,
}

/// What kind of file this is, from its name and first bytes.
enum Kind {
    Las,
    Observations,
    Csd,
    Trajectory,
    Accuracy,
}

fn kind(path: &Path) -> crate::Result<Kind> {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    if name.ends_with(".las") || name.ends_with(".laz") {
        return Ok(Kind::Las);
    }
    if binary::has_magic(path)? {
        return Ok(Kind::Observations);
    }
    if csd::is_csd(path)? {
        return Ok(Kind::Csd);
    }
    if name.contains("smrmsg") {
        return Ok(Kind::Accuracy);
    }
    if name.ends_with(".csv") {
        let mut lines = crate::io::csv::CsvLines::open(path)?;
        let head = lines
            .next_line()?
            .map(|(_, l)| l.to_ascii_lowercase())
            .unwrap_or_default();
        if head.contains("range") {
            return Ok(Kind::Observations);
        }
    }
    Ok(Kind::Trajectory)
}

/// `rigor info --device`: every adapter found, then the one `--device gpu` opens in detail.
fn device_info() -> Result<()> {
    let all = crate::gpu::adapters();
    if all.is_empty() {
        println!("no GPU adapter (Vulkan, Metal, DX12); `--device gpu` fails, `auto` uses the CPU");
        return Ok(());
    }
    for i in &all {
        println!(
            "found: {} ({:?}, {:?}){}",
            i.name,
            i.device_type,
            i.backend,
            if crate::gpu::is_software(i) {
                ", software: `auto` skips it"
            } else {
                ""
            }
        );
    }
    if let Some(g) = crate::gpu::Gpu::open(false)? {
        println!("{}", g.describe());
    }
    Ok(())
}

pub fn run(a: Args) -> Result<()> {
    let Some(file) = a.file.as_ref().filter(|_| !a.device) else {
        return device_info();
    };
    let path = file.as_path();
    println!("{}", path.display());
    match kind(path)? {
        Kind::Las => {
            let i = read_info(path)?;
            println!(
                "  LAS {}.{} point format {}{}, {} points",
                i.version.0,
                i.version.1,
                i.point_format,
                if i.compressed { " (LAZ)" } else { "" },
                i.points
            );
            println!("  scale  {:?}\n  offset {:?}", i.scale, i.offset);
            println!("  min    {:.3?}\n  max    {:.3?}", i.min, i.max);
            println!("  extra dimensions: {}", i.extra_dims.join(", "));
            match (&i.crs, &i.crs_error) {
                (Some(c), _) => {
                    let spelling = c.to_string();
                    let code = match c.epsg() {
                        Some(e) => format!(" (EPSG:{e})"),
                        // A compound "EPSG:h+v" has no code of its own.
                        None if spelling.starts_with("EPSG:") => format!(" ({spelling})"),
                        None => String::new(),
                    };
                    println!("  CRS: {}{code}", c.name());
                }
                (None, Some(e)) => println!("  CRS: unreadable: {e}"),
                (None, None) => println!("  CRS: none"),
            }
            println!(
                "  system: {}, software: {}",
                i.system_identifier, i.generating_software
            );
        }
        Kind::Observations => {
            let s = summarize(path)?;
            println!(
                "  raw observations ({}), {} records",
                if s.binary { "rigor binary" } else { "CSV" },
                s.count
            );
            if let Some((a, b)) = s.span {
                println!(
                    "  time {a:.6} s to {b:.6} s ({:.3} s, {:.1} kHz)",
                    b - a,
                    s.count as f64 / (b - a).max(1e-9) / 1e3
                );
            }
        }
        Kind::Csd => csd_info(path)?,
        Kind::Accuracy => {
            let acc = smrmsg::read(path, None)?;
            let n = acc.time.len();
            println!("  trajectory accuracy (smrmsg), {n} epochs");
            if n > 0 {
                println!("  time {:.6} s to {:.6} s", acc.time[0], acc.time[n - 1]);
            }
        }
        Kind::Trajectory => {
            let t = Trajectory::load(path, None, None)?;
            let (a, b) = t.span();
            println!(
                "  trajectory, {} epochs, time {a:.6} s to {b:.6} s ({:.3} s, {:.1} Hz){}",
                t.len(),
                b - a,
                (t.len() - 1) as f64 / (b - a).max(1e-9),
                if t.accuracy.is_some() {
                    ", with σ"
                } else {
                    ""
                }
            );
            let (lat, lon) = (&t.lat, &t.lon);
            let deg = |v: &[f64], f: fn(f64, f64) -> f64, init: f64| {
                v.iter().copied().fold(init, f).to_degrees()
            };
            println!(
                "  latitude {:.6}° to {:.6}°, longitude {:.6}° to {:.6}°",
                deg(lat, f64::min, f64::INFINITY),
                deg(lat, f64::max, f64::NEG_INFINITY),
                deg(lon, f64::min, f64::INFINITY),
                deg(lon, f64::max, f64::NEG_INFINITY)
            );
        }
    }
    Ok(())
}

/// An Optech CSD's header, and its returns counted by reading it through.
fn csd_info(path: &Path) -> Result<()> {
    let h = csd::CsdReader::open(path)?.header().clone();
    let s = summarize(path)?;
    println!(
        "  Optech CSD {}, vendor \"{}\", software \"{}\", {}-byte header",
        h.format_version, h.vendor, h.software, h.header_size
    );
    println!(
        "  {} pulses, {} returns; {} strip(s), pointers {:?}",
        h.records,
        s.count,
        h.strip_pointers.len(),
        h.strip_pointers
    );
    println!(
        "  GPS week {}, time {:.6} s to {:.6} s ({:.6} s)",
        h.gps_week,
        h.time_min,
        h.time_max,
        h.time_max - h.time_min
    );
    if let Some((a, b)) = s.span
        && (a, b) != (h.time_min, h.time_max)
    {
        println!("  (the records span {a:.6} s to {b:.6} s)");
    }
    let deg = |v: [f64; 3]| v.map(f64::to_degrees);
    println!(
        "  boresight (misalignment + IMU offset) {:.6?}° = {:.6?}° + {:.6?}°",
        deg(h.boresight()),
        deg(h.misalignment),
        deg(h.imu_offset)
    );
    println!(
        "  temperature {} °C, pressure {} mbar",
        h.temperature, h.pressure
    );
    Ok(())
}
