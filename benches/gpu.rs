//! GPU kernel against the CPU, side by side in one run, in points per second: the f64 CPU
//! reference and the f32 twin on all cores, the GPU kernel alone (inputs already on the device)
//! and with transfers (pack, upload, compute, readback, unpack), with and without covariance.
//! GPU rows are skipped, with a message, when no adapter exists.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use rigor::georef::cpu::SigmaModel;
use rigor::georef::twin::{self, Host};
use rigor::georef::{GeorefPoint, georeference_par};
use rigor::gpu::{GpuGeoreferencer, georeference::DEFAULT_CHUNK, gpu_for_tests};
use rigor::sensor::Sensor;
use rigor::simulate::flat::FlatLine;
use rigor::trajectory::{Trajectory, sbet};

const SENSOR: &str = "[scanner]\nangle_factor = 2.0\nrange_offset_m = 0.02\n[mounting]\nboresight_deg = [0.01, -0.02, 0.05]\nlever_arm_m = [0.2, -0.1, -0.8]\n";

fn benches(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    let sensor = Sensor::from_toml(SENSOR).unwrap();
    // 2.62 s at 400 kHz: 1 Mi pulses, one default GPU chunk.
    let line = FlatLine::typical(2.62);
    let epochs = line.trajectory();
    let n = line.pulse_count().min(DEFAULT_CHUNK as u64);
    let pulses = line.pulses(&sensor, &epochs, 0, n);
    let path = dir.path().join("l.out");
    sbet::write(&path, epochs.iter().cloned()).unwrap();
    let trajectory = Trajectory::load(&path, None, None).unwrap();
    let model = sensor.model();
    let sigma_model = SigmaModel::from_sensor(&sensor);
    let mut out = vec![GeorefPoint::default(); pulses.len()];
    let mut gpu = gpu_for_tests("GPU benchmark rows")
        .map(|g| GpuGeoreferencer::new(g, DEFAULT_CHUNK).unwrap());
    if let Some(g) = &gpu {
        eprintln!("GPU rows on: {}", g.gpu().describe());
    }

    let mut group = c.benchmark_group("georeference");
    group.throughput(Throughput::Elements(n));
    group.sample_size(10);
    for (label, sigma) in [
        ("points", None),
        ("points_and_covariance", Some(&sigma_model)),
    ] {
        let host = Host::new(&model, sigma, &trajectory);
        group.bench_function(BenchmarkId::new("cpu_f64_all_cores", label), |b| {
            b.iter(|| {
                georeference_par(&model, sigma, &trajectory.interpolator(), &pulses, &mut out)
            })
        });
        group.bench_function(BenchmarkId::new("twin_f32_all_cores", label), |b| {
            b.iter(|| twin::georeference_par(&host, &pulses, &mut out, twin::TWIN_CHUNK))
        });
        if let Some(g) = gpu.as_mut() {
            assert!(g.prepare_kernel_only(&host, &pulses));
            group.bench_function(BenchmarkId::new("gpu_kernel_only", label), |b| {
                b.iter(|| g.dispatch_prepared())
            });
            group.bench_function(BenchmarkId::new("gpu_with_transfers", label), |b| {
                b.iter(|| g.run(&host, &pulses, &mut out).unwrap())
            });
            // Where the host's time goes in one run: packing, waiting for the device, unpacking.
            g.run(&host, &pulses, &mut out).unwrap();
            let st = g.stats;
            eprintln!(
                "gpu_with_transfers/{label}: {} chunks, host pack {:.1} ms ({:.0} M pulses/s), wait {:.1} ms, unpack {:.1} ms ({:.0} M pulses/s)",
                st.chunks,
                st.pack_s * 1e3,
                n as f64 / st.pack_s / 1e6,
                st.wait_s * 1e3,
                st.unpack_s * 1e3,
                n as f64 / st.unpack_s / 1e6
            );
        }
    }
    group.finish();
}

criterion_group!(gpu_benches, benches);
criterion_main!(gpu_benches);
