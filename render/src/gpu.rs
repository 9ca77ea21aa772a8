//! The GPU the renderer draws with: the window's device when there is a window, or one
//! opened headless (recording without a window, tests, benchmarks).

use std::sync::{Arc, Mutex};

use wgpu::{Device, Queue};

/// Why the renderer could not start.
#[derive(Debug, thiserror::Error)]
pub enum GpuError {
    /// No graphics adapter could be found.
    #[error(
        "no graphics adapter found ({0}); install a Vulkan driver (on Debian: mesa-vulkan-drivers)"
    )]
    NoAdapter(wgpu::RequestAdapterError),
    /// The adapter would not open a device.
    #[error("the graphics adapter refused a device: {0}")]
    NoDevice(wgpu::RequestDeviceError),
}

impl From<wgpu::RequestAdapterError> for GpuError {
    fn from(error: wgpu::RequestAdapterError) -> Self {
        Self::NoAdapter(error)
    }
}

impl From<wgpu::RequestDeviceError> for GpuError {
    fn from(error: wgpu::RequestDeviceError) -> Self {
        Self::NoDevice(error)
    }
}

/// A device and its queue, shared with the window's renderer when there is one.
#[derive(Clone, Debug)]
pub struct Gpu {
    /// The device that resources and pipelines are created on.
    pub device: Device,
    /// The device's queue, for uploads and command submission.
    pub queue: Queue,
    /// The adapter's name and backend, for logs and benchmark reports.
    pub adapter: String,
    /// The first error the device reported since the last [`Gpu::take_error`] (headless
    /// devices only: a window's device reports to the window).
    errors: Arc<Mutex<Option<String>>>,
}

impl Gpu {
    /// Wraps an existing device (the window's).
    pub fn new(device: Device, queue: Queue, adapter: String) -> Self {
        Self {
            device,
            queue,
            adapter,
            errors: Arc::default(),
        }
    }

    /// The error the device reported, if any, since the last call.
    pub fn take_error(&self) -> Option<String> {
        self.errors.lock().ok().and_then(|mut e| e.take())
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
        let gpu = Self::new(device, queue, format!("{} ({:?})", info.name, info.backend));
        // Errors become values the renderer's users report, instead of wgpu's default
        // handler, which panics.
        let errors = gpu.errors.clone();
        gpu.device.on_uncaptured_error(Arc::new(move |error| {
            tracing::error!("graphics device: {error}");
            if let Ok(mut slot) = errors.lock() {
                slot.get_or_insert_with(|| error.to_string());
            }
        }));
        let errors = gpu.errors.clone();
        gpu.device.set_device_lost_callback(move |reason, message| {
            if let Ok(mut slot) = errors.lock() {
                slot.get_or_insert_with(|| format!("graphics device lost ({reason:?}): {message}"));
            }
        });
        Ok(gpu)
    }
}
