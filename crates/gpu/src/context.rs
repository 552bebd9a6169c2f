//! The wgpu device: opening it (with a clear error where there is no adapter), buffers checked
//! against the adapter's limits before they are made, uploads, read-backs and pipelines.

use bytemuck::Pod;
use std::borrow::Cow;
use std::sync::mpsc;
use wgpu::util::DeviceExt;

/// Threads per workgroup of every particle kernel: the Rust side's dispatch size and, through
/// the header `grid::shader` prepends, the WGSL constant `WORKGROUP_SIZE` of every
/// `@workgroup_size` and `linear_index` (the prefix sum has its own block size).
pub const WORKGROUP_SIZE: u32 = 64;

/// A kernel as device profiles see it: its label and the group its time is reported under —
/// the id of the term it computes (`dem.contact`, …) or a shared stage (`crate::step::group`).
/// Declared where the kernel is dispatched, so a kernel cannot fall into another's group.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Kernel {
    /// The term id or the shared stage.
    pub group: &'static str,
    /// The dispatch's label (also in wgpu's error messages).
    pub label: &'static str,
}

impl Kernel {
    /// The kernel `label` of `group`.
    pub const fn new(group: &'static str, label: &'static str) -> Self {
        Kernel { group, label }
    }
}

/// The device time of one dispatch of a profile.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProfiledKernel {
    /// The term id or shared stage of the kernel.
    pub group: &'static str,
    /// The kernel's label.
    pub label: &'static str,
    /// Device time, s.
    pub seconds: f64,
}

/// What can go wrong on the GPU path. None of these is a panic: callers report them.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum GpuError {
    /// No adapter: no GPU driver, no Vulkan/Metal/DX12 loader, or the backend excluded by
    /// `WGPU_BACKEND`.
    #[error(
        "no GPU adapter ({0}); on Linux without a GPU install Mesa's lavapipe \
         (apt-get install mesa-vulkan-drivers libvulkan1), or run on the CPU backend"
    )]
    NoAdapter(String),
    /// The adapter refused a device with the limits loam asks for.
    #[error("the GPU adapter {adapter} refused a device: {reason}")]
    Device {
        /// Adapter name.
        adapter: String,
        /// wgpu's reason.
        reason: String,
    },
    /// A buffer would exceed what the adapter can bind or allocate.
    #[error(
        "{what}: {bytes} bytes exceed the adapter's {limit_name} of {limit} bytes \
         ({adapter}); use fewer particles or the CPU backend"
    )]
    BufferTooLarge {
        /// What the buffer holds.
        what: &'static str,
        /// Bytes it needs.
        bytes: u64,
        /// The limit it exceeds.
        limit: u64,
        /// Which limit.
        limit_name: &'static str,
        /// Adapter name.
        adapter: String,
    },
    /// More particles (or cells) than a kernel can index.
    #[error("{what}: {count} exceeds the GPU kernels' limit of {limit}; use the CPU backend")]
    TooMany {
        /// What is counted.
        what: &'static str,
        /// How many there are.
        count: u64,
        /// The largest count the kernels take.
        limit: u64,
    },
    /// A dispatch would need more workgroups than the adapter allows.
    #[error("{what}: {items} items need more than {limit} × {limit} workgroups of {size}")]
    TooManyWorkgroups {
        /// The kernel.
        what: &'static str,
        /// Items to process.
        items: u64,
        /// Workgroup size.
        size: u32,
        /// The adapter's `max_compute_workgroups_per_dimension`.
        limit: u32,
    },
    /// A model option the GPU kernels do not have.
    #[error("{0} is not on the GPU backend; run this scene on the CPU backend")]
    Unsupported(String),
    /// A kernel group was used out of order (e.g. stepped before a state was uploaded): a
    /// bug in the caller, reported instead of a panic.
    #[error("GPU backend used out of order: {0}")]
    Order(&'static str),
    /// wgpu reported a validation or out-of-memory error.
    #[error("GPU error in {what}: {reason}")]
    Wgpu {
        /// Where.
        what: &'static str,
        /// wgpu's message.
        reason: String,
    },
}

/// An open wgpu device and its queue.
#[derive(Debug)]
pub struct Gpu {
    device: wgpu::Device,
    queue: wgpu::Queue,
    info: wgpu::AdapterInfo,
    limits: wgpu::Limits,
    /// Per-dispatch timestamps while a profile is being taken ([`Gpu::start_profile`]).
    profiler: std::sync::Mutex<Option<Profiler>>,
}

/// Timestamp queries around each dispatch (adapters with `TIMESTAMP_QUERY`).
#[derive(Debug)]
struct Profiler {
    query_set: wgpu::QuerySet,
    labels: Vec<Kernel>,
}

/// Dispatches one profile records at most (two timestamps each).
const PROFILE_DISPATCHES: u32 = 2048;

/// The environment variable that turns a missing adapter into a test failure (CI sets it).
pub const REQUIRE_GPU_VAR: &str = "LOAM_REQUIRE_GPU";

/// Prints `SKIPPED test: why` on standard error (not captured by the test harness), or panics
/// where `LOAM_REQUIRE_GPU=1`, so that CI fails instead of skipping.
pub fn skip_test(test: &str, why: &GpuError) {
    let msg = format!("SKIPPED {test}: {why}. Set {REQUIRE_GPU_VAR}=1 to make this a failure.");
    if std::env::var_os(REQUIRE_GPU_VAR).is_some_and(|v| v == "1") {
        panic!("{REQUIRE_GPU_VAR}=1 but {}", msg.replacen("SKIPPED ", "", 1));
    }
    use std::io::Write;
    let _ = writeln!(std::io::stderr(), "{msg}");
}

impl Gpu {
    /// Opens the best adapter wgpu finds (`WGPU_BACKEND`, `WGPU_ADAPTER_NAME` and friends are
    /// honoured) with the adapter's own limits, so that large storage bindings are available
    /// where the hardware has them.
    pub fn open() -> Result<Gpu, GpuError> {
        let instance = wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle_from_env());
        let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::from_env().unwrap_or(wgpu::PowerPreference::HighPerformance),
            force_fallback_adapter: false,
            compatible_surface: None,
            apply_limit_buckets: false,
        }))
        .map_err(|e| GpuError::NoAdapter(e.to_string()))?;
        let info = adapter.get_info();
        let limits = adapter.limits();
        // Timestamps where the adapter has them (loam-bench-gpu's per-kernel times).
        let features = adapter.features() & wgpu::Features::TIMESTAMP_QUERY;
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("loam"),
            required_features: features,
            required_limits: limits.clone(),
            ..Default::default()
        }))
        .map_err(|e| GpuError::Device {
            adapter: info.name.clone(),
            reason: e.to_string(),
        })?;
        Ok(Gpu {
            device,
            queue,
            info,
            limits,
            profiler: std::sync::Mutex::new(None),
        })
    }

    /// Opens the device for a test, or prints why the test is skipped and returns `None`.
    /// With `LOAM_REQUIRE_GPU=1` (CI) a missing adapter panics, so that the test fails.
    pub fn open_for_test(test: &str) -> Option<Gpu> {
        match Gpu::open() {
            Ok(gpu) => Some(gpu),
            Err(e) => {
                skip_test(test, &e);
                None
            }
        }
    }

    /// The adapter's name, backend and type, e.g. `llvmpipe (LLVM 15.0.6, 256 bits) (Vulkan, Cpu)`.
    pub fn adapter_description(&self) -> String {
        format!(
            "{} ({:?}, {:?})",
            self.info.name, self.info.backend, self.info.device_type
        )
    }

    /// The device's limits (those of the adapter).
    pub fn limits(&self) -> &wgpu::Limits {
        &self.limits
    }

    pub(crate) fn device(&self) -> &wgpu::Device {
        &self.device
    }

    pub(crate) fn queue(&self) -> &wgpu::Queue {
        &self.queue
    }

    /// Refuses a storage buffer of `bytes` that the adapter could not bind, with the numbers.
    pub fn check_storage(&self, what: &'static str, bytes: u64) -> Result<(), GpuError> {
        let too_large = |limit: u64, limit_name| GpuError::BufferTooLarge {
            what,
            bytes,
            limit,
            limit_name,
            adapter: self.info.name.clone(),
        };
        if bytes > self.limits.max_storage_buffer_binding_size {
            return Err(too_large(
                self.limits.max_storage_buffer_binding_size,
                "max_storage_buffer_binding_size",
            ));
        }
        if bytes > self.limits.max_buffer_size {
            return Err(too_large(self.limits.max_buffer_size, "max_buffer_size"));
        }
        Ok(())
    }

    /// A zeroed storage buffer of `bytes` (at least 16: one `vec4`), usable as copy source and
    /// target.
    pub(crate) fn storage(&self, what: &'static str, bytes: u64) -> Result<wgpu::Buffer, GpuError> {
        let bytes = bytes.max(16);
        self.check_storage(what, bytes)?;
        Ok(self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(what),
            size: bytes,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        }))
    }

    /// A storage buffer of packed positions ([`crate::pack_positions`]) for the grid and the
    /// kernels that read positions.
    pub fn upload_positions(&self, what: &'static str, packed: &[[f32; 4]]) -> Result<wgpu::Buffer, GpuError> {
        self.upload(what, packed)
    }

    /// A storage buffer holding `data` (zeros when `data` is empty).
    pub(crate) fn upload<T: Pod>(&self, what: &'static str, data: &[T]) -> Result<wgpu::Buffer, GpuError> {
        let bytes: &[u8] = bytemuck::cast_slice(data);
        if bytes.is_empty() {
            return self.storage(what, 16);
        }
        self.check_storage(what, bytes.len() as u64)?;
        Ok(self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(what),
            contents: bytes,
            usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_SRC | wgpu::BufferUsages::COPY_DST,
        }))
    }

    /// A uniform buffer holding `value`.
    pub(crate) fn uniform<T: Pod>(&self, what: &'static str, value: &T) -> wgpu::Buffer {
        self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(what),
            contents: bytemuck::bytes_of(value),
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        })
    }

    /// Copies the first `len` elements of `buffer` back to the host (waits for the queue).
    pub fn read_back<T: Pod>(&self, what: &'static str, buffer: &wgpu::Buffer, len: usize) -> Result<Vec<T>, GpuError> {
        self.read_back_all(what, &[buffer], len)
    }

    /// The first `len` elements of each of `buffers`, concatenated: one copy each into one
    /// staging buffer, one wait.
    pub(crate) fn read_back_all<T: Pod>(
        &self,
        what: &'static str,
        buffers: &[&wgpu::Buffer],
        len: usize,
    ) -> Result<Vec<T>, GpuError> {
        let bytes = (len * std::mem::size_of::<T>()) as u64;
        if buffers.is_empty() || bytes == 0 {
            return Ok(Vec::new());
        }
        let staging = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("read-back"),
            size: bytes * buffers.len() as u64,
            usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let mut encoder = self.device.create_command_encoder(&Default::default());
        for (k, b) in buffers.iter().enumerate() {
            encoder.copy_buffer_to_buffer(b, 0, &staging, k as u64 * bytes, bytes);
        }
        self.queue.submit([encoder.finish()]);
        let (tx, rx) = mpsc::channel();
        staging.map_async(wgpu::MapMode::Read, .., move |r| {
            let _ = tx.send(r);
        });
        self.wait(what)?;
        let wgpu_err = |reason: String| GpuError::Wgpu { what, reason };
        rx.recv()
            .map_err(|e| wgpu_err(e.to_string()))?
            .map_err(|e| wgpu_err(e.to_string()))?;
        let out = {
            let view = staging.get_mapped_range(..).map_err(|e| wgpu_err(e.to_string()))?;
            bytemuck::cast_slice::<u8, T>(&view).to_vec()
        };
        staging.unmap();
        Ok(out)
    }

    /// Waits until the queue is idle.
    pub fn wait(&self, what: &'static str) -> Result<(), GpuError> {
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map(|_| ())
            .map_err(|e| GpuError::Wgpu {
                what,
                reason: e.to_string(),
            })
    }

    /// The compute pipeline of `entry_point` in `source` (WGSL), its bind-group layout derived
    /// from the shader, with the shader's bindings by name (read with naga, so the numbers are
    /// written once, in the WGSL). Shader errors are programming errors; they are returned, not
    /// panicked.
    pub(crate) fn pipeline(&self, what: &'static str, source: &str, entry_point: &str) -> Result<Pipeline, GpuError> {
        let bindings = ShaderBindings::read(what, source, entry_point)?;
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let module = self.device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some(what),
            source: wgpu::ShaderSource::Wgsl(Cow::Borrowed(source)),
        });
        let pipeline = self.device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
            label: Some(what),
            layout: None,
            module: &module,
            entry_point: Some(entry_point),
            compilation_options: Default::default(),
            cache: None,
        });
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(GpuError::Wgpu {
                what,
                reason: e.to_string(),
            });
        }
        Ok(Pipeline {
            pipeline,
            what,
            bindings,
        })
    }

    /// A bind group for group 0 of `pipeline`, each buffer at the binding of its WGSL name.
    /// Names the module declares but this entry point does not use are left out, so one list
    /// serves every entry point of a module; a name the module lacks, or a binding the entry
    /// point uses and the list lacks, is an error naming it.
    pub(crate) fn bind(
        &self,
        pipeline: &Pipeline,
        buffers: &[(&str, &wgpu::Buffer)],
    ) -> Result<wgpu::BindGroup, GpuError> {
        let numbered = pipeline.bindings.number(pipeline.what, buffers)?;
        self.bind_numbered(pipeline, &numbered)
    }

    /// A bind group for group 0 of `pipeline` with each buffer at its binding number.
    fn bind_numbered(
        &self,
        pipeline: &wgpu::ComputePipeline,
        buffers: &[(u32, &wgpu::Buffer)],
    ) -> Result<wgpu::BindGroup, GpuError> {
        let entries: Vec<wgpu::BindGroupEntry<'_>> = buffers
            .iter()
            .map(|(i, b)| wgpu::BindGroupEntry {
                binding: *i,
                resource: b.as_entire_binding(),
            })
            .collect();
        // Inside an error scope: a binding the shader lacks, or one it needs left out, is a
        // validation error returned with the binding numbers, not a panic of wgpu's
        // uncaptured-error handler.
        let scope = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let group = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: None,
            layout: &pipeline.get_bind_group_layout(0),
            entries: &entries,
        });
        match pollster::block_on(scope.pop()) {
            None => Ok(group),
            Some(e) => {
                let bindings: Vec<u32> = buffers.iter().map(|(i, _)| *i).collect();
                Err(GpuError::Wgpu {
                    what: "bind group",
                    reason: format!("bindings {bindings:?}: {e}"),
                })
            }
        }
    }

    /// Workgroup counts `(x, y)` covering `items` with workgroups of `size`: one row of up to
    /// the adapter's per-dimension limit, more rows beyond it. Shaders linearise
    /// `workgroup_id.x + workgroup_id.y * num_workgroups.x`.
    pub(crate) fn workgroups(&self, what: &'static str, items: u64, size: u32) -> Result<(u32, u32), GpuError> {
        let groups = items.div_ceil(size as u64).max(1);
        let limit = self.limits.max_compute_workgroups_per_dimension;
        let x = groups.min(limit as u64);
        let y = groups.div_ceil(x);
        if y > limit as u64 {
            return Err(GpuError::TooManyWorkgroups {
                what,
                items,
                size,
                limit,
            });
        }
        Ok((x as u32, y as u32))
    }

    /// True when the adapter can time dispatches (`TIMESTAMP_QUERY`).
    pub fn has_timestamps(&self) -> bool {
        self.device.features().contains(wgpu::Features::TIMESTAMP_QUERY)
    }

    /// Starts timing every dispatch (up to 2048) on the device's clock; false (and nothing
    /// is timed) when the adapter has no timestamp queries.
    pub fn start_profile(&self) -> bool {
        if !self.has_timestamps() {
            return false;
        }
        let query_set = self.device.create_query_set(&wgpu::QuerySetDescriptor {
            label: Some("dispatch timestamps"),
            ty: wgpu::QueryType::Timestamp,
            count: 2 * PROFILE_DISPATCHES,
        });
        *self.profiler.lock().unwrap_or_else(|e| e.into_inner()) = Some(Profiler {
            query_set,
            labels: Vec::new(),
        });
        true
    }

    /// Ends the profile: the device time (s) of each dispatch since [`Gpu::start_profile`], by
    /// its label, in dispatch order (empty without a profile).
    pub fn take_profile(&self) -> Result<Vec<ProfiledKernel>, GpuError> {
        let Some(p) = self.profiler.lock().unwrap_or_else(|e| e.into_inner()).take() else {
            return Ok(Vec::new());
        };
        let n = 2 * p.labels.len() as u32;
        if n == 0 {
            return Ok(Vec::new());
        }
        let resolve = self.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("timestamps"),
            size: 8 * n as u64,
            usage: wgpu::BufferUsages::QUERY_RESOLVE | wgpu::BufferUsages::COPY_SRC,
            mapped_at_creation: false,
        });
        let mut encoder = self.device.create_command_encoder(&Default::default());
        encoder.resolve_query_set(&p.query_set, 0..n, &resolve, 0);
        self.queue.submit([encoder.finish()]);
        let ticks: Vec<u64> = self.read_back("timestamps", &resolve, n as usize)?;
        let period = f64::from(self.queue.get_timestamp_period()) * 1e-9;
        Ok(p.labels
            .iter()
            .enumerate()
            .map(|(k, kernel)| ProfiledKernel {
                group: kernel.group,
                label: kernel.label,
                seconds: ticks[2 * k + 1].saturating_sub(ticks[2 * k]) as f64 * period,
            })
            .collect())
    }

    /// Binds `buffers` to `pipeline` ([`Gpu::bind`]), dispatches it over `items` items in
    /// workgroups of `size` and submits: one kernel on its own.
    pub(crate) fn run_kernel(
        &self,
        kernel: Kernel,
        pipeline: &Pipeline,
        buffers: &[(&str, &wgpu::Buffer)],
        items: u64,
        size: u32,
    ) -> Result<(), GpuError> {
        let bind = self.bind(pipeline, buffers)?;
        let mut encoder = self.device.create_command_encoder(&Default::default());
        self.dispatch(&mut encoder, kernel, pipeline, &bind, items, size)?;
        self.queue().submit([encoder.finish()]);
        Ok(())
    }

    /// Copies the first `bytes` of each `(from, to)` pair of buffers, in one submission.
    pub(crate) fn copy_buffers(&self, pairs: &[(&wgpu::Buffer, &wgpu::Buffer)], bytes: u64) {
        let mut encoder = self.device.create_command_encoder(&Default::default());
        for (from, to) in pairs {
            encoder.copy_buffer_to_buffer(from, 0, to, 0, bytes);
        }
        self.queue().submit([encoder.finish()]);
    }

    /// Records a dispatch of `pipeline` over `items` items into `encoder`.
    pub(crate) fn dispatch(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        kernel: Kernel,
        pipeline: &wgpu::ComputePipeline,
        bind_group: &wgpu::BindGroup,
        items: u64,
        size: u32,
    ) -> Result<(), GpuError> {
        let what = kernel.label;
        let (x, y) = self.workgroups(what, items, size)?;
        let mut profiler = self.profiler.lock().unwrap_or_else(|e| e.into_inner());
        let timestamp_writes = match profiler.as_mut() {
            Some(p) if (p.labels.len() as u32) < PROFILE_DISPATCHES => {
                let k = 2 * p.labels.len() as u32;
                p.labels.push(kernel);
                Some(wgpu::ComputePassTimestampWrites {
                    query_set: &p.query_set,
                    beginning_of_pass_write_index: Some(k),
                    end_of_pass_write_index: Some(k + 1),
                })
            }
            _ => None,
        };
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some(what),
            timestamp_writes,
        });
        pass.set_pipeline(pipeline);
        pass.set_bind_group(0, bind_group, &[]);
        pass.dispatch_workgroups(x, y, 1);
        Ok(())
    }
}

/// A compute pipeline with its shader's bindings by name ([`Gpu::pipeline`]); it derefs to
/// the wgpu pipeline.
#[derive(Debug)]
pub(crate) struct Pipeline {
    pipeline: wgpu::ComputePipeline,
    what: &'static str,
    bindings: ShaderBindings,
}

impl std::ops::Deref for Pipeline {
    type Target = wgpu::ComputePipeline;

    fn deref(&self) -> &wgpu::ComputePipeline {
        &self.pipeline
    }
}

/// The group-0 bindings of a WGSL module, by name: all the module declares, and those one
/// entry point uses (naga's reflection of the source, as wgpu derives the layout).
#[derive(Debug, Clone, Default)]
pub(crate) struct ShaderBindings {
    /// `(name, binding)` of every group-0 variable of the module.
    declared: Vec<(String, u32)>,
    /// The bindings the entry point uses.
    used: Vec<u32>,
}

impl ShaderBindings {
    /// Reads the bindings of `entry_point` in `source`.
    pub(crate) fn read(what: &'static str, source: &str, entry_point: &str) -> Result<Self, GpuError> {
        let wrong = |reason: String| GpuError::Wgpu { what, reason };
        let module = naga::front::wgsl::parse_str(source).map_err(|e| wrong(e.emit_to_string(source)))?;
        let info = naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::all())
            .validate(&module)
            .map_err(|e| wrong(e.emit_to_string(source)))?;
        let ep = module
            .entry_points
            .iter()
            .position(|e| e.name == entry_point)
            .ok_or_else(|| wrong(format!("no entry point `{entry_point}`")))?;
        let uses = info.get_entry_point(ep);
        let mut bindings = ShaderBindings::default();
        for (handle, var) in module.global_variables.iter() {
            let (Some(name), Some(b)) = (var.name.as_ref(), var.binding.as_ref()) else {
                continue;
            };
            if b.group != 0 {
                continue;
            }
            bindings.declared.push((name.clone(), b.binding));
            if !uses[handle].is_empty() {
                bindings.used.push(b.binding);
            }
        }
        Ok(bindings)
    }

    /// The binding number of each named buffer that the entry point uses.
    pub(crate) fn number<'a, B>(
        &self,
        what: &'static str,
        buffers: &[(&str, &'a B)],
    ) -> Result<Vec<(u32, &'a B)>, GpuError> {
        let wrong = |reason: String| GpuError::Wgpu { what, reason };
        let mut numbered = Vec::with_capacity(self.used.len());
        for (name, buffer) in buffers {
            let Some((_, b)) = self.declared.iter().find(|(n, _)| n == name) else {
                return Err(wrong(format!("the shader has no binding `{name}`")));
            };
            if self.used.contains(b) {
                numbered.push((*b, *buffer));
            }
        }
        let missing: Vec<&str> = self
            .declared
            .iter()
            .filter(|(_, b)| self.used.contains(b) && !numbered.iter().any(|(n, _)| n == b))
            .map(|(n, _)| n.as_str())
            .collect();
        match missing.is_empty() {
            true => Ok(numbered),
            false => Err(wrong(format!("no buffer for the binding(s) {missing:?}"))),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::ShaderBindings;

    const TWO_ENTRIES: &str = "
        @group(0) @binding(0) var<storage, read> a: array<f32>;
        @group(0) @binding(3) var<storage, read_write> b: array<f32>;
        @group(0) @binding(5) var<storage, read_write> c: array<f32>;
        @compute @workgroup_size(64) fn first(@builtin(global_invocation_id) i: vec3<u32>) { b[i.x] = a[i.x]; }
        @compute @workgroup_size(64) fn second(@builtin(global_invocation_id) i: vec3<u32>) { c[i.x] = 1.0; }
    ";

    /// Names resolve to the WGSL's binding numbers; a name the entry point does not use is left
    /// out; a misspelt name or a used binding without a buffer is an error naming it. No
    /// adapter needed (numbers stand in for the buffers).
    #[test]
    fn bindings_are_resolved_by_name_from_the_shader() {
        let first = ShaderBindings::read("test", TWO_ENTRIES, "first").unwrap();
        let second = ShaderBindings::read("test", TWO_ENTRIES, "second").unwrap();
        assert_eq!(first.used, vec![0, 3]);
        assert_eq!(second.used, vec![5]);
        let (x, y, z) = (1u8, 2u8, 3u8);
        let all = [("c", &z), ("b", &y), ("a", &x)];
        let numbers = |b: &ShaderBindings, list: &[(&str, &u8)]| {
            b.number("test", list)
                .map(|v| v.into_iter().map(|(k, buf)| (k, *buf)).collect::<Vec<_>>())
                .map_err(|e| e.to_string())
        };
        assert_eq!(numbers(&first, &all).unwrap(), vec![(3, 2), (0, 1)]);
        assert_eq!(numbers(&second, &all).unwrap(), vec![(5, 3)]);
        let misspelt = numbers(&first, &[("a", &x), ("bb", &y)]).unwrap_err();
        assert!(misspelt.contains("no binding `bb`"), "{misspelt}");
        let missing = numbers(&first, &[("a", &x)]).unwrap_err();
        assert!(missing.contains("[\"b\"]"), "{missing}");
        assert!(ShaderBindings::read("test", TWO_ENTRIES, "third").is_err());
    }
}
