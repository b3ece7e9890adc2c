//! The GPU driver of `shaders/georeference.wgsl` (CPU twin: `georef::twin::georeference`).
//!
//! A strip streams through fixed-size chunks ([`Host::segments`]), each packed on the CPU
//! relative to its own f64 origin. Two buffer sets ("slots") are allocated once and reused: while
//! the device computes chunk k, the CPU packs chunk k + 1 into the other slot and then unpacks
//! chunk k − 1 from its mapped staging buffer, so packing, upload, compute and readback overlap
//! (double buffering). The chunk size is capped so every binding stays under the adapter's
//! storage-binding limit (128 MiB on lavapipe).

use std::sync::Arc;
use std::sync::atomic::{AtomicU32, Ordering};

use super::Gpu;
use crate::georef::GeorefPoint;
use crate::georef::twin::{
    GpuCov, GpuPoint, GpuPulse, Host, Node, Packed, Params, SigmaNode, WORKGROUP_SIZE,
};
use crate::observations::Pulse;
use crate::{Error, Result};

/// Default pulses per chunk: 1 Mi pulses is 16 MiB up and 40 MiB down, under every binding
/// limit, and large enough to amortise a submission.
pub const DEFAULT_CHUNK: usize = 1 << 20;

const POINT: u64 = std::mem::size_of::<GpuPoint>() as u64;
const COV: u64 = std::mem::size_of::<GpuCov>() as u64;
const PULSE: u64 = std::mem::size_of::<GpuPulse>() as u64;
const NODE: u64 = std::mem::size_of::<Node>() as u64;
const SIGMA: u64 = std::mem::size_of::<SigmaNode>() as u64;

/// One set of buffers and what is in flight in it.
struct Slot {
    params: wgpu::Buffer,
    nodes: wgpu::Buffer,
    node_capacity: u64,
    sigmas: wgpu::Buffer,
    sigma_capacity: u64,
    pulses: wgpu::Buffer,
    points: wgpu::Buffer,
    covs: wgpu::Buffer,
    staging_points: wgpu::Buffer,
    staging_covs: wgpu::Buffer,
    bind_group: wgpu::BindGroup,
    packed: Packed,
    /// The pulse range of `out` this slot's results belong to, the map callbacks' tally
    /// (successes, plus 1 << 16 per failure) and the submission to wait for.
    pending: Option<(
        std::ops::Range<usize>,
        Arc<AtomicU32>,
        wgpu::SubmissionIndex,
    )>,
}

/// Timings of the last [`GpuGeoreferencer::run`] (s): host packing/unpacking and waiting.
#[derive(Debug, Clone, Copy, Default)]
pub struct RunStats {
    pub chunks: usize,
    pub pack_s: f64,
    pub wait_s: f64,
    pub unpack_s: f64,
}

/// The georeference kernel on one device, with its buffers.
pub struct GpuGeoreferencer {
    gpu: Gpu,
    pipeline: wgpu::ComputePipeline,
    layout: wgpu::BindGroupLayout,
    chunk: usize,
    slots: Vec<Slot>,
    pub stats: RunStats,
}

impl std::fmt::Debug for GpuGeoreferencer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GpuGeoreferencer")
            .field("adapter", &self.gpu.info.name)
            .field("chunk", &self.chunk)
            .finish()
    }
}

fn storage(device: &wgpu::Device, label: &str, size: u64, read_write: bool) -> wgpu::Buffer {
    let usage = if read_write {
        wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC
    } else {
        wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST
    };
    super::buffer(device, label, size, usage)
}

fn staging(device: &wgpu::Device, label: &str, size: u64) -> wgpu::Buffer {
    super::buffer(
        device,
        label,
        size,
        wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
    )
}

impl GpuGeoreferencer {
    /// Compiles the kernel and allocates two slots of `chunk` pulses (capped by the limits).
    pub fn new(gpu: Gpu, chunk: usize) -> Result<GpuGeoreferencer> {
        let (pipeline, layout) = gpu.kernel_pipeline("georeference")?;
        let binding = gpu.max_binding();
        let by_binding = (binding / COV.max(POINT).max(PULSE)) as usize;
        let by_dispatch =
            gpu.limits.max_compute_workgroups_per_dimension as usize * WORKGROUP_SIZE as usize;
        let chunk = chunk.clamp(1, by_binding.min(by_dispatch));
        let mut g = GpuGeoreferencer {
            gpu,
            pipeline,
            layout,
            chunk,
            slots: Vec::new(),
            stats: RunStats::default(),
        };
        for k in 0..2 {
            let s = g.new_slot(k, 64, 16);
            g.slots.push(s);
        }
        Ok(g)
    }

    /// Pulses per chunk after the limits.
    pub fn chunk(&self) -> usize {
        self.chunk
    }

    /// The adapter in use.
    pub fn gpu(&self) -> &Gpu {
        &self.gpu
    }

    fn new_slot(&self, k: usize, node_capacity: u64, sigma_capacity: u64) -> Slot {
        let d = &self.gpu.device;
        let n = self.chunk as u64;
        let params = storage(d, "params", std::mem::size_of::<Params>() as u64, false);
        let nodes = storage(d, "nodes", node_capacity * NODE, false);
        let sigmas = storage(d, "sigmas", sigma_capacity * SIGMA, false);
        let pulses = storage(d, "pulses", n * PULSE, false);
        let points = storage(d, "points", n * POINT, true);
        let covs = storage(d, "covs", n * COV, true);
        let bind_group = self.bind(&params, &nodes, &sigmas, &pulses, &points, &covs);
        Slot {
            staging_points: staging(d, &format!("staging points {k}"), n * POINT),
            staging_covs: staging(d, &format!("staging covs {k}"), n * COV),
            params,
            nodes,
            node_capacity,
            sigmas,
            sigma_capacity,
            pulses,
            points,
            covs,
            bind_group,
            packed: Packed::default(),
            pending: None,
        }
    }

    fn bind(
        &self,
        params: &wgpu::Buffer,
        nodes: &wgpu::Buffer,
        sigmas: &wgpu::Buffer,
        pulses: &wgpu::Buffer,
        points: &wgpu::Buffer,
        covs: &wgpu::Buffer,
    ) -> wgpu::BindGroup {
        super::bind_in_order(
            &self.gpu.device,
            "georeference",
            &self.layout,
            &[params, nodes, sigmas, pulses, points, covs],
        )
    }

    /// Grows slot `k`'s trajectory tables when a chunk needs more epochs than they hold.
    fn ensure_tables(&mut self, k: usize) {
        let (nn, ns) = (
            self.slots[k].packed.nodes.len() as u64,
            self.slots[k].packed.sigmas.len() as u64,
        );
        let s = &self.slots[k];
        if nn <= s.node_capacity && ns <= s.sigma_capacity {
            return;
        }
        let (cn, cs) = (
            s.node_capacity.max(nn.next_power_of_two()),
            s.sigma_capacity.max(ns.next_power_of_two()),
        );
        let d = &self.gpu.device;
        let nodes = storage(d, "nodes", cn * NODE, false);
        let sigmas = storage(d, "sigmas", cs * SIGMA, false);
        let s = &self.slots[k];
        let bind_group = self.bind(&s.params, &nodes, &sigmas, &s.pulses, &s.points, &s.covs);
        let s = &mut self.slots[k];
        (s.nodes, s.sigmas, s.bind_group) = (nodes, sigmas, bind_group);
        (s.node_capacity, s.sigma_capacity) = (cn, cs);
    }

    /// Georeferences `pulses` into `out` (same length); returns the count outside the
    /// trajectory. Same results as the twin ([`crate::georef::twin::georeference_par`]) with
    /// the same chunk size, to f32 rounding.
    pub fn run(&mut self, host: &Host, pulses: &[Pulse], out: &mut [GeorefPoint]) -> Result<u64> {
        assert_eq!(pulses.len(), out.len(), "one output per pulse");
        self.stats = RunStats::default();
        let cov = host.with_covariance();
        let mut missed = 0;
        let segments = host.segments(pulses, self.chunk);
        for (i, range) in segments.iter().enumerate() {
            let k = i % 2;
            // Slot k last held chunk i − 2: unpack it while the device works on chunk i − 1,
            // then pack chunk i into it.
            let t = std::time::Instant::now();
            if let Some((r, tally, idx)) = self.slots[k].pending.take() {
                missed += self.finish(k, r, tally, idx, host, pulses, out)?;
            }
            let mut packed = std::mem::take(&mut self.slots[k].packed);
            host.pack(&pulses[range.clone()], &mut packed);
            self.slots[k].packed = packed;
            self.stats.pack_s += t.elapsed().as_secs_f64();
            self.stats.chunks += 1;
            let Some(params) = self.slots[k].packed.params else {
                // Nothing inside the trajectory: no dispatch.
                let t = std::time::Instant::now();
                let s = &self.slots[k];
                missed += host.unpack(
                    &s.packed,
                    &pulses[range.clone()],
                    &[],
                    &[],
                    &mut out[range.clone()],
                );
                self.stats.unpack_s += t.elapsed().as_secs_f64();
                continue;
            };
            self.ensure_tables(k);
            let s = &self.slots[k];
            let q = &self.gpu.queue;
            q.write_buffer(&s.params, 0, bytemuck::bytes_of(&params));
            q.write_buffer(&s.nodes, 0, bytemuck::cast_slice(&s.packed.nodes));
            if !s.packed.sigmas.is_empty() {
                q.write_buffer(&s.sigmas, 0, bytemuck::cast_slice(&s.packed.sigmas));
            }
            q.write_buffer(&s.pulses, 0, bytemuck::cast_slice(&s.packed.pulses));
            let n = range.len() as u64;
            let mut enc = self.encode_dispatch(s, n as u32);
            enc.copy_buffer_to_buffer(&s.points, 0, &s.staging_points, 0, n * POINT);
            if cov {
                enc.copy_buffer_to_buffer(&s.covs, 0, &s.staging_covs, 0, n * COV);
            }
            let idx = q.submit([enc.finish()]);
            let tally = Arc::new(AtomicU32::new(0));
            let map = |b: &wgpu::Buffer, size: u64| {
                let tally = tally.clone();
                b.slice(..size).map_async(wgpu::MapMode::Read, move |r| {
                    tally.fetch_add(if r.is_ok() { 1 } else { 1 << 16 }, Ordering::SeqCst);
                });
            };
            map(&s.staging_points, n * POINT);
            if cov {
                map(&s.staging_covs, n * COV);
            }
            self.slots[k].pending = Some((range.clone(), tally, idx));
        }
        for k in [segments.len() % 2, (segments.len() + 1) % 2] {
            if let Some((r, tally, idx)) = self.slots[k].pending.take() {
                missed += self.finish(k, r, tally, idx, host, pulses, out)?;
            }
        }
        Ok(missed)
    }

    /// Waits for slot `k`'s readback and unpacks it into `out[range]`.
    #[allow(clippy::too_many_arguments)]
    fn finish(
        &mut self,
        k: usize,
        range: std::ops::Range<usize>,
        tally: Arc<AtomicU32>,
        idx: wgpu::SubmissionIndex,
        host: &Host,
        pulses: &[Pulse],
        out: &mut [GeorefPoint],
    ) -> Result<u64> {
        let t = std::time::Instant::now();
        self.gpu.wait(idx)?;
        let cov = host.with_covariance();
        let maps = if cov { 2 } else { 1 };
        // The wait has run the map callbacks.
        if tally.load(Ordering::SeqCst) != maps {
            return Err(Error::Internal("GPU readback failed to map".into()));
        }
        self.stats.wait_s += t.elapsed().as_secs_f64();
        let t = std::time::Instant::now();
        let s = &self.slots[k];
        let n = range.len() as u64;
        let view = |b: &wgpu::Buffer, size: u64| {
            b.slice(..size)
                .get_mapped_range()
                .map_err(|e| Error::Internal(format!("GPU readback: {e}")))
        };
        let missed = {
            let pv = view(&s.staging_points, n * POINT)?;
            let points: &[GpuPoint] = bytemuck::cast_slice(&pv);
            let cv;
            let covs: &[GpuCov] = if cov {
                cv = view(&s.staging_covs, n * COV)?;
                bytemuck::cast_slice(&cv)
            } else {
                &[]
            };
            host.unpack(
                &s.packed,
                &pulses[range.clone()],
                points,
                covs,
                &mut out[range],
            )
        };
        s.staging_points.unmap();
        if cov {
            s.staging_covs.unmap();
        }
        self.stats.unpack_s += t.elapsed().as_secs_f64();
        Ok(missed)
    }

    /// Packs and uploads the first chunk of `pulses` into slot 0 for [`Self::dispatch_prepared`]
    /// (benchmarks of the kernel alone); false when it holds no pulse inside the trajectory.
    pub fn prepare_kernel_only(&mut self, host: &Host, pulses: &[Pulse]) -> bool {
        let mut packed = std::mem::take(&mut self.slots[0].packed);
        host.pack(&pulses[..pulses.len().min(self.chunk)], &mut packed);
        self.slots[0].packed = packed;
        let Some(params) = self.slots[0].packed.params else {
            return false;
        };
        self.ensure_tables(0);
        let s = &self.slots[0];
        let q = &self.gpu.queue;
        q.write_buffer(&s.params, 0, bytemuck::bytes_of(&params));
        q.write_buffer(&s.nodes, 0, bytemuck::cast_slice(&s.packed.nodes));
        if !s.packed.sigmas.is_empty() {
            q.write_buffer(&s.sigmas, 0, bytemuck::cast_slice(&s.packed.sigmas));
        }
        q.write_buffer(&s.pulses, 0, bytemuck::cast_slice(&s.packed.pulses));
        q.submit([]);
        let _ = self.gpu.device.poll(wgpu::PollType::wait_indefinitely());
        true
    }

    /// A command encoder holding the compute pass over `n` pulses of slot `s`.
    fn encode_dispatch(&self, s: &Slot, n: u32) -> wgpu::CommandEncoder {
        super::compute_pass_encoder(
            &self.gpu.device,
            "georeference",
            &self.pipeline,
            &s.bind_group,
            (n.div_ceil(WORKGROUP_SIZE), 1),
        )
    }

    /// One dispatch over slot 0's prepared chunk, waited for: the kernel without transfers.
    pub fn dispatch_prepared(&self) {
        let Some(params) = self.slots[0].packed.params else {
            return;
        };
        let enc = self.encode_dispatch(&self.slots[0], params.n_pulses);
        self.gpu.queue.submit([enc.finish()]);
        let _ = self.gpu.device.poll(wgpu::PollType::wait_indefinitely());
    }
}
