//! `rigor tpu` throughput in points per second: a delivered strip (rigor's own LAS/LAZ of a
//! flat line, UTM with σ) back to its observations, its σ propagated and written, LAS → LAS and
//! LAZ → LAZ; beside it the forward path that made the same file from binary observations.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use rigor::crs::Crs;
use rigor::delivered::{TpuJob, tpu};
use rigor::georef::{GeorefJob, run};
use rigor::observations::binary::BinaryWriter;
use rigor::sensor::Sensor;
use rigor::simulate::flat::FlatLine;
use rigor::trajectory::sbet;

const SENSOR: &str = "[scanner]\nangle_factor = 2.0\nrange_offset_m = 0.02\n[mounting]\nboresight_deg = [0.01, -0.02, 0.05]\nlever_arm_m = [0.2, -0.1, -0.8]\n";

fn benches(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    let sensor = Sensor::from_toml(SENSOR).unwrap();
    let line = FlatLine::typical(2.5);
    let epochs = line.trajectory();
    let n = line.pulse_count();
    let pulses = line.pulses(&sensor, &epochs, 0, n);
    let sbet_path = dir.path().join("l.out");
    sbet::write(&sbet_path, epochs.iter().cloned()).unwrap();
    let obs_path = dir.path().join("l.obs");
    let mut w = BinaryWriter::create(&obs_path).unwrap();
    w.write(&pulses).unwrap();
    w.finish().unwrap();
    let sensor_path = dir.path().join("sensor.toml");
    std::fs::write(&sensor_path, SENSOR).unwrap();

    let mut g = c.benchmark_group("tpu");
    g.throughput(Throughput::Elements(n));
    g.sample_size(10);
    for ext in ["las", "laz"] {
        let forward = GeorefJob {
            trajectory: Some(sbet_path.clone()),
            sensor: Some(sensor_path.clone()),
            ..GeorefJob::new(
                obs_path.clone(),
                Crs::UtmAuto,
                dir.path().join(format!("delivered.{ext}")),
            )
        };
        g.bench_function(BenchmarkId::new("forward_binary_to", ext), |b| {
            b.iter(|| run(&forward, &|_, _| {}).unwrap())
        });
        let job = TpuJob {
            points: forward.output.clone(),
            trajectory: sbet_path.clone(),
            accuracy: None,
            sensor: sensor_path.clone(),
            gps_week: None,
            crs: None,
            max_along_track: None,
            output: dir.path().join(format!("tpu.{ext}")),
        };
        g.bench_function(BenchmarkId::new("delivered_to", ext), |b| {
            b.iter(|| tpu::run(&job, &|_, _| {}).unwrap())
        });
    }
    g.finish();
}

criterion_group!(group, benches);
criterion_main!(group);
