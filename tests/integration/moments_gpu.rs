//! The per-cell moment accumulation of the plane extraction: the GPU kernel
//! (`shaders/cell_moments.wgsl`) and its f32 CPU twin against an f64 sum, on a 1 M-point strip.
//! Sums about each cell's reference (centre x, y; height of its first point), the frame the
//! kernel works in. GPU parts run on any adapter (lavapipe in CI); without one they skip loudly,
//! or fail under RIGOR_REQUIRE_GPU=1.

use rigor::gpu::{GpuMoments, gpu_for_tests};
use rigor::planes::extract::{
    CellIndex, ExtractConfig, Grid, Moments, extract, extract_from_moments,
};
use rigor::planes::moments_twin::{Host, cell_moments_twin, cell_moments_twin_about_reference};
use rigor::planes::synthetic;

/// Every sum within 1e-5 of the sum of its terms' magnitudes (Σ|x|, Σ|x·y|, …: the scale its
/// rounding error is bounded by; a signed sum such as Σx near 0 has no relative error).
const MAX_REL: f64 = 1e-5;
/// Normals of the cells the extraction can accept (≥ 8 points, planar by its RMS test) within
/// this angle of the f64 ones. (A non-planar cell, a tree crown, has nearly equal eigenvalues and
/// an ill-defined normal; it is rejected whichever sums it came from.)
const MAX_NORMAL_DEG: f64 = 1e-3;

/// f64 sums about each cell's reference, and the magnitude sums that scale their error.
fn reference(pts: &[[f64; 3]], sig: &[[f32; 3]], host: &Host) -> (Vec<Moments>, Vec<Moments>) {
    let cells = host.cells;
    let n = host.reference.len();
    let (mut m, mut a) = (vec![Moments::default(); n], vec![Moments::default(); n]);
    for c in 0..n {
        let r = host.reference[c];
        for &k in cells.points(c) {
            let p = pts[k as usize];
            let q = [p[0] - r[0], p[1] - r[1], p[2] - r[2]];
            m[c].add(q, sig[k as usize]);
            a[c].add(q.map(f64::abs), sig[k as usize]);
        }
    }
    (m, a)
}

fn worst(got: &[Moments], want: &[Moments], mag: &[Moments]) -> f64 {
    let mut w: f64 = 0.0;
    for ((g, r), s) in got.iter().zip(want).zip(mag) {
        assert_eq!(g.n, r.n, "cell counts must agree exactly");
        let pairs = (0..3)
            .map(|k| (g.s[k], r.s[k], s.s[k]))
            .chain((0..6).map(|k| (g.ss[k], r.ss[k], s.ss[k])))
            .chain((0..3).map(|k| (g.sig2[k], r.sig2[k], s.sig2[k])));
        for (x, y, scale) in pairs {
            if scale > 0.0 {
                w = w.max((x - y).abs() / scale);
            }
        }
    }
    w
}

fn worst_normal_deg(got: &[Moments], want: &[Moments], host: &Host) -> f64 {
    let cfg = ExtractConfig::default();
    let mut w: f64 = 0.0;
    for c in 0..want.len() {
        if want[c].n < cfg.min_cell_points {
            continue;
        }
        let r = host.reference[c];
        let (Some(a), Some(b)) = (got[c].fit(r), want[c].fit(r)) else {
            panic!("cell {c}: no fit");
        };
        if b.rms > cfg.rms_factor * b.sigma_n + cfg.rms_floor_m {
            continue;
        }
        let cos: f64 = (0..3).map(|k| a.normal[k] * b.normal[k]).sum();
        w = w.max(cos.abs().min(1.0).acos().to_degrees());
    }
    w
}

#[test]
fn gpu_and_twin_cell_moments_match_f64_on_a_1m_point_strip() {
    let (pts, sig) = synthetic::strip(1_000_000, 11);
    let cell = ExtractConfig::default().cell_m;
    let cells = CellIndex::new(&pts, Grid::covering(&pts, cell));
    let host = Host::new(&pts, Some(&sig), &cells, 0.03);
    let (want, mag) = reference(&pts, &sig, &host);
    // 100 003 points per chunk: ten chunk boundaries, each cutting a cell in two.
    let twin = cell_moments_twin_about_reference(&host, 100_003);
    let (tw, tn) = (
        worst(&twin, &want, &mag),
        worst_normal_deg(&twin, &want, &host),
    );
    println!("twin vs f64: worst relative {tw:.2e}, worst normal {tn:.2e}°");
    assert!(
        tw <= MAX_REL && tn <= MAX_NORMAL_DEG,
        "twin: {tw:e}, {tn:e}°"
    );
    // The twin's drop-in (moments about the cell centres at height 0) extracts what f64 does.
    let twin_centres = cell_moments_twin(&pts, Some(&sig), &cells, 0.03);
    let cfg = ExtractConfig::default();
    let a = extract(&pts, Some(&sig), &cfg);
    let b = extract_from_moments(&pts, Some(&sig), &cfg, &cells, &twin_centres);
    let same = |x: &[rigor::planes::Patch], y: &[rigor::planes::Patch]| {
        let pa: usize = x.iter().map(|p| p.points.len()).sum();
        let pb: usize = y.iter().map(|p| p.points.len()).sum();
        println!("patches {} / {}, points {pa} / {pb}", x.len(), y.len());
        x.len().abs_diff(y.len()) <= x.len() / 100 && pa.abs_diff(pb) <= pa / 1000
    };
    assert!(same(&a, &b), "extraction through the twin differs");

    let Some(gpu) = gpu_for_tests("cell moments GPU vs twin") else {
        return;
    };
    let mut g = GpuMoments::new(gpu, 100_003).unwrap();
    let got = g.about_reference(&host).unwrap();
    let (gw, gn) = (
        worst(&got, &want, &mag),
        worst_normal_deg(&got, &want, &host),
    );
    let gt = worst(&got, &twin, &mag);
    println!(
        "GPU ({}) vs f64: worst relative {gw:.2e}, worst normal {gn:.2e}°; vs twin {gt:.2e}",
        g.gpu().info.name
    );
    assert!(
        gw <= MAX_REL && gn <= MAX_NORMAL_DEG,
        "GPU: {gw:e}, {gn:e}°"
    );
    assert!(gt <= MAX_REL, "GPU vs twin: {gt:e}");
    let c = g.cell_moments(&pts, Some(&sig), &cells, 0.03).unwrap();
    let p = extract_from_moments(&pts, Some(&sig), &cfg, &cells, &c);
    assert!(same(&a, &p), "extraction through the GPU differs");
}
