//! The GPU the renderer draws with: the window's device when there is a window, or one
//! opened headless (recording without a window, tests, benchmarks).

use wgpu::{Device, Queue};

/// Why the renderer could not start.
#[derive(Debug, thiserror::Error)]
pub enum GpuError {
    #[error(
        "no graphics adapter found ({0}); install a Vulkan driver (on Debian: mesa-vulkan-drivers)"
    )]
    NoAdapter(#[from] wgpu::RequestAdapterError),
    #[error("the graphics adapter refused a device: {0}")]
    NoDevice(#[from] wgpu::RequestDeviceError),
}

/// A device and its queue, shared with the window's renderer when there is one.
#[derive(Clone, Debug)]
pub struct Gpu {
    pub device: Device,
    pub queue: Queue,
    /// The adapter's name and backend, for logs and benchmark reports.
    pub adapter: String,
}

impl Gpu {
    /// Wraps an existing device (the window's).
    pub fn new(device: Device, queue: Queue, adapter: String) -> Self {
        Self {
            device,
            queue,
            adapter,
        }
    }

    /// Opens a device without any window or display (`WGPU_BACKEND` and friends are honoured).
    pub fn headless() -> Result<Self, GpuError> {
        let mut descriptor = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
        if std::env::var_os("WGPU_BACKEND").is_none() {
            // Vulkan / Metal / DX12; GL without a display only logs driver errors.
            descriptor.backends = wgpu::Backends::PRIMARY;
        }
        let instance = wgpu::Instance::new(descriptor);
        let adapter = pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
            power_preference: wgpu::PowerPreference::HighPerformance,
            force_fallback_adapter: false,
            compatible_surface: None,
            apply_limit_buckets: false,
        }))?;
        let info = adapter.get_info();
        let (device, queue) =
            pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
                label: Some("tandem headless"),
                required_features: wgpu::Features::empty(),
                required_limits:
                    wgpu::Limits::downlevel_defaults().using_resolution(adapter.limits()),
                ..Default::default()
            }))?;
        Ok(Self::new(
            device,
            queue,
            format!("{} ({:?})", info.name, info.backend),
        ))
    }
}
