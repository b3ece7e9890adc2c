//! The GPU driver of `shaders/accumulate.wgsl` (CPU twin: [`super::twin::accumulate`]): the
//! adjustment's pass A on the device.
//!
//! The tie set is packed ([`Packed`]) and uploaded once, at the first pass; each later pass
//! uploads only the state: the constants, the planes, the strip corrections and per point the
//! residuals v and the active flag. The points are split into chunks of whole slices, each
//! under the adapter's storage-binding limit, with their own buffers that stay allocated
//! across iterations. All chunks are dispatched in one submission, their partial sums read
//! back through mapped staging buffers and combined per group in f64.

use std::sync::Arc;
use std::sync::atomic::{AtomicU32, Ordering};

use super::accumulate::{Pass, Sums};
use super::gauss_helmert::Accumulator;
use super::twin::{
    Dyn, ENTRIES, GpuPlane, GpuSlice, GpuStrip, Packed, Params, PointIn, WORKGROUP_SIZE,
};
use crate::gpu::{Gpu, bind_in_order, buffer};
use crate::{Error, Result};

const POINT: u64 = std::mem::size_of::<PointIn>() as u64;
const DYN: u64 = std::mem::size_of::<Dyn>() as u64;
const OUT: u64 = (ENTRIES * 4) as u64;

/// Bytes of `slices` slices' sums (`n_entries` floats each, packed), rounded up to the 8-byte
/// alignment of a mapped range; at most the `slices × OUT` bytes of the buffers.
fn readback(slices: u32, params: &Params) -> u64 {
    (u64::from(slices) * u64::from(params.n_entries) * 4).next_multiple_of(8)
}

/// One chunk of slices and its buffers.
struct Chunk {
    points: std::ops::Range<usize>,
    slices: std::ops::Range<usize>,
    params: wgpu::Buffer,
    dyns: wgpu::Buffer,
    planes: wgpu::Buffer,
    strips: wgpu::Buffer,
    out: wgpu::Buffer,
    staging: wgpu::Buffer,
    bind_group: wgpu::BindGroup,
    host_dyns: Vec<Dyn>,
}

/// What is on the device for one tie set.
struct Uploaded {
    packed: Packed,
    chunks: Vec<Chunk>,
}

/// Pass A on a GPU: implements [`Accumulator`].
pub struct GpuAccumulator {
    gpu: Gpu,
    pipeline: wgpu::ComputePipeline,
    layout: wgpu::BindGroupLayout,
    max_chunk_points: usize,
    uploaded: Option<Uploaded>,
    /// Seconds spent in the last pass: packing the state, and waiting for the device.
    pub last_pack_s: f64,
    pub last_wait_s: f64,
}

impl std::fmt::Debug for GpuAccumulator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GpuAccumulator")
            .field("adapter", &self.gpu.info.name)
            .field("max_chunk_points", &self.max_chunk_points)
            .finish()
    }
}

impl GpuAccumulator {
    /// Compiles the kernel on `gpu`.
    pub fn new(gpu: Gpu) -> Result<GpuAccumulator> {
        let (pipeline, layout) = gpu.kernel_pipeline("accumulate")?;
        let binding = gpu.max_binding();
        // Points per chunk: the point buffer (the largest per point) under the binding limit,
        // and at most 1 Mi points so the output of a chunk stays small too.
        let max_chunk_points = ((binding / POINT) as usize).clamp(64, 1 << 20);
        Ok(GpuAccumulator {
            gpu,
            pipeline,
            layout,
            max_chunk_points,
            uploaded: None,
            last_pack_s: 0.0,
            last_wait_s: 0.0,
        })
    }

    /// The adapter in use.
    pub fn gpu(&self) -> &Gpu {
        &self.gpu
    }

    /// Caps the points per chunk (tests: many chunks from a small tie set).
    pub fn set_max_chunk_points(&mut self, n: usize) {
        self.max_chunk_points = n.max(WORKGROUP_SIZE as usize);
        self.uploaded = None;
    }

    /// Packs the tie set and uploads the fixed data.
    fn upload(&self, pass: &Pass<'_>) -> Uploaded {
        let packed = Packed::new(pass);
        let device = &self.gpu.device;
        let q = &self.gpu.queue;
        let n_planes = pass.planes.len() as u64;
        let n_strips = super::twin::interval_count(pass.strips) as u64;
        let mut chunks = Vec::new();
        let mut first = 0;
        while first < packed.slices.len() {
            let p0 = packed.slices[first].start as usize;
            let mut last = first;
            while last < packed.slices.len() {
                let s = &packed.slices[last];
                if s.start as usize + s.count as usize - p0 > self.max_chunk_points {
                    break;
                }
                last += 1;
            }
            let p1 =
                packed.slices[last - 1].start as usize + packed.slices[last - 1].count as usize;
            let n_slices = (last - first) as u64;
            let storage = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST;
            let points = buffer(
                device,
                "accumulate points",
                (p1 - p0) as u64 * POINT,
                storage,
            );
            q.write_buffer(&points, 0, bytemuck::cast_slice(&packed.points[p0..p1]));
            let local: Vec<GpuSlice> = packed.slices[first..last]
                .iter()
                .map(|s| GpuSlice {
                    start: s.start - p0 as u32,
                    ..*s
                })
                .collect();
            let slices = buffer(
                device,
                "accumulate slices",
                n_slices * std::mem::size_of::<GpuSlice>() as u64,
                storage,
            );
            q.write_buffer(&slices, 0, bytemuck::cast_slice(&local));
            let params = buffer(
                device,
                "accumulate params",
                std::mem::size_of::<Params>() as u64,
                storage,
            );
            let dyns = buffer(device, "accumulate dyns", (p1 - p0) as u64 * DYN, storage);
            let planes = buffer(
                device,
                "accumulate planes",
                n_planes * std::mem::size_of::<GpuPlane>() as u64,
                storage,
            );
            let strips = buffer(
                device,
                "accumulate strips",
                n_strips * std::mem::size_of::<GpuStrip>() as u64,
                storage,
            );
            let out = buffer(
                device,
                "accumulate out",
                n_slices * OUT,
                wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
            );
            let staging = buffer(
                device,
                "accumulate staging",
                n_slices * OUT,
                wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            );
            let bind_group = bind_in_order(
                device,
                "accumulate",
                &self.layout,
                &[&params, &points, &dyns, &planes, &strips, &slices, &out],
            );
            chunks.push(Chunk {
                points: p0..p1,
                slices: first..last,
                params,
                dyns,
                planes,
                strips,
                out,
                staging,
                bind_group,
                host_dyns: vec![Dyn::default(); p1 - p0],
            });
            first = last;
        }
        Uploaded { packed, chunks }
    }
}

impl Accumulator for GpuAccumulator {
    fn accumulate(&mut self, pass: &Pass<'_>) -> Result<Vec<Sums>> {
        if !self
            .uploaded
            .as_ref()
            .is_some_and(|u| u.packed.matches(pass))
        {
            self.uploaded = Some(self.upload(pass));
        }
        let t = std::time::Instant::now();
        let max_x = self.gpu.limits.max_compute_workgroups_per_dimension.max(1);
        let up = self.uploaded.as_mut().expect("uploaded above");
        let base = up.packed.params(pass);
        let planes = up.packed.planes(pass);
        let strips = Packed::strips(pass);
        let q = &self.gpu.queue;
        let mut enc = self
            .gpu
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
        for c in &mut up.chunks {
            let n = c.slices.len() as u32;
            let width = n.clamp(1, max_x);
            let params = Params {
                n_slices: n,
                width,
                ..base
            };
            q.write_buffer(&c.params, 0, bytemuck::bytes_of(&params));
            q.write_buffer(&c.planes, 0, bytemuck::cast_slice(&planes));
            q.write_buffer(&c.strips, 0, bytemuck::cast_slice(&strips));
            Packed::dyns_into(pass, c.points.clone(), &mut c.host_dyns);
            q.write_buffer(&c.dyns, 0, bytemuck::cast_slice(&c.host_dyns));
            {
                let mut cp = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                    label: Some("accumulate"),
                    timestamp_writes: None,
                });
                cp.set_pipeline(&self.pipeline);
                cp.set_bind_group(0, &c.bind_group, &[]);
                cp.dispatch_workgroups(width, n.div_ceil(width), 1);
            }
            enc.copy_buffer_to_buffer(&c.out, 0, &c.staging, 0, readback(n, &base));
        }
        let idx = q.submit([enc.finish()]);
        let tally = Arc::new(AtomicU32::new(0));
        for c in &up.chunks {
            let tally = tally.clone();
            c.staging
                .slice(..readback(c.slices.len() as u32, &base))
                .map_async(wgpu::MapMode::Read, move |r| {
                    tally.fetch_add(if r.is_ok() { 1 } else { 1 << 16 }, Ordering::SeqCst);
                });
        }
        self.last_pack_s = t.elapsed().as_secs_f64();
        let t = std::time::Instant::now();
        self.gpu.wait(idx)?;
        if tally.load(Ordering::SeqCst) != up.chunks.len() as u32 {
            return Err(Error::Internal("GPU readback failed to map".into()));
        }
        self.last_wait_s = t.elapsed().as_secs_f64();
        let m = pass.unknowns.row_len();
        let mut sums = vec![Sums::zeros(m); pass.set.groups.len()];
        for c in &up.chunks {
            let size = readback(c.slices.len() as u32, &base);
            {
                let view = c
                    .staging
                    .slice(..size)
                    .get_mapped_range()
                    .map_err(|e| Error::Internal(format!("GPU readback: {e}")))?;
                let out: &[f32] = bytemuck::cast_slice(&view);
                up.packed.combine_into(m, c.slices.start, out, &mut sums);
            }
            c.staging.unmap();
        }
        Ok(sums)
    }
}
