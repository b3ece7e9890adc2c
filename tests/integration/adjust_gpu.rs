//! The normal-equation accumulation on the GPU (shaders/accumulate.wgsl), its f32 CPU twin and
//! the f64 CPU reference, on the demo block (simulated, georeferenced and its planes matched by
//! the `rigor` binary): sums within a relative 1e-5 (each entry relative to the information
//! the block holds in its columns: N_ij by √(S_i S_j), b_i by √(S_i Ω), Ω by Ω, S_i the
//! column's total diagonal; see `rigor::adjust::twin::sums_difference`), and a full adjustment with GPU accumulation within
//! 1 % of each parameter's σ of the CPU one. GPU tests run on any adapter (lavapipe in CI);
//! without one they skip loudly, or fail under RIGOR_REQUIRE_GPU=1.

use std::process::Command;
use std::sync::OnceLock;

use rand::{Rng, SeedableRng};
use rigor::adjust::accumulate::Pass;
use rigor::adjust::model::{PlaneState, corrected_sensor};
use rigor::adjust::twin::{SumsDifference, sums_difference};
use rigor::adjust::{
    Accumulator, CpuAccumulator, GpuAccumulator, Settings, Solution, TieSet, TwinAccumulator,
    Unknowns, adjust,
};
use rigor::gpu::gpu_for_tests;
use rigor::project::Project;
use rigor::sensor::Sensor;

use super::common::rigor_bin;

/// At the base state (the first pass: sensor file, no corrections) and at a state moved by
/// calibration and strip corrections, plane updates and ±2σ residuals; relative to each
/// column's information in the block (see `sums_difference`). Measured: 1.8e-7 (twin and GPU).
const MAX_SUMS_REL: f64 = 1e-5;
const MAX_PARAMETER_SIGMA: f64 = 0.01;

struct Block {
    dir: std::path::PathBuf,
    set: TieSet,
    sensor: Sensor,
    unknowns: Unknowns,
}

/// The demo block through the CLI, once per test binary. It lives in a static, which is never
/// dropped, so not in a temporary folder (that would stay behind, 200 MB a run) but in one
/// folder under cargo's target/tmp, replaced by each run.
fn block() -> &'static Block {
    static BLOCK: OnceLock<Block> = OnceLock::new();
    BLOCK.get_or_init(|| {
        let dir = std::path::Path::new(env!("CARGO_TARGET_TMPDIR")).join("adjust_gpu_demo_block");
        if dir.exists() {
            std::fs::remove_dir_all(&dir).unwrap();
        }
        let out = Command::new(rigor_bin())
            .args(["demo", "--device", "cpu", "-o"])
            .arg(&dir)
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "rigor demo: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let project = Project::load(&dir.join("project.toml")).unwrap();
        let set = TieSet::load(&project, &project.output_dir.join("planes.json"), &|_| {}).unwrap();
        assert!(set.points.len() > 1000 && set.groups.len() > 20);
        let unknowns = Unknowns::new(
            &project.adjust.estimate,
            project.adjust.fixed_strip.as_deref(),
            &project.adjust.prior_sigma,
            &set.strip_names,
        )
        .unwrap();
        let sensor = Sensor::load(&project.sensor).unwrap();
        Block {
            dir,
            set,
            sensor,
            unknowns,
        }
    })
}

/// The sums of `acc` against the f64 reference at the base state, then at a state moved by a
/// few iterations' worth of corrections, residuals and inactive points (the same accumulator,
/// so the second pass reuses the uploaded points).
fn compare(acc: &mut dyn Accumulator, what: &str) -> Vec<SumsDifference> {
    compare_on(&block().set, acc, what)
}

/// [`compare`] on `set` (the demo block's points, or changed copies of them).
fn compare_on(set: &TieSet, acc: &mut dyn Accumulator, what: &str) -> Vec<SumsDifference> {
    compare_with(set, &block().unknowns, acc, what)
}

/// [`compare_on`] with `unknowns` (their knots: `set` split at them); the moved state gives
/// each knot of a strip its own correction.
fn compare_with(
    set: &TieSet,
    unknowns: &Unknowns,
    acc: &mut dyn Accumulator,
    what: &str,
) -> Vec<SumsDifference> {
    let b = block();
    let n = set.points.len();
    let mut planes: Vec<PlaneState> = set
        .planes
        .iter()
        .map(|p| PlaneState::new(p.normal, p.centre))
        .collect();
    let mut v = vec![[0.0f32; 8]; n];
    let mut active = vec![true; n];
    let mut strips: Vec<Vec<[f64; 6]>> = unknowns
        .timeline
        .knots
        .iter()
        .map(|k| vec![[0.0; 6]; k.len()])
        .collect();
    let mut cal = [0.0; 9];
    let mut out = Vec::new();
    for state in 0..2 {
        if state == 1 {
            let mut rng = rand::rngs::StdRng::seed_from_u64(11);
            cal = [0.02, 2e-5, 3e-5, 1e-4, -2e-4, 3e-4, 0.01, -0.02, 0.03];
            for (s, c) in strips.iter_mut().enumerate() {
                let k = s as f64 + 1.0;
                for (j, knot) in c.iter_mut().enumerate() {
                    let w = (0.7 * j as f64).sin();
                    *knot = [
                        0.05 * k + 0.03 * w,
                        -0.03 * k,
                        0.08 - 0.04 * w,
                        1e-4 * k,
                        -2e-4 + 3e-4 * w,
                        5e-4 * k,
                    ];
                }
            }
            for p in planes.iter_mut() {
                p.update([2e-3, -1e-3, 0.07]);
            }
            for (i, p) in set.points.iter().enumerate() {
                for (vk, s) in v[i].iter_mut().zip(p.sigma) {
                    *vk = s * rng.random_range(-2.0f32..2.0);
                }
                active[i] = rng.random_range(0.0..1.0) > 0.05;
            }
        }
        let model = corrected_sensor(&b.sensor, &cal).model();
        let pass = Pass {
            set,
            model: &model,
            strips: &strips,
            planes: &planes,
            unknowns,
            v: &v,
            active: &active,
        };
        let reference = pass.accumulate();
        let got = acc.accumulate(&pass).unwrap();
        let d = sums_difference(&set.groups, unknowns.calibration.len(), &reference, &got);
        eprintln!("{what}, state {state}: {d:?}");
        assert_eq!(d.count_mismatches, 0, "{what}: counts differ");
        assert!(d.max() < MAX_SUMS_REL, "{what}, state {state}: {d:?}");
        out.push(d);
    }
    out
}

#[test]
fn twin_sums_match_the_f64_reference_on_the_demo_block() {
    compare(&mut TwinAccumulator::new(), "f32 twin");
}

#[test]
fn gpu_sums_match_the_f64_reference_and_the_twin_on_the_demo_block() {
    let Some(gpu) = gpu_for_tests("gpu_sums_match_the_f64_reference_and_the_twin") else {
        return;
    };
    let mut acc = GpuAccumulator::new(gpu).unwrap();
    compare(&mut acc, "GPU");
    // Many chunks (64-point ones, the smallest) give the same sums.
    acc.set_max_chunk_points(64);
    compare(&mut acc, "GPU, 64-point chunks");
    // And the GPU against the twin directly.
    let b = block();
    let planes: Vec<PlaneState> = b
        .set
        .planes
        .iter()
        .map(|p| PlaneState::new(p.normal, p.centre))
        .collect();
    let n = b.set.points.len();
    let (v, active) = (vec![[0.0f32; 8]; n], vec![true; n]);
    let strips = vec![vec![[0.0; 6]]; b.set.strip_names.len()];
    let model = b.sensor.model();
    let pass = Pass {
        set: &b.set,
        model: &model,
        strips: &strips,
        planes: &planes,
        unknowns: &b.unknowns,
        v: &v,
        active: &active,
    };
    let twin = TwinAccumulator::new().accumulate(&pass).unwrap();
    let gpu = acc.accumulate(&pass).unwrap();
    let d = sums_difference(&b.set.groups, b.unknowns.calibration.len(), &twin, &gpu);
    eprintln!("GPU vs twin: {d:?}");
    assert!(d.max() < MAX_SUMS_REL && d.count_mismatches == 0, "{d:?}");
}

/// Points recovered from delivered strips carry an along-track angle ψ (MODEL.md §8): the
/// twin and the GPU kernel take it into the sums as the f64 reference does. ψ of a few µrad
/// (1 mm quantisation at 1 km) on every point, and up to 0.05° on every fifth, so that its
/// terms show.
#[test]
fn sums_with_along_track_angles_match_the_f64_reference() {
    let mut set = block().set.clone();
    let mut rng = rand::rngs::StdRng::seed_from_u64(5);
    for (i, p) in set.points.iter_mut().enumerate() {
        p.along = if i % 5 == 0 {
            rng.random_range(-9e-4..9e-4)
        } else {
            rng.random_range(-2e-6..2e-6)
        };
    }
    compare_on(&set, &mut TwinAccumulator::new(), "f32 twin, ψ");
    let Some(gpu) = gpu_for_tests("sums_with_along_track_angles_match_the_f64_reference") else {
        return;
    };
    compare_on(&set, &mut GpuAccumulator::new(gpu).unwrap(), "GPU, ψ");
}

/// Gauss-markov strip corrections: each point's row splits its strip partials between the two
/// knots of its interval (α, the right knot's weight) and its correction is interpolated
/// between them; the twin and the GPU kernel form the same sums as the f64 reference. Every
/// calibration parameter and all six strip components at 2 s knots: the longest row the
/// kernel holds (24 entries).
#[test]
fn gauss_markov_sums_match_the_f64_reference() {
    // Every calibration parameter and all six strip components.
    let all: Vec<&str> = rigor::uncertainty::PARAMETERS
        .iter()
        .chain(&rigor::adjust::unknowns::STRIP)
        .copied()
        .collect();
    let (set, unknowns) = gauss_markov(&all, 2.0);
    assert_eq!(unknowns.row_len(), 24);
    let knots: usize = unknowns.timeline.knots.iter().map(Vec::len).sum();
    assert!(knots > 4 * set.strip_names.len(), "{knots} knots");
    compare_with(
        &set,
        &unknowns,
        &mut TwinAccumulator::new(),
        "f32 twin, gauss-markov",
    );
    let Some(gpu) = gpu_for_tests("gauss_markov_sums_match_the_f64_reference") else {
        return;
    };
    let mut acc = GpuAccumulator::new(gpu).unwrap();
    compare_with(&set, &unknowns, &mut acc, "GPU, gauss-markov");
    // A whole gauss-markov adjustment (4 s knots, τ 20 s) on the GPU: within 1 % of each
    // unknown's σ of the CPU one.
    let (set, unknowns) = gauss_markov(
        &[
            "scan_angle_offset",
            "scan_angle_scale",
            "boresight_y",
            "boresight_z",
            "strip_down",
            "strip_roll",
            "strip_pitch",
        ],
        4.0,
    );
    let cpu = run_with(&set, &unknowns, &mut CpuAccumulator);
    assert!(cpu.converged);
    let g = run_with(&set, &unknowns, &mut acc);
    assert_same_solution_of(&set, &unknowns, &cpu, &g, "GPU, gauss-markov");
}

/// The demo block's tie set and its unknowns for `estimate` with gauss-markov corrections at
/// knots `spacing` s apart (τ 20 s, L01 fixed), the set split at the knots.
fn gauss_markov(estimate: &[&str], spacing: f64) -> (TieSet, Unknowns) {
    use rigor::adjust::timeline::CorrectionModel;
    use rigor::adjust::unknowns::UnknownsParams;
    let mut set = block().set.clone();
    let estimate: Vec<String> = estimate.iter().map(|s| s.to_string()).collect();
    let unknowns = Unknowns::for_tie_set(
        &mut set,
        &UnknownsParams {
            estimate: &estimate,
            fixed_strip: Some("L01"),
            prior_sigma: &Default::default(),
            strip_corrections: CorrectionModel::GaussMarkov,
            knot_spacing_s: Some(spacing),
            correlation_s: 20.0,
            across_strips: false,
            knot_residual: false,
        },
    )
    .unwrap();
    (set, unknowns)
}

fn run(acc: &mut dyn Accumulator) -> Solution {
    let b = block();
    run_with(&b.set, &b.unknowns, acc)
}

fn run_with(set: &TieSet, unknowns: &Unknowns, acc: &mut dyn Accumulator) -> Solution {
    let b = block();
    adjust(
        set,
        &b.sensor,
        unknowns,
        &Settings::default(),
        acc,
        &|_, _| {},
    )
    .unwrap()
}

/// Every reduced unknown of `got` within 1 % of its σ of `reference`.
fn assert_same_solution(reference: &Solution, got: &Solution, what: &str) {
    let b = block();
    assert_same_solution_of(&b.set, &b.unknowns, reference, got, what);
}

fn assert_same_solution_of(
    set: &TieSet,
    unknowns: &Unknowns,
    reference: &Solution,
    got: &Solution,
    what: &str,
) {
    let mut worst = 0.0f64;
    for i in 0..reference.x.len() {
        let r = (got.x[i] - reference.x[i]).abs() / reference.sigma(i);
        worst = worst.max(r);
        assert!(
            r < MAX_PARAMETER_SIGMA,
            "{what}: {} differs by {r:.4} σ ({} vs {})",
            unknowns.list[i].label(&set.strip_names),
            got.x[i],
            reference.x[i]
        );
    }
    eprintln!(
        "{what}: worst parameter difference {worst:.2e} σ; σ̂0 {} vs {}, {} vs {} iterations",
        got.sigma0, reference.sigma0, got.iterations, reference.iterations
    );
    assert!((got.sigma0 / reference.sigma0 - 1.0).abs() < 1e-3);
}

#[test]
fn adjustment_with_gpu_or_twin_accumulation_matches_the_cpu_one_to_1_percent_of_sigma() {
    let cpu = run(&mut CpuAccumulator);
    assert!(cpu.converged);
    let twin = run(&mut TwinAccumulator::new());
    assert_same_solution(&cpu, &twin, "f32 twin");
    let Some(gpu) = gpu_for_tests("adjustment_with_gpu_accumulation") else {
        return;
    };
    let g = run(&mut GpuAccumulator::new(gpu).unwrap());
    assert_same_solution(&cpu, &g, "GPU");
}

#[test]
fn cli_adjust_accumulates_on_the_gpu_with_device_gpu() {
    if gpu_for_tests("cli_adjust_accumulates_on_the_gpu_with_device_gpu").is_none() {
        return;
    }
    let b = block();
    let out = Command::new(rigor_bin())
        .args(["adjust", "--device", "gpu", "--no-strips", "--project"])
        .arg(b.dir.join("project.toml"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("accumulating the normal equations on"),
        "{stdout}"
    );
    assert!(b.dir.join("out/adjustment.json").is_file());
}
