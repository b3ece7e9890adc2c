//! Georeferencing throughput in points per second: the CPU kernel (one thread and all cores)
//! and end to end (binary observations in, LAS out, ECEF and UTM); and the projection of
//! points with σ into output CRSs, rigor's own (UTM by the series per point and by the
//! per-block local fit, geographic) against PROJ's.

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use rayon::prelude::*;
use rigor::crs::Crs;
use rigor::frames::utm::UtmZone;
use rigor::georef::cpu::SigmaModel;
use rigor::georef::output::OutputFrame;
use rigor::georef::{GeorefJob, GeorefPoint, georeference, georeference_par, run};
use rigor::io::las::{ExtraDim, LasOptions, LasPoint, LasWriter};
use rigor::io::laz_chunks::ParChunkCompressor;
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

    // Projection with σ: the georeferenced points of the line (45° N 9° E) into each CRS.
    georeference_par(
        &model,
        Some(&sigma),
        &trajectory.interpolator(),
        &pulses,
        &mut out,
    );
    let points = &out[..out.len().min(200_000)];
    let mut g = c.benchmark_group("project_with_sigma");
    g.throughput(Throughput::Elements(points.len() as u64));
    g.sample_size(10);
    for (name, crs) in [
        ("utm_own", Crs::Utm(UtmZone::new(32, true).unwrap())),
        ("geographic_own", Crs::Geographic),
        ("etrs89_utm32_proj", "EPSG:25832".parse().unwrap()),
        ("lambert93_proj", "EPSG:2154".parse().unwrap()),
        ("ed50_utm32_helmert_proj", "EPSG:23032".parse().unwrap()),
        ("utm32_egm96_geoid_proj", "EPSG:32632+5773".parse().unwrap()),
    ] {
        let frame = OutputFrame::new(crs).unwrap();
        let sum = |p: &GeorefPoint| {
            let (x, s) = frame.project_with_sigma(p);
            x[0] + s.sigma[0]
        };
        g.bench_function(BenchmarkId::new("1_thread", name), |b| {
            b.iter(|| points.iter().map(sum).sum::<f64>())
        });
        g.bench_function(BenchmarkId::new("all_cores", name), |b| {
            b.iter(|| points.par_iter().map(sum).sum::<f64>())
        });
    }
    // UTM through the per-block local fit (`OutputFrame::for_block`, georef's path since issue
    // 18) beside the series per point above (`utm_own`), blocks of 16 384 points as georef
    // takes them, the fits included; and coordinates alone, both ways.
    let frame = OutputFrame::new(Crs::Utm(UtmZone::new(32, true).unwrap())).unwrap();
    let local_xyz = |block: &[GeorefPoint]| {
        let p = frame.for_block(block.iter().map(|g| g.ecef));
        block.iter().map(|g| p.project(g.ecef)[0]).sum::<f64>()
    };
    g.bench_function(BenchmarkId::new("1_thread", "utm_local_blocks"), |b| {
        b.iter(|| {
            points
                .chunks(16_384)
                .map(|k| local_blocks(&frame, k))
                .sum::<f64>()
        })
    });
    g.bench_function(BenchmarkId::new("all_cores", "utm_local_blocks"), |b| {
        b.iter(|| {
            points
                .par_chunks(16_384)
                .map(|k| local_blocks(&frame, k))
                .sum::<f64>()
        })
    });
    // Projected PROJ CRSs take the same fit, PROJ evaluated at its nodes only.
    for (name, crs) in [
        ("lambert93_proj_local_blocks", "EPSG:2154"),
        ("ed50_utm32_helmert_proj_local_blocks", "EPSG:23032"),
        ("utm32_egm96_geoid_proj_local_blocks", "EPSG:32632+5773"),
    ] {
        let proj = OutputFrame::new(crs.parse().unwrap()).unwrap();
        g.bench_function(BenchmarkId::new("1_thread", name), |b| {
            b.iter(|| {
                points
                    .chunks(16_384)
                    .map(|k| local_blocks(&proj, k))
                    .sum::<f64>()
            })
        });
    }
    g.bench_function(BenchmarkId::new("1_thread", "utm_own_coordinates"), |b| {
        b.iter(|| points.iter().map(|g| frame.project(g.ecef)[0]).sum::<f64>())
    });
    g.bench_function(BenchmarkId::new("1_thread", "utm_local_coordinates"), |b| {
        b.iter(|| points.chunks(16_384).map(local_xyz).sum::<f64>())
    });
    g.finish();

    // The LAS/LAZ writer: point by point on one thread (the writer thread's old work) against
    // records encoded in blocks on all cores and appended (`RecordEncoder`, georef's path
    // since issue 18); UTM coordinates with five σ extras, 200 000 points.
    let las_points: Vec<(LasPoint, [f32; 5])> = points
        .iter()
        .map(|g| {
            let (x, s) = frame.project_with_sigma(g);
            let p = LasPoint {
                x: x[0],
                y: x[1],
                z: x[2],
                gps_time: 1.0,
                return_number: 1,
                number_of_returns: 1,
                ..LasPoint::default()
            };
            let e = [s.sigma[0], s.sigma[1], s.sigma[2], s.total_thu, s.total_tvu];
            (p, e.map(|v| v as f32))
        })
        .collect();
    let options = |c: [f64; 3]| LasOptions {
        offset: c.map(|v| (v / 1000.0).round() * 1000.0),
        extra_dims: (0..5).map(|i| ExtraDim::new(format!("e{i}"), "")).collect(),
        ..LasOptions::default()
    };
    let centre = [las_points[0].0.x, las_points[0].0.y, 0.0];
    let mut g = c.benchmark_group("las_writer");
    g.throughput(Throughput::Elements(las_points.len() as u64));
    g.sample_size(10);
    for ext in ["las", "laz"] {
        let out = dir.path().join(format!("w.{ext}"));
        g.bench_function(BenchmarkId::new("point_by_point", ext), |b| {
            b.iter(|| {
                let mut w = LasWriter::create(&out, options(centre)).unwrap();
                for (p, e) in &las_points {
                    w.write(p, e).unwrap();
                }
                w.finish().unwrap()
            })
        });
        g.bench_function(BenchmarkId::new("encoded_blocks_all_cores", ext), |b| {
            b.iter(|| {
                let mut w = LasWriter::create(&out, options(centre)).unwrap();
                let enc = w.encoder();
                let blocks: Vec<_> = las_points
                    .par_chunks(16_384)
                    .map(|block| {
                        let mut r = enc.records(block.len());
                        for (p, e) in block {
                            enc.push(&mut r, p, e).unwrap();
                        }
                        r
                    })
                    .collect();
                for r in &blocks {
                    w.write_records(r).unwrap();
                }
                w.finish().unwrap()
            })
        });
    }
    g.finish();

    // The LAZ compression alone: the same records (format 6 with five f32 σ) through laz-rs's
    // parallel compressor (the old path) and through rigor's, whose extra bytes are coded
    // layer by layer; the outputs are the same bytes.
    let las_path = dir.path().join("records.las");
    let mut w = LasWriter::create(&las_path, options(centre)).unwrap();
    for (p, e) in &las_points {
        w.write(p, e).unwrap();
    }
    w.finish().unwrap();
    let file = std::fs::read(&las_path).unwrap();
    let raw = las::raw::Header::read_from(&file[..]).unwrap();
    let records = &file[raw.offset_to_point_data as usize..];
    let vlr = laz::LazVlrBuilder::default()
        .with_point_format(6, raw.point_data_record_length - 30)
        .unwrap()
        .build();
    let mut g = c.benchmark_group("laz_compression");
    g.throughput(Throughput::Elements(las_points.len() as u64));
    g.sample_size(10);
    g.bench_function("laz_rs_parallel", |b| {
        b.iter(|| {
            let out = std::io::Cursor::new(Vec::with_capacity(records.len() / 2));
            let mut c = laz::ParLasZipCompressor::new(out, vlr.clone()).unwrap();
            c.compress_many(records).unwrap();
            c.done().unwrap();
            c.into_inner().into_inner().len()
        })
    });
    g.bench_function("layered_extra_bytes_parallel", |b| {
        b.iter(|| {
            let out = std::io::Cursor::new(Vec::with_capacity(records.len() / 2));
            let mut c = ParChunkCompressor::new(out, vlr.clone()).unwrap();
            c.compress_many(records).unwrap();
            c.done().unwrap();
            c.into_inner().into_inner().len()
        })
    });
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
        (Crs::Geographic, "las", true),
        ("EPSG:2154".parse().unwrap(), "las", true),
    ] {
        let job = GeorefJob {
            trajectory: Some(sbet_path.clone()),
            sensor: Some(sensor_path.clone()),
            uncertainty,
            ..GeorefJob::new(
                obs_path.clone(),
                crs.clone(),
                dir.path().join(format!("out.{ext}")),
            )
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

/// One block's points with σ through its local fit ([`OutputFrame::for_block`]), the fit
/// included, as georef's compute stage takes them.
fn local_blocks(frame: &OutputFrame, block: &[GeorefPoint]) -> f64 {
    let p = frame.for_block(block.iter().map(|g| g.ecef));
    block
        .iter()
        .map(|g| {
            let (x, s) = p.project_covariance(g.ecef, &g.covariance());
            x[0] + s.sigma[0]
        })
        .sum()
}

criterion_group!(georef_benches, benches);
criterion_main!(georef_benches);
