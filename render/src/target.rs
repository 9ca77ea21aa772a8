//! Where the renderer draws: per-view GPU buffers ([`ViewBuffers`]), and offscreen
//! [`RenderTarget`]s (task cameras) that own their images as well.

use bytemuck::Zeroable;
use wgpu::util::DeviceExt;

use crate::geometry::GeometryKey;

/// Colour format of offscreen targets: gamma-encoded RGBA, what cameras record.
pub const COLOR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;
/// Format of the metric depth image camera targets carry.
pub const DEPTH_IMAGE_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::R32Float;
/// Format of the depth buffer (also what the window's egui pass must be given).
pub const DEPTH_BUFFER_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

/// Per-view uniforms, laid out as `View` in `scene.wgsl`.
#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
pub(crate) struct ViewUniform {
    pub view_proj: [[f32; 4]; 4],
    pub view: [[f32; 4]; 4],
    pub light_dir: [f32; 4],
    pub eye: [f32; 4],
}

/// The GPU data of one view, filled by [`crate::SceneRenderer::prepare`] and drawn by
/// [`crate::SceneRenderer::record`]. Each view has its own, so several can be drawn in one
/// submission.
pub struct ViewBuffers {
    pub(crate) uniform: wgpu::Buffer,
    pub(crate) bind_group: wgpu::BindGroup,
    pub(crate) instances: Option<wgpu::Buffer>,
    pub(crate) lines: Option<wgpu::Buffer>,
    /// Instances per mesh, in buffer order.
    pub(crate) batches: Vec<(GeometryKey, u32)>,
    pub(crate) line_vertices: u32,
}

impl ViewBuffers {
    pub(crate) fn new(device: &wgpu::Device, layout: &wgpu::BindGroupLayout) -> Self {
        let uniform = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("view uniform"),
            contents: bytemuck::bytes_of(&ViewUniform::zeroed()),
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        });
        let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("view"),
            layout,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: uniform.as_entire_binding(),
            }],
        });
        Self {
            uniform,
            bind_group,
            instances: None,
            lines: None,
            batches: Vec::new(),
            line_vertices: 0,
        }
    }
}

/// An offscreen camera image (colour, and metric depth if asked for) and its view buffers.
pub struct RenderTarget {
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// The colour image, in [`COLOR_FORMAT`].
    pub color: wgpu::Texture,
    /// The view the colour image is rendered through.
    pub color_view: wgpu::TextureView,
    /// The metric depth image (in [`DEPTH_IMAGE_FORMAT`]) and its view, if asked for.
    pub depth_image: Option<(wgpu::Texture, wgpu::TextureView)>,
    pub(crate) depth_buffer_view: wgpu::TextureView,
    pub(crate) buffers: ViewBuffers,
}

impl RenderTarget {
    /// Allocates a `width` × `height` target (at least 1 × 1), with a depth image if `depth`.
    pub(crate) fn new(
        device: &wgpu::Device,
        layout: &wgpu::BindGroupLayout,
        width: u32,
        height: u32,
        depth: bool,
    ) -> Self {
        let (width, height) = (width.max(1), height.max(1));
        let size = wgpu::Extent3d {
            width,
            height,
            depth_or_array_layers: 1,
        };
        let texture = |label, format, usage| {
            let texture = device.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size,
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats: &[],
            });
            let view = texture.create_view(&Default::default());
            (texture, view)
        };
        let readable = wgpu::TextureUsages::RENDER_ATTACHMENT
            | wgpu::TextureUsages::COPY_SRC
            | wgpu::TextureUsages::TEXTURE_BINDING;
        let (color, color_view) = texture("camera colour", COLOR_FORMAT, readable);
        let depth_image =
            depth.then(|| texture("camera depth image", DEPTH_IMAGE_FORMAT, readable));
        let (_, depth_buffer_view) = texture(
            "camera depth buffer",
            DEPTH_BUFFER_FORMAT,
            wgpu::TextureUsages::RENDER_ATTACHMENT,
        );
        Self {
            width,
            height,
            color,
            color_view,
            depth_image,
            depth_buffer_view,
            buffers: ViewBuffers::new(device, layout),
        }
    }
}
