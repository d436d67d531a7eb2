//! Finding a GPU: an adapter and device with no window, on Vulkan (a real GPU or lavapipe)
//! and then OpenGL (EGL) as the fallback.

use crate::RenderError;

/// Which wgpu backend to look on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Backend {
    /// Vulkan first, then OpenGL.
    #[default]
    Auto,
    /// Vulkan only (a real GPU, or lavapipe on the CPU).
    Vulkan,
    /// OpenGL ES through EGL only.
    Gl,
}

impl Backend {
    /// Reads `RIGSTREAM_GPU_BACKEND` (`auto`, `vulkan`, `gl`; unset: auto).
    ///
    /// # Errors
    /// [`RenderError::BadBackend`] for another value.
    pub fn from_env() -> Result<Self, RenderError> {
        match std::env::var("RIGSTREAM_GPU_BACKEND") {
            Err(_) => Ok(Self::Auto),
            Ok(v) => match v.to_ascii_lowercase().as_str() {
                "" | "auto" => Ok(Self::Auto),
                "vulkan" | "vk" => Ok(Self::Vulkan),
                "gl" | "gles" | "opengl" => Ok(Self::Gl),
                _ => Err(RenderError::BadBackend(v)),
            },
        }
    }

    fn tries(self) -> &'static [wgpu::Backends] {
        match self {
            Self::Auto => &[wgpu::Backends::VULKAN, wgpu::Backends::GL],
            Self::Vulkan => &[wgpu::Backends::VULKAN],
            Self::Gl => &[wgpu::Backends::GL],
        }
    }
}

/// A device and queue on one adapter.
#[derive(Debug)]
pub struct Gpu {
    /// The device.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    /// What adapter it is (name, backend, driver).
    pub info: wgpu::AdapterInfo,
    /// The limits the device was created with.
    pub limits: wgpu::Limits,
}

impl Gpu {
    /// Finds an adapter on `backend` and opens a device with the adapter's own limits (the
    /// vertex stage reads palettes and morph deltas from storage buffers).
    ///
    /// # Errors
    /// [`RenderError::NoAdapter`] naming what each backend said, [`RenderError::Device`].
    pub fn new(backend: Backend) -> Result<Self, RenderError> {
        let mut tried = Vec::new();
        for &b in backend.tries() {
            let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
            desc.backends = b;
            let instance = wgpu::Instance::new(desc);
            let adapter =
                pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
                    power_preference: wgpu::PowerPreference::HighPerformance,
                    force_fallback_adapter: false,
                    compatible_surface: None,
                    apply_limit_buckets: false,
                }));
            let adapter = match adapter {
                Ok(a) => a,
                Err(e) => {
                    tried.push(format!("{b:?}: {e}"));
                    continue;
                }
            };
            let info = adapter.get_info();
            let downlevel = adapter.get_downlevel_capabilities();
            if !downlevel.flags.contains(
                wgpu::DownlevelFlags::VERTEX_STORAGE | wgpu::DownlevelFlags::COMPUTE_SHADERS,
            ) {
                tried.push(format!(
                    "{b:?}: `{}` lacks storage buffers in vertex shaders or compute shaders",
                    info.name
                ));
                continue;
            }
            let limits = adapter.limits();
            let device = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
                label: Some("rigstream"),
                required_features: wgpu::Features::empty(),
                required_limits: limits.clone(),
                memory_hints: wgpu::MemoryHints::Performance,
                ..Default::default()
            }));
            return match device {
                Ok((device, queue)) => Ok(Self {
                    device,
                    queue,
                    info,
                    limits,
                }),
                Err(e) => Err(RenderError::Device {
                    adapter: info.name,
                    message: e.to_string(),
                }),
            };
        }
        Err(RenderError::NoAdapter {
            tried: tried.join("; "),
        })
    }

    /// One line naming the adapter: `llvmpipe (Vulkan, Cpu, Mesa 22.3.6)`.
    pub fn describe(&self) -> String {
        format!(
            "{} ({:?}, {:?}, {} {})",
            self.info.name,
            self.info.backend,
            self.info.device_type,
            self.info.driver,
            self.info.driver_info
        )
    }

    /// Waits for the queue and turns what the device reported into an error.
    pub(crate) fn wait(&self) -> Result<(), RenderError> {
        self.device
            .poll(wgpu::PollType::wait_indefinitely())
            .map(|_| ())
            .map_err(|e| RenderError::Gpu(e.to_string()))
    }

    /// Reads `size` bytes back from a MAP_READ buffer.
    pub(crate) fn read_buffer(&self, buffer: &wgpu::Buffer) -> Result<Vec<u8>, RenderError> {
        let (tx, rx) = std::sync::mpsc::channel();
        buffer.map_async(wgpu::MapMode::Read, .., move |r| {
            let _ = tx.send(r);
        });
        self.wait()?;
        rx.recv()
            .map_err(|e| RenderError::Gpu(e.to_string()))?
            .map_err(|e| RenderError::Gpu(e.to_string()))?;
        let out = buffer
            .get_mapped_range(..)
            .map_err(|e| RenderError::Gpu(e.to_string()))?
            .to_vec();
        buffer.unmap();
        Ok(out)
    }

    /// Runs `f` inside a validation + out-of-memory error scope and reports what it caught.
    pub(crate) fn scoped<T>(
        &self,
        f: impl FnOnce() -> Result<T, RenderError>,
    ) -> Result<T, RenderError> {
        let oom = self.device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let validation = self.device.push_error_scope(wgpu::ErrorFilter::Validation);
        let out = f();
        let v = pollster::block_on(validation.pop());
        let o = pollster::block_on(oom.pop());
        if let Some(e) = v.or(o) {
            return Err(RenderError::Gpu(e.to_string()));
        }
        out
    }
}
