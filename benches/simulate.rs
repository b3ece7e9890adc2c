//! Simulation throughput in pulses per second: ray casting alone (one chunk in memory) and a
//! whole 1 M-pulse strip written to disk (the `strip` preset: SBETs, smrmsg, binary
//! observations, true points as LAS, control, planes).

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use rigor::simulate::output::CHUNK;
use rigor::simulate::{SimConfig, Simulation, write_block};

fn benches(c: &mut Criterion) {
    let sim = Simulation::new(SimConfig::preset("strip").unwrap()).unwrap();
    let truth = sim.strip_truth(0);
    let n = sim.pulse_count(0);
    let mut g = c.benchmark_group("simulate");
    g.sample_size(10);
    g.throughput(Throughput::Elements(CHUNK));
    g.bench_function("cast_chunk_all_cores", |b| {
        b.iter(|| sim.cast(0, &truth, 0, CHUNK))
    });
    g.throughput(Throughput::Elements(n));
    let dir = tempfile::tempdir().unwrap();
    g.bench_function("strip_1M_pulses_to_disk", |b| {
        b.iter(|| write_block(&sim, dir.path(), &|_, _, _| {}).unwrap())
    });
    g.finish();
}

criterion_group!(simulate, benches);
criterion_main!(simulate);
