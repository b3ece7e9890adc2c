//! Georeferencing throughput in points per second: the CPU kernel (one thread and all cores)
//! and end to end (binary observations in, LAS out, ECEF and UTM).

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use rigor::crs::Crs;
use rigor::georef::cpu::SigmaModel;
use rigor::georef::{GeorefJob, GeorefPoint, georeference, georeference_par, run};
use rigor::observations::binary::BinaryWriter;
use rigor::sensor::Sensor;
use rigor::simulate::flat::FlatLine;
use rigor::trajectory::{Trajectory, sbet};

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
    let trajectory = Trajectory::load(&sbet_path, None, None).unwrap();
    let model = sensor.model();
    let mut out = vec![GeorefPoint::default(); pulses.len()];

    let mut g = c.benchmark_group("georef_kernel");
    g.throughput(Throughput::Elements(n));
    g.sample_size(20);
    let sigma = SigmaModel::from_sensor(&sensor);
    for (name, s) in [("coordinates", None), ("with_covariance", Some(&sigma))] {
        g.bench_function(BenchmarkId::new("cpu_1_thread", name), |b| {
            b.iter(|| georeference(&model, s, &mut trajectory.interpolator(), &pulses, &mut out))
        });
        g.bench_function(BenchmarkId::new("cpu_all_cores", name), |b| {
            b.iter(|| georeference_par(&model, s, &trajectory.interpolator(), &pulses, &mut out))
        });
    }
    g.finish();

    let sensor_path = dir.path().join("sensor.toml");
    std::fs::write(&sensor_path, SENSOR).unwrap();
    let mut g = c.benchmark_group("georef_end_to_end");
    g.throughput(Throughput::Elements(n));
    g.sample_size(10);
    for (crs, ext, uncertainty) in [
        (Crs::Ecef, "las", false),
        (Crs::UtmAuto, "las", false),
        (Crs::UtmAuto, "las", true),
        (Crs::UtmAuto, "laz", true),
    ] {
        let job = GeorefJob {
            trajectory: Some(sbet_path.clone()),
            accuracy: None,
            observations: obs_path.clone(),
            sensor: Some(sensor_path.clone()),
            crs,
            output: dir.path().join(format!("out.{ext}")),
            strip_id: 1,
            uncertainty,
            precision_map: None,
            device: rigor::gpu::DeviceChoice::Cpu,
            adjustment: None,
        };
        g.bench_function(
            BenchmarkId::new(
                "binary_to",
                format!("{crs}_{ext}{}", if uncertainty { "_sigma" } else { "" }),
            ),
            |b| b.iter(|| run(&job, &|_, _| {}).unwrap()),
        );
    }
    g.finish();
}

criterion_group!(georef_benches, benches);
criterion_main!(georef_benches);
