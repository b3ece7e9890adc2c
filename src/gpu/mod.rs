//! The GPU side: which device computes (`--device auto|cpu|gpu`, env `RIGOR_DEVICE`), the
//! adapter and its limits, and the kernels' drivers ([`georeference`]).
//!
//! Every kernel in `shaders/` has a CPU twin listed in [`KERNELS`]; tests check that the list and
//! the directory agree and that every shader validates with naga, without any device.

pub mod georeference;
pub mod moments;
pub mod twin_math;

use std::fmt;
use std::str::FromStr;

use crate::{Error, Result};

pub use georeference::GpuGeoreferencer;
pub use moments::GpuMoments;

/// Kernel name (`shaders/<name>.wgsl`) → its CPU twin (source file and function), so that a
/// shader without a twin fails the tests.
pub const KERNELS: &[Kernel] = &[
    Kernel {
        name: "georeference",
        source: concat!(
            include_str!("../../shaders/common/trig.wgsl"),
            include_str!("../../shaders/georeference.wgsl")
        ),
        twin_file: "src/georef/twin.rs",
        twin_fn: "georeference",
    },
    Kernel {
        name: "accumulate",
        source: concat!(
            include_str!("../../shaders/common/trig.wgsl"),
            include_str!("../../shaders/accumulate.wgsl")
        ),
        twin_file: "src/adjust/twin.rs",
        twin_fn: "accumulate",
    },
    Kernel {
        name: "cell_moments",
        source: include_str!("../../shaders/cell_moments.wgsl"),
        twin_file: "src/planes/moments_twin.rs",
        twin_fn: "cell_moments_f32",
    },
];

/// One GPU kernel and where its CPU twin lives.
#[derive(Debug, Clone, Copy)]
pub struct Kernel {
    pub name: &'static str,
    /// The WGSL text, compiled into the binary: `shaders/<name>.wgsl`, after the shared
    /// `shaders/common/*.wgsl` it uses (WGSL has no include).
    pub source: &'static str,
    pub twin_file: &'static str,
    pub twin_fn: &'static str,
}

/// A device buffer of `size` bytes, at least 16 (wgpu rejects empty bindings, and 16 covers
/// the alignment of any struct the kernels bind).
pub fn buffer(
    device: &wgpu::Device,
    label: &str,
    size: u64,
    usage: wgpu::BufferUsages,
) -> wgpu::Buffer {
    device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: size.max(16),
        usage,
        mapped_at_creation: false,
    })
}

/// A bind group with `buffers` at bindings 0, 1, … in order (how every kernel declares them).
pub fn bind_in_order(
    device: &wgpu::Device,
    label: &str,
    layout: &wgpu::BindGroupLayout,
    buffers: &[&wgpu::Buffer],
) -> wgpu::BindGroup {
    let entries: Vec<wgpu::BindGroupEntry> = buffers
        .iter()
        .enumerate()
        .map(|(i, b)| wgpu::BindGroupEntry {
            binding: i as u32,
            resource: b.as_entire_binding(),
        })
        .collect();
    device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some(label),
        layout,
        entries: &entries,
    })
}

/// The kernel `name`'s WGSL source.
pub fn kernel_source(name: &str) -> Option<&'static str> {
    KERNELS.iter().find(|k| k.name == name).map(|k| k.source)
}

/// Where georeferencing runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DeviceChoice {
    /// A hardware GPU when one exists, else the CPU (with one line on stderr).
    Auto,
    /// The f64 CPU reference.
    #[default]
    Cpu,
    /// A GPU adapter (software ones such as lavapipe included); an error when there is none.
    Gpu,
}

impl FromStr for DeviceChoice {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s.trim().to_ascii_lowercase().as_str() {
            "auto" => Ok(DeviceChoice::Auto),
            "cpu" => Ok(DeviceChoice::Cpu),
            "gpu" => Ok(DeviceChoice::Gpu),
            other => Err(Error::Usage(format!(
                "device '{other}': expected auto, cpu or gpu"
            ))),
        }
    }
}

impl fmt::Display for DeviceChoice {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            DeviceChoice::Auto => "auto",
            DeviceChoice::Cpu => "cpu",
            DeviceChoice::Gpu => "gpu",
        })
    }
}

impl DeviceChoice {
    /// The flag's value, else `RIGOR_DEVICE`, else the CPU reference.
    pub fn resolve(flag: Option<DeviceChoice>) -> Result<DeviceChoice> {
        if let Some(d) = flag {
            return Ok(d);
        }
        match std::env::var("RIGOR_DEVICE") {
            Ok(v) if !v.trim().is_empty() => v.parse().map_err(|e: Error| {
                Error::Usage(format!("environment variable RIGOR_DEVICE: {e}"))
            }),
            _ => Ok(DeviceChoice::Cpu),
        }
    }
}

/// A command encoder holding one compute pass: `pipeline` with `bind_group` at group 0 over
/// `groups` (x, y) workgroups. Every kernel's driver records its dispatch through this.
pub fn compute_pass_encoder(
    device: &wgpu::Device,
    label: &str,
    pipeline: &wgpu::ComputePipeline,
    bind_group: &wgpu::BindGroup,
    groups: (u32, u32),
) -> wgpu::CommandEncoder {
    let mut enc = device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: None });
    {
        let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some(label),
            timestamp_writes: None,
        });
        pass.set_pipeline(pipeline);
        pass.set_bind_group(0, bind_group, &[]);
        pass.dispatch_workgroups(groups.0, groups.1, 1);
    }
    enc
}

/// An opened adapter, device and queue.
pub struct Gpu {
    pub adapter: wgpu::Adapter,
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub info: wgpu::AdapterInfo,
    pub limits: wgpu::Limits,
}

impl Gpu {
    /// Compiles kernel `name` of [`KERNELS`] (entry point `main`) into a compute pipeline, with
    /// its bind-group layout 0: the one place every GPU driver builds its pipeline.
    pub fn kernel_pipeline(
        &self,
        name: &str,
    ) -> crate::Result<(wgpu::ComputePipeline, wgpu::BindGroupLayout)> {
        let source = kernel_source(name)
            .ok_or_else(|| crate::Error::Internal(format!("{name} kernel missing")))?;
        let module = self
            .device
            .create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(name),
                source: wgpu::ShaderSource::Wgsl(source.into()),
            });
        let pipeline = self
            .device
            .create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(name),
                layout: None,
                module: &module,
                entry_point: Some("main"),
                compilation_options: Default::default(),
                cache: None,
            });
        let layout = pipeline.get_bind_group_layout(0);
        Ok((pipeline, layout))
    }

    /// The largest storage buffer one binding may hold (bytes).
    pub fn max_binding(&self) -> u64 {
        self.limits
            .max_storage_buffer_binding_size
            .min(self.limits.max_buffer_size)
    }
}

impl fmt::Debug for Gpu {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Gpu").field("info", &self.info).finish()
    }
}

/// True for software rasterisers (lavapipe, SwiftShader, WARP): correct but slower than the
/// CPU path, so `auto` does not pick them.
pub fn is_software(info: &wgpu::AdapterInfo) -> bool {
    info.device_type == wgpu::DeviceType::Cpu
}

fn instance() -> wgpu::Instance {
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
    // Vulkan, Metal, DX12: the GL backend lacks what compute needs on some drivers.
    desc.backends = wgpu::Backends::PRIMARY;
    wgpu::Instance::new(desc)
}

/// Every adapter the primary backends find.
pub fn adapters() -> Vec<wgpu::AdapterInfo> {
    pollster::block_on(instance().enumerate_adapters(wgpu::Backends::PRIMARY))
        .iter()
        .map(|a| a.get_info())
        .collect()
}

impl Gpu {
    /// Blocks until submission `idx` has finished (and its buffers' map callbacks ran).
    pub fn wait(&self, idx: wgpu::SubmissionIndex) -> Result<()> {
        self.device
            .poll(wgpu::PollType::Wait {
                submission_index: Some(idx),
                timeout: None,
            })
            .map(|_| ())
            .map_err(|e| Error::Internal(format!("GPU poll failed: {e}")))
    }

    /// Opens the best adapter (hardware before software); `None` when there is none, or only
    /// software ones and `hardware_only`.
    pub fn open(hardware_only: bool) -> Result<Option<Gpu>> {
        let inst = instance();
        let mut all = pollster::block_on(inst.enumerate_adapters(wgpu::Backends::PRIMARY));
        let rank = |a: &wgpu::Adapter| match a.get_info().device_type {
            wgpu::DeviceType::DiscreteGpu => 0,
            wgpu::DeviceType::IntegratedGpu => 1,
            wgpu::DeviceType::VirtualGpu => 2,
            wgpu::DeviceType::Other => 3,
            wgpu::DeviceType::Cpu => 4,
        };
        all.sort_by_key(rank);
        let Some(adapter) = all
            .into_iter()
            .find(|a| !(hardware_only && is_software(&a.get_info())))
        else {
            return Ok(None);
        };
        let limits = adapter.limits();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("rigor"),
            required_features: wgpu::Features::empty(),
            required_limits: limits.clone(),
            ..Default::default()
        }))
        .map_err(|e| Error::Internal(format!("GPU device could not be opened: {e}")))?;
        Ok(Some(Gpu {
            info: adapter.get_info(),
            adapter,
            device,
            queue,
            limits,
        }))
    }

    /// Opens what `choice` asks for: `None` for the CPU; for `auto` without a hardware GPU also
    /// `None`, with one line on stderr the first time in the process; for `gpu` without any
    /// adapter a usage error (exit 2).
    pub fn for_choice(choice: DeviceChoice) -> Result<Option<Gpu>> {
        match choice {
            DeviceChoice::Cpu => Ok(None),
            DeviceChoice::Gpu => Gpu::open(false)?.map(Some).ok_or_else(|| {
                Error::Usage(
                    "--device gpu: no GPU adapter found (none on the Vulkan, Metal or DX12 \
                     backends; on Linux without a GPU install Mesa's lavapipe: \
                     apt-get install mesa-vulkan-drivers); use --device cpu or auto"
                        .into(),
                )
            }),
            DeviceChoice::Auto => {
                // Looked for once per process: the demo asks at every step, and neither the
                // answer nor the notice changes between them.
                static NO_HARDWARE: std::sync::atomic::AtomicBool =
                    std::sync::atomic::AtomicBool::new(false);
                if NO_HARDWARE.load(std::sync::atomic::Ordering::Relaxed) {
                    return Ok(None);
                }
                let gpu = Gpu::open(true)?;
                if gpu.is_none() && !NO_HARDWARE.swap(true, std::sync::atomic::Ordering::Relaxed) {
                    eprintln!(
                        "rigor: no hardware GPU adapter found; computing on the CPU (--device gpu uses a software adapter such as lavapipe if one exists)"
                    );
                }
                Ok(gpu)
            }
        }
    }

    /// The adapter, backend, limits and features, for `rigor info --device`.
    pub fn describe(&self) -> String {
        let i = &self.info;
        let l = &self.limits;
        let mib = |b: u64| b as f64 / (1024.0 * 1024.0);
        format!(
            "adapter: {} ({:?}{})\nbackend: {:?}, driver: {} {}\nlimits: storage binding {:.0} MiB, buffer {:.0} MiB, {} storage buffers per stage, {} workgroups per dimension, {} invocations per workgroup, {} B workgroup memory\nfeatures: {:?}",
            i.name,
            i.device_type,
            if is_software(i) { ", software" } else { "" },
            i.backend,
            i.driver,
            i.driver_info,
            mib(l.max_storage_buffer_binding_size),
            mib(l.max_buffer_size),
            l.max_storage_buffers_per_shader_stage,
            l.max_compute_workgroups_per_dimension,
            l.max_compute_invocations_per_workgroup,
            l.max_compute_workgroup_storage_size,
            self.adapter.features()
        )
    }
}

/// For tests: whether a missing adapter must fail (`RIGOR_REQUIRE_GPU=1`, set by CI).
pub fn gpu_required() -> bool {
    std::env::var("RIGOR_REQUIRE_GPU").is_ok_and(|v| v == "1")
}

/// For tests and benches: any adapter (software included), or `None` after a loud message;
/// panics when `RIGOR_REQUIRE_GPU=1` so CI cannot skip silently.
pub fn gpu_for_tests(what: &str) -> Option<Gpu> {
    match Gpu::open(false) {
        Ok(Some(g)) => Some(g),
        other => {
            let why = match other {
                Err(e) => e.to_string(),
                _ => "no adapter".into(),
            };
            assert!(
                !gpu_required(),
                "{what}: RIGOR_REQUIRE_GPU=1 but no GPU adapter ({why}); install mesa-vulkan-drivers"
            );
            eprintln!(
                "\n*** SKIPPED {what}: no GPU adapter ({why}). Install mesa-vulkan-drivers (lavapipe) to run it; CI sets RIGOR_REQUIRE_GPU=1. ***\n"
            );
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_shader_validates_with_naga() {
        for k in KERNELS {
            let module = naga::front::wgsl::parse_str(k.source)
                .unwrap_or_else(|e| panic!("{}: {}", k.name, e.emit_to_string(k.source)));
            let mut v = naga::valid::Validator::new(
                naga::valid::ValidationFlags::all(),
                naga::valid::Capabilities::empty(),
            );
            v.validate(&module)
                .unwrap_or_else(|e| panic!("{}: {}", k.name, e.emit_to_string(k.source)));
            assert!(
                module.entry_points.iter().any(|e| e.name == "main"),
                "{}: no entry point `main`",
                k.name
            );
        }
    }

    #[test]
    fn every_kernel_has_a_cpu_twin_and_the_list_matches_the_shaders_directory() {
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
        let mut on_disk: Vec<String> = std::fs::read_dir(root.join("shaders"))
            .unwrap()
            .filter_map(|e| {
                let p = e.unwrap().path();
                (p.extension().is_some_and(|x| x == "wgsl"))
                    .then(|| p.file_stem().unwrap().to_string_lossy().into_owned())
            })
            .collect();
        on_disk.sort();
        let mut listed: Vec<String> = KERNELS.iter().map(|k| k.name.to_string()).collect();
        listed.sort();
        assert_eq!(
            on_disk, listed,
            "every shaders/*.wgsl needs an entry in gpu::KERNELS naming its CPU twin"
        );
        for k in KERNELS {
            let disk =
                std::fs::read_to_string(root.join(format!("shaders/{}.wgsl", k.name))).unwrap();
            assert!(
                k.source.ends_with(&disk),
                "{}: compiled-in source is stale",
                k.name
            );
            let twin = std::fs::read_to_string(root.join(k.twin_file))
                .unwrap_or_else(|e| panic!("{}: twin {} missing: {e}", k.name, k.twin_file));
            assert!(
                twin.contains(&format!("pub fn {}(", k.twin_fn)),
                "{}: {} has no `pub fn {}`",
                k.name,
                k.twin_file,
                k.twin_fn
            );
            let shader_path = format!("shaders/{}.wgsl", k.name);
            assert!(
                twin.contains(&format!("Keep in sync with {shader_path}")),
                "{}: the twin does not name its shader",
                k.name
            );
            assert!(
                k.source
                    .contains(&format!("Keep in sync with {}", k.twin_file)),
                "{}: the shader does not name its twin",
                k.name
            );
        }
    }

    #[test]
    fn device_choice_parses_and_rejects_unknown_values() {
        assert_eq!("GPU".parse::<DeviceChoice>().unwrap(), DeviceChoice::Gpu);
        assert_eq!(" auto".parse::<DeviceChoice>().unwrap(), DeviceChoice::Auto);
        let e = "cuda".parse::<DeviceChoice>().unwrap_err();
        assert!(e.is_bad_input() && e.to_string().contains("cuda"));
        assert_eq!(
            DeviceChoice::resolve(Some(DeviceChoice::Gpu)).unwrap(),
            DeviceChoice::Gpu
        );
    }
}
