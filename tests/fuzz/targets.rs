//! What each target runs on a case file: the readers' public entry points, as the CLI uses them.
//! An error is the right answer to a bad file; it must be a bad-input error (exit 2), not an
//! internal one, and the runner counts both.

use std::path::Path;

use rigor::observations::{self, ObservationReader, csd};
use rigor::trajectory::{TimeWindow, Trajectory, sbet, smrmsg};

/// One fuzz target.
pub struct Target {
    pub name: &'static str,
    /// Extension of the case file (some readers choose the format by it).
    pub ext: &'static str,
    /// Text formats get text-flavoured mutations.
    pub text: bool,
    /// Byte offsets of the header fields worth hitting with interesting integers.
    pub offsets: fn(&[u8]) -> Vec<usize>,
    pub run: fn(&Path) -> Outcome,
}

/// The errors one case gave.
#[derive(Default)]
pub struct Outcome {
    pub bad_input: u64,
    /// Messages of internal errors (bugs, or input wrongly blamed on rigor).
    pub internal: Vec<String>,
}

impl Outcome {
    fn see<T>(&mut self, r: rigor::Result<T>) -> Option<T> {
        match r {
            Ok(v) => Some(v),
            Err(e) if e.is_bad_input() => {
                self.bad_input += 1;
                None
            }
            Err(e) => {
                self.internal.push(e.to_string());
                None
            }
        }
    }
}

pub const ALL: [Target; 9] = [
    Target {
        name: "sbet",
        ext: "out",
        text: false,
        offsets: records_of::<136>,
        run: run_sbet,
    },
    Target {
        name: "smrmsg",
        ext: "smrmsg",
        text: false,
        offsets: records_of::<80>,
        run: run_smrmsg,
    },
    Target {
        name: "obs",
        ext: "obs",
        text: false,
        offsets: obs_offsets,
        run: run_observations,
    },
    Target {
        name: "csd",
        ext: "csd",
        text: false,
        offsets: csd_offsets,
        run: run_csd,
    },
    Target {
        name: "las",
        ext: "las",
        text: false,
        offsets: las_offsets,
        run: run_las,
    },
    Target {
        name: "tpu",
        ext: "las",
        text: false,
        offsets: las_offsets,
        run: run_tpu,
    },
    Target {
        name: "block",
        ext: "las",
        text: false,
        offsets: las_offsets,
        run: run_block,
    },
    Target {
        name: "csv",
        ext: "csv",
        text: true,
        offsets: no_offsets,
        run: run_csv,
    },
    Target {
        name: "toml",
        ext: "toml",
        text: true,
        offsets: no_offsets,
        run: run_toml,
    },
];

fn no_offsets(_: &[u8]) -> Vec<usize> {
    Vec::new()
}

/// Every field of the first and last records (times above all).
fn records_of<const SIZE: usize>(b: &[u8]) -> Vec<usize> {
    let last = b.len().saturating_sub(SIZE);
    (0..SIZE)
        .step_by(8)
        .chain((last..b.len()).step_by(8))
        .collect()
}

fn obs_offsets(_: &[u8]) -> Vec<usize> {
    vec![
        8,
        12,
        16,
        20,
        24,
        28,
        32,
        40,
        48 + 24,
        48 + 28,
        240,
        248,
        256,
    ]
}

fn csd_offsets(_: &[u8]) -> Vec<usize> {
    vec![
        100, 104, 106, 108, 116, 124, 128, 130, 1154, 1178, 2048, 2056, 2064,
    ]
}

/// The LAS header's sizes, counts and offsets, the VLR length fields, and a LAZ's chunk table
/// offset and count.
fn las_offsets(b: &[u8]) -> Vec<usize> {
    let u16_at = |at: usize| {
        b.get(at..at + 2)
            .map(|s| u16::from_le_bytes([s[0], s[1]]) as usize)
    };
    let u32_at = |at: usize| {
        b.get(at..at + 4)
            .map(|s| u32::from_le_bytes(s.try_into().expect("4")) as usize)
    };
    let mut out = vec![94, 96, 100, 104, 105, 107, 111, 227, 235, 243, 247, 255];
    let (Some(header), Some(offset), Some(vlrs)) = (u16_at(94), u32_at(96), u32_at(100)) else {
        return out;
    };
    let mut at = header;
    for _ in 0..vlrs.min(16) {
        out.push(at + 18); // record id
        out.push(at + 20); // length after header
        let Some(n) = u16_at(at + 20) else { break };
        if at + 54 + 12 <= b.len() {
            out.extend([at + 54, at + 54 + 12, at + 54 + 32, at + 54 + 34]); // laszip: chunk size, items
        }
        at += 54 + n;
    }
    out.push(offset);
    if let Some(table) = b
        .get(offset..offset + 8)
        .map(|s| u64::from_le_bytes(s.try_into().expect("8")) as usize)
        && table < b.len()
    {
        out.extend([table, table + 4, table + 8]);
    }
    out
}

fn run_sbet(p: &Path) -> Outcome {
    let mut o = Outcome::default();
    o.see(Trajectory::load(p, None, None));
    o.see(sbet::span(p));
    o.see(sbet::read(
        p,
        Some(TimeWindow {
            start: 1001.5,
            end: 1002.5,
        }),
    ));
    o.see(sbet::read_records(p));
    o
}

fn run_smrmsg(p: &Path) -> Outcome {
    let mut o = Outcome::default();
    o.see(smrmsg::read(p, None));
    o.see(smrmsg::read(
        p,
        Some(TimeWindow {
            start: 1001.5,
            end: 1002.5,
        }),
    ));
    o
}

/// Every pulse through the reader, in chunks, as `georef` reads them.
fn read_all(o: &mut Outcome, p: &Path) {
    let Some(mut r) = o.see(ObservationReader::open(p)) else {
        return;
    };
    let mut buf = Vec::new();
    loop {
        buf.clear();
        match o.see(r.read_chunk(&mut buf, 1000)) {
            Some(0) | None => break,
            Some(_) => {}
        }
    }
}

fn run_observations(p: &Path) -> Outcome {
    let mut o = Outcome::default();
    o.see(observations::summarize(p));
    read_all(&mut o, p);
    o
}

fn run_csd(p: &Path) -> Outcome {
    let mut o = Outcome::default();
    read_all(&mut o, p);
    o.see(csd::trajectory(p));
    if let Some(r) = o.see(csd::CsdReader::open(p)) {
        o.see(csd::sensor(r.header(), None));
    }
    o
}

fn run_las(p: &Path) -> Outcome {
    let mut o = Outcome::default();
    o.see(rigor::io::las::read_info(p));
    o.see(rigor::io::las::read_crs(p));
    o.see(rigor::io::las::for_each_point(p, |_, _, _| Ok(())));
    o
}

/// A delivered strip through `rigor tpu` (recovering each point's observations, propagating,
/// writing LAS and LAZ), with the SBET and sensor seeds it was made with.
fn run_tpu(p: &Path) -> Outcome {
    let mut o = Outcome::default();
    let seeds = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/fuzz");
    for ext in ["las", "laz"] {
        let output = p.with_extension(format!("tpu.{ext}"));
        let job = rigor::delivered::tpu::TpuJob {
            points: p.to_path_buf(),
            trajectory: seeds.join("sbet/five_epochs.out"),
            accuracy: None,
            sensor: seeds.join("toml/sensor.toml"),
            gps_week: None,
            crs: None,
            max_along_track: None,
            output: output.clone(),
        };
        o.see(rigor::delivered::tpu::run(&job, &|_, _| {}));
        let _ = std::fs::remove_file(&output);
    }
    o
}

/// A block of two delivered strips, the case as strip L02 (the other parts in
/// `fixtures/fuzz/block_parts/`), through `rigor planes` (σ propagated for both strips, planes
/// extracted and matched) and `rigor adjust` (the adjustment, its report, the adjusted strips).
fn run_block(p: &Path) -> Outcome {
    let mut o = Outcome::default();
    let parts = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/fuzz/block_parts");
    let work = p.with_extension("block");
    let _ = std::fs::remove_dir_all(&work);
    std::fs::create_dir_all(&work).expect("the case's folder");
    let project_file = work.join("project.toml");
    // A path as a TOML string (quoted and escaped as TOML wants, not as Rust's Debug does).
    let q = |p: &Path| toml::Value::String(p.display().to_string()).to_string();
    let text = format!(
        "sensor = {sensor}\ncrs = \"utm:32N\"\n\
         [[strip]]\nname = \"L01\"\ntrajectory = {t1}\npoints = {l01}\n\
         [[strip]]\nname = \"L02\"\ntrajectory = {t2}\npoints = {l02}\n\
         [adjust]\nestimate = [\"range_offset\", \"scan_angle_scale\", \"strip_down\"]\nfixed_strip = \"L01\"\n\
         [output]\ndir = \"out\"\n",
        sensor = q(&parts.join("sensor.toml")),
        t1 = q(&parts.join("L01.out")),
        l01 = q(&parts.join("L01.laz")),
        t2 = q(&parts.join("L02.out")),
        l02 = q(p),
    );
    std::fs::write(&project_file, text).expect("the case's project file");
    if let Some(project) = o.see(rigor::project::Project::load(&project_file)) {
        let planes = rigor::stage::planes::PlanesParams {
            device: Some(rigor::gpu::DeviceChoice::Cpu),
            ..Default::default()
        };
        let silent = rigor::stage::Silent;
        if o.see(rigor::stage::planes::extract_planes(
            &project, &planes, &silent,
        ))
        .is_some()
        {
            let adjust = rigor::stage::adjust::AdjustParams {
                device: Some(rigor::gpu::DeviceChoice::Cpu),
                ..Default::default()
            };
            o.see(rigor::stage::adjust::adjust_project(
                &project, &adjust, &silent,
            ));
        }
    }
    let _ = std::fs::remove_dir_all(&work);
    o
}

fn run_csv(p: &Path) -> Outcome {
    let mut o = Outcome::default();
    o.see(rigor::trajectory::csv::read(p, None));
    read_all(&mut o, p);
    o.see(rigor::calibrate::range::read_targets(p));
    o.see(rigor::calibrate::scanner::read_angles(p));
    o.see(rigor::verify::control::read_control_points(p));
    o.see(rigor::planes::matching::read_control_planes(p));
    // The outlines of two control planes the fuzzed file may name.
    let mut controls: Vec<rigor::planes::ControlPlane> = ["roof1", "P1"]
        .into_iter()
        .map(|id| rigor::planes::ControlPlane {
            id: id.into(),
            normal: [0.0, 0.0, 1.0],
            d: 100.0,
            sigma_d: 0.02,
            outline: Vec::new(),
        })
        .collect();
    o.see(rigor::planes::matching::read_control_outlines(
        p,
        &mut controls,
    ));
    o
}

fn run_toml(p: &Path) -> Outcome {
    let mut o = Outcome::default();
    o.see(rigor::sensor::Sensor::load(p));
    o.see(rigor::project::Project::load(p));
    o.see(rigor::simulate::config::SimConfig::load(p));
    o.see(rigor::verify::planes::read_planes(p));
    o
}
