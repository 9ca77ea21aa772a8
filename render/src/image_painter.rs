//! Camera images drawn into someone else's render pass (the window's), each filling the
//! viewport it is drawn in.
//!
//! egui can show an image as a texture too, but its general shader (blended, dithered) costs
//! a software rasteriser about ten times as much per pixel as this one, and two camera
//! previews are most of the window's textured pixels.

/// The pipeline for one target format.
pub struct ImagePainter {
    pipeline: wgpu::RenderPipeline,
    layout: wgpu::BindGroupLayout,
    sampler: wgpu::Sampler,
    texture_format: wgpu::TextureFormat,
}

/// One image on the GPU, re-filled in place when a new frame of the same size arrives.
pub struct PaintedImage {
    texture: wgpu::Texture,
    bind_group: wgpu::BindGroup,
    size: (u32, u32),
    /// RGBA scratch for the upload (wgpu has no three-channel format).
    rgba: Vec<u8>,
}

impl ImagePainter {
    /// A painter for passes drawing into `target` (with a depth attachment of `depth`, if the
    /// pass has one: the image ignores and keeps depth).
    pub fn new(
        device: &wgpu::Device,
        target: wgpu::TextureFormat,
        depth: Option<wgpu::TextureFormat>,
    ) -> Self {
        let shader = device.create_shader_module(wgpu::include_wgsl!("image.wgsl"));
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("image"),
            entries: &[
                wgpu::BindGroupLayoutEntry {
                    binding: 0,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Texture {
                        sample_type: wgpu::TextureSampleType::Float { filterable: true },
                        view_dimension: wgpu::TextureViewDimension::D2,
                        multisampled: false,
                    },
                    count: None,
                },
                wgpu::BindGroupLayoutEntry {
                    binding: 1,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Filtering),
                    count: None,
                },
            ],
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("image"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let pipeline = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("image"),
            layout: Some(&pipeline_layout),
            vertex: wgpu::VertexState {
                module: &shader,
                entry_point: Some("vs_image"),
                compilation_options: Default::default(),
                buffers: &[],
            },
            primitive: wgpu::PrimitiveState::default(),
            depth_stencil: depth.map(|format| wgpu::DepthStencilState {
                format,
                depth_write_enabled: Some(false),
                depth_compare: Some(wgpu::CompareFunction::Always),
                stencil: Default::default(),
                bias: Default::default(),
            }),
            multisample: Default::default(),
            fragment: Some(wgpu::FragmentState {
                module: &shader,
                entry_point: Some("fs_image"),
                compilation_options: Default::default(),
                targets: &[Some(wgpu::ColorTargetState {
                    format: target,
                    blend: None,
                    write_mask: wgpu::ColorWrites::ALL,
                })],
            }),
            multiview_mask: None,
            cache: None,
        });
        let sampler = device.create_sampler(&wgpu::SamplerDescriptor {
            label: Some("image"),
            mag_filter: wgpu::FilterMode::Linear,
            min_filter: wgpu::FilterMode::Linear,
            ..Default::default()
        });
        // Camera images are gamma-encoded: an sRGB target needs them decoded on sampling (and
        // encodes them again), a plain one takes them as they are.
        let texture_format = if target.is_srgb() {
            wgpu::TextureFormat::Rgba8UnormSrgb
        } else {
            wgpu::TextureFormat::Rgba8Unorm
        };
        Self {
            pipeline,
            layout,
            sampler,
            texture_format,
        }
    }

    /// Uploads an `rgb8` image of `width`×`height` into `slot`, reusing its texture when the
    /// size is unchanged. `rgb` shorter than the size leaves the slot as it was.
    pub fn upload(
        &self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        slot: &mut Option<PaintedImage>,
        width: u32,
        height: u32,
        rgb: &[u8],
    ) {
        let pixels = width as usize * height as usize;
        if width == 0 || height == 0 || rgb.len() < pixels * 3 {
            return;
        }
        if slot
            .as_ref()
            .is_none_or(|image| image.size != (width, height))
        {
            *slot = Some(self.create_image(device, width, height));
        }
        let Some(image) = slot else { return };
        // Alpha stays 255 from the first fill; only colours are copied.
        image.rgba.resize(pixels * 4, 255);
        for (rgba, rgb) in image.rgba.chunks_exact_mut(4).zip(rgb.chunks_exact(3)) {
            rgba[..3].copy_from_slice(rgb);
        }
        queue.write_texture(
            image.texture.as_image_copy(),
            &image.rgba,
            wgpu::TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(4 * width),
                rows_per_image: Some(height),
            },
            image.texture.size(),
        );
    }

    /// Draws `image` over the pass's current viewport.
    pub fn draw(&self, pass: &mut wgpu::RenderPass<'_>, image: &PaintedImage) {
        pass.set_pipeline(&self.pipeline);
        pass.set_bind_group(0, &image.bind_group, &[]);
        pass.draw(0..3, 0..1);
    }

    fn create_image(&self, device: &wgpu::Device, width: u32, height: u32) -> PaintedImage {
        let texture = device.create_texture(&wgpu::TextureDescriptor {
            label: Some("camera image"),
            size: wgpu::Extent3d {
                width,
                height,
                depth_or_array_layers: 1,
            },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: self.texture_format,
            usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
            view_formats: &[],
        });
        let view = texture.create_view(&wgpu::TextureViewDescriptor::default());
        let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("camera image"),
            layout: &self.layout,
            entries: &[
                wgpu::BindGroupEntry {
                    binding: 0,
                    resource: wgpu::BindingResource::TextureView(&view),
                },
                wgpu::BindGroupEntry {
                    binding: 1,
                    resource: wgpu::BindingResource::Sampler(&self.sampler),
                },
            ],
        });
        PaintedImage {
            texture,
            bind_group,
            size: (width, height),
            rgba: Vec::new(),
        }
    }
}
