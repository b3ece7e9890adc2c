//! The GPU driver of `shaders/cell_moments.wgsl` (CPU twin:
//! `planes::moments_twin::cell_moments_f32`): per-cell plane-fit moments of a strip.
//!
//! The host ([`Host`]) packs contiguous ranges of the cell-sorted points into chunks, f32 offsets
//! from each cell's reference; the device sums each cell of a chunk; the host adds the partial
//! sums in f64 and moves them to the cell centres. One buffer set, grown on demand and reused by
//! every chunk; each binding stays under the adapter's storage-binding limit (128 MiB on lavapipe).

use std::sync::Arc;
use std::sync::atomic::{AtomicU32, Ordering};

use super::{Gpu, bind_in_order, buffer};
use crate::planes::extract::{CellIndex, Moments};
use crate::planes::moments_twin::{
    CellSums, Chunk, DEFAULT_CHUNK_POINTS, GpuPoint, Host, Params, WORKGROUP_SIZE,
};
use crate::{Error, Result};

const POINT: u64 = std::mem::size_of::<GpuPoint>() as u64;
const SUMS: u64 = std::mem::size_of::<CellSums>() as u64;

struct Buffers {
    params: wgpu::Buffer,
    offsets: wgpu::Buffer,
    points: wgpu::Buffer,
    sums: wgpu::Buffer,
    staging: wgpu::Buffer,
    /// Capacity in points and in cells.
    points_cap: u64,
    cells_cap: u64,
    bind_group: wgpu::BindGroup,
}

/// The cell-moments kernel on one device, with its buffers.
pub struct GpuMoments {
    gpu: Gpu,
    pipeline: wgpu::ComputePipeline,
    layout: wgpu::BindGroupLayout,
    chunk_points: usize,
    max_cells: usize,
    buffers: Option<Buffers>,
}

impl std::fmt::Debug for GpuMoments {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("GpuMoments")
            .field("adapter", &self.gpu.info.name)
            .field("chunk_points", &self.chunk_points)
            .finish()
    }
}

impl GpuMoments {
    /// Compiles the kernel; chunks of at most `chunk_points` points (capped by the limits).
    pub fn new(gpu: Gpu, chunk_points: usize) -> Result<GpuMoments> {
        let (pipeline, layout) = gpu.kernel_pipeline("cell_moments")?;
        let binding = gpu.max_binding();
        let chunk_points = chunk_points.clamp(1, (binding / POINT) as usize);
        let per_dim = u64::from(gpu.limits.max_compute_workgroups_per_dimension);
        let by_dispatch = per_dim * per_dim * u64::from(WORKGROUP_SIZE);
        let max_cells = (binding / SUMS).min(binding / 4 - 1).min(by_dispatch) as usize;
        Ok(GpuMoments {
            gpu,
            pipeline,
            layout,
            chunk_points,
            max_cells,
            buffers: None,
        })
    }

    /// Opens the kernel on `gpu` with the default chunk size.
    pub fn with_default_chunk(gpu: Gpu) -> Result<GpuMoments> {
        GpuMoments::new(gpu, DEFAULT_CHUNK_POINTS)
    }

    /// The adapter in use.
    pub fn gpu(&self) -> &Gpu {
        &self.gpu
    }

    /// Points per chunk after the limits.
    pub fn chunk_points(&self) -> usize {
        self.chunk_points
    }

    fn ensure(&mut self, points: u64, cells: u64) {
        if let Some(b) = &self.buffers
            && b.points_cap >= points
            && b.cells_cap >= cells
        {
            return;
        }
        let (pc, cc) = match &self.buffers {
            Some(b) => (b.points_cap.max(points), b.cells_cap.max(cells)),
            None => (points, cells),
        };
        let (pc, cc) = (
            pc.next_power_of_two().max(64),
            cc.next_power_of_two().max(64),
        );
        let d = &self.gpu.device;
        let buf = |label: &str, size: u64, usage: wgpu::BufferUsages| buffer(d, label, size, usage);
        let input = wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST;
        let params = buf("params", std::mem::size_of::<Params>() as u64, input);
        let offsets = buf("offsets", (cc + 1) * 4, input);
        let pts = buf("points", pc * POINT, input);
        let sums = buf(
            "sums",
            cc * SUMS,
            wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC,
        );
        let staging = buf(
            "staging sums",
            cc * SUMS,
            wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        );
        let bind_group = bind_in_order(
            d,
            "cell_moments",
            &self.layout,
            &[&params, &offsets, &pts, &sums],
        );
        self.buffers = Some(Buffers {
            params,
            offsets,
            points: pts,
            sums,
            staging,
            points_cap: pc,
            cells_cap: cc,
            bind_group,
        });
    }

    /// One chunk through the device: its partial sums, one per cell of the chunk.
    fn dispatch(&mut self, chunk: &Chunk) -> Result<Vec<CellSums>> {
        let n_cells = u64::from(chunk.params.n_cells);
        if n_cells == 0 {
            return Ok(Vec::new());
        }
        self.ensure(chunk.points.len() as u64, n_cells);
        let b = self.buffers.as_ref().expect("buffers allocated");
        let q = &self.gpu.queue;
        q.write_buffer(&b.params, 0, bytemuck::bytes_of(&chunk.params));
        q.write_buffer(&b.offsets, 0, bytemuck::cast_slice(&chunk.offsets));
        if !chunk.points.is_empty() {
            q.write_buffer(&b.points, 0, bytemuck::cast_slice(&chunk.points));
        }
        let mut enc = super::compute_pass_encoder(
            &self.gpu.device,
            "cell_moments",
            &self.pipeline,
            &b.bind_group,
            self.dispatch_size(n_cells),
        );
        enc.copy_buffer_to_buffer(&b.sums, 0, &b.staging, 0, n_cells * SUMS);
        let idx = q.submit([enc.finish()]);
        let ok = Arc::new(AtomicU32::new(0));
        let flag = ok.clone();
        let slice = b.staging.slice(..n_cells * SUMS);
        slice.map_async(wgpu::MapMode::Read, move |r| {
            flag.store(if r.is_ok() { 1 } else { 2 }, Ordering::SeqCst);
        });
        self.gpu.wait(idx)?;
        if ok.load(Ordering::SeqCst) != 1 {
            return Err(Error::Internal("GPU readback failed to map".into()));
        }
        let out = {
            let view = slice
                .get_mapped_range()
                .map_err(|e| Error::Internal(format!("GPU readback: {e}")))?;
            bytemuck::cast_slice::<u8, CellSums>(&view).to_vec()
        };
        b.staging.unmap();
        Ok(out)
    }

    /// Workgroups in x and y for `cells` invocations.
    fn dispatch_size(&self, cells: u64) -> (u32, u32) {
        let groups = cells.div_ceil(u64::from(WORKGROUP_SIZE));
        let per_dim = u64::from(self.gpu.limits.max_compute_workgroups_per_dimension);
        if groups <= per_dim {
            (groups as u32, 1)
        } else {
            (per_dim as u32, groups.div_ceil(per_dim) as u32)
        }
    }

    /// Every cell's moments about its reference ([`Host::reference`]), chunk by chunk, the
    /// partial sums combined in f64. Same results as
    /// [`crate::planes::moments_twin::cell_moments_twin_about_reference`] with the same chunk
    /// size, to f32 rounding.
    pub fn about_reference(&mut self, host: &Host) -> Result<Vec<Moments>> {
        let mut acc = vec![Moments::default(); host.reference.len()];
        let mut chunk = Chunk::default();
        for range in host.chunks(self.chunk_points, self.max_cells) {
            host.pack(range, &mut chunk);
            let sums = self.dispatch(&chunk)?;
            host.combine(&chunk, &sums, &mut acc);
        }
        Ok(acc)
    }

    /// Every cell's moments about its centre: the drop-in for
    /// [`crate::planes::extract::cell_moments`].
    pub fn cell_moments(
        &mut self,
        points: &[[f64; 3]],
        sigma: Option<&[[f32; 3]]>,
        cells: &CellIndex,
        default_sigma: f32,
    ) -> Result<Vec<Moments>> {
        let host = Host::new(points, sigma, cells, default_sigma);
        let about = self.about_reference(&host)?;
        Ok(host.to_centres(&about))
    }
}
