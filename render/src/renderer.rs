//! The scene renderer: lit, instanced shapes with a depth buffer, plus unlit overlay lines.
//! A view is prepared (its buffers uploaded) and then recorded into a render pass: the
//! renderer's own for task cameras ([`SceneRenderer::draw_camera`]), or the window's egui
//! pass for the viewport, so the viewport's pixels are shaded once.

use std::collections::BTreeMap;
use std::collections::HashMap;

use std::sync::Arc;

use tandem_sim::description::Shape;
use tandem_sim::mesh::TriangleMesh;
use tandem_sim::scene::Visual;
use tandem_sim::{Mat3, Vector};
use wgpu::util::DeviceExt;

use crate::geometry::{GeometryKey, Vertex, geometry_of, tessellate};
use crate::lines::{LineVertex, Lines};
use crate::target::{
    COLOR_FORMAT, DEPTH_BUFFER_FORMAT, DEPTH_IMAGE_FORMAT, RenderTarget, ViewBuffers, ViewUniform,
};
use crate::view::Pinhole;

/// Background of camera images (gamma-encoded RGB, as stored): a pale grey sky.
pub const BACKGROUND: [f64; 3] = [0.52, 0.58, 0.66];
/// Direction towards the key light (world frame): high, from the front left.
pub const LIGHT_DIR: [f32; 3] = [0.4, 0.3, 0.85];

/// One shape instance as the shape pipeline reads it.
#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
struct Instance {
    model: [[f32; 4]; 4],
    normal: [[f32; 3]; 3],
    color: [f32; 4],
}

/// A mesh on the GPU.
struct GpuMesh {
    vertices: wgpu::Buffer,
    indices: wgpu::Buffer,
    index_count: u32,
    /// A loaded mesh's data, held so its address (its key) cannot be reused by another mesh
    /// while it is cached.
    _source: Option<Arc<TriangleMesh>>,
    /// The [`SceneRenderer::prepare`] call that last drew it.
    last_used: u64,
}

/// Loaded meshes not drawn for this many prepares are dropped from the GPU (a robot that
/// was replaced).
const MESH_EVICTION_PREPARES: u64 = 600;

/// Where a pipeline draws: the colour format, and whether a metric depth image is written
/// too (task cameras) or overlay lines are drawn (the viewport).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Surface {
    /// Format of the colour attachment.
    pub color: wgpu::TextureFormat,
    /// Whether a metric depth image is written too (and overlay lines left out).
    pub depth_image: bool,
}

impl Surface {
    /// A task camera: gamma RGBA, with or without metric depth.
    pub const fn camera(depth_image: bool) -> Surface {
        Surface {
            color: COLOR_FORMAT,
            depth_image,
        }
    }
}

/// The pipelines of one [`Surface`] (overlay lines only where there is no depth image: the
/// cameras record no overlays).
struct Pipelines {
    /// Built-in primitives: closed and wound outwards, so back faces are culled (half the
    /// triangles a software rasteriser sets up).
    closed_shapes: wgpu::RenderPipeline,
    /// Loaded meshes, drawn two-sided.
    open_shapes: wgpu::RenderPipeline,
    lines: Option<wgpu::RenderPipeline>,
}

/// Pipelines and the meshes of every shape seen so far. One per device.
pub struct SceneRenderer {
    device: wgpu::Device,
    queue: wgpu::Queue,
    shader: wgpu::ShaderModule,
    view_layout: wgpu::BindGroupLayout,
    layout: wgpu::PipelineLayout,
    pipelines: HashMap<Surface, Pipelines>,
    /// `None`: the shape has nothing to draw (a mesh without triangles).
    meshes: HashMap<GeometryKey, Option<GpuMesh>>,
    prepares: u64,
}

impl SceneRenderer {
    /// Sets up drawing on `device`.
    pub fn new(device: &wgpu::Device, queue: &wgpu::Queue) -> Self {
        let shader = device.create_shader_module(wgpu::include_wgsl!("scene.wgsl"));
        let view_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("view"),
            entries: &[wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            }],
        });
        let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("scene"),
            bind_group_layouts: &[Some(&view_layout)],
            immediate_size: 0,
        });
        let mut renderer = Self {
            device: device.clone(),
            queue: queue.clone(),
            shader,
            view_layout,
            layout,
            pipelines: HashMap::new(),
            meshes: HashMap::new(),
            prepares: 0,
        };
        renderer.ensure_pipelines(Surface::camera(false));
        renderer.ensure_pipelines(Surface::camera(true));
        renderer
    }

    /// Builds the pipelines for `surface` if they are not there yet (call before drawing into
    /// a new kind of surface, e.g. the window's).
    #[expect(
        clippy::too_many_lines,
        reason = "the pipelines' descriptors are wgpu's own structs written out; pieces of them would say less than the whole"
    )]
    pub fn ensure_pipelines(&mut self, surface: Surface) {
        if self.pipelines.contains_key(&surface) {
            return;
        }
        let vertex_attributes = wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3];
        let instance_attributes = wgpu::vertex_attr_array![
            2 => Float32x4, 3 => Float32x4, 4 => Float32x4, 5 => Float32x4,
            6 => Float32x3, 7 => Float32x3, 8 => Float32x3, 9 => Float32x4,
        ];
        let shape_buffers = [
            Some(wgpu::VertexBufferLayout {
                array_stride: size_of::<Vertex>() as u64,
                step_mode: wgpu::VertexStepMode::Vertex,
                attributes: &vertex_attributes,
            }),
            Some(wgpu::VertexBufferLayout {
                array_stride: size_of::<Instance>() as u64,
                step_mode: wgpu::VertexStepMode::Instance,
                attributes: &instance_attributes,
            }),
        ];
        let line_attributes = wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x4];
        let line_buffers = [Some(wgpu::VertexBufferLayout {
            array_stride: size_of::<LineVertex>() as u64,
            step_mode: wgpu::VertexStepMode::Vertex,
            attributes: &line_attributes,
        })];
        let color_target = Some(wgpu::ColorTargetState {
            format: surface.color,
            blend: None,
            write_mask: wgpu::ColorWrites::ALL,
        });
        let depth_target = Some(wgpu::ColorTargetState {
            format: DEPTH_IMAGE_FORMAT,
            blend: None,
            write_mask: wgpu::ColorWrites::ALL,
        });
        let linear = surface.color.is_srgb();
        let pipeline = |label,
                        vs,
                        fs,
                        buffers: &[Option<wgpu::VertexBufferLayout>],
                        targets: &[Option<wgpu::ColorTargetState>],
                        topology,
                        cull_mode| {
            self.device
                .create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                    label: Some(label),
                    layout: Some(&self.layout),
                    vertex: wgpu::VertexState {
                        module: &self.shader,
                        entry_point: Some(vs),
                        compilation_options: Default::default(),
                        buffers,
                    },
                    primitive: wgpu::PrimitiveState {
                        topology,
                        front_face: wgpu::FrontFace::Ccw,
                        cull_mode,
                        ..Default::default()
                    },
                    depth_stencil: Some(wgpu::DepthStencilState {
                        format: DEPTH_BUFFER_FORMAT,
                        depth_write_enabled: Some(true),
                        depth_compare: Some(wgpu::CompareFunction::Less),
                        stencil: Default::default(),
                        bias: Default::default(),
                    }),
                    multisample: Default::default(),
                    fragment: Some(wgpu::FragmentState {
                        module: &self.shader,
                        entry_point: Some(fs),
                        compilation_options: Default::default(),
                        targets,
                    }),
                    multiview_mask: None,
                    cache: None,
                })
        };
        let shape_vs = if linear {
            "vs_shape_linear"
        } else {
            "vs_shape"
        };
        let (shape_fs, shape_targets, shape_label) = if surface.depth_image {
            (
                "fs_shape_camera",
                vec![color_target.clone(), depth_target],
                "shapes + depth image",
            )
        } else {
            ("fs_shape", vec![color_target.clone()], "shapes")
        };
        let shapes = |cull_mode| {
            pipeline(
                shape_label,
                shape_vs,
                shape_fs,
                &shape_buffers,
                &shape_targets,
                wgpu::PrimitiveTopology::TriangleList,
                cull_mode,
            )
        };
        let closed_shapes = shapes(Some(wgpu::Face::Back));
        // Meshes from URDFs are not always closed or consistently wound.
        let open_shapes = shapes(None);
        let lines = (!surface.depth_image).then(|| {
            pipeline(
                "lines",
                if linear { "vs_line_linear" } else { "vs_line" },
                "fs_line",
                &line_buffers,
                std::slice::from_ref(&color_target),
                wgpu::PrimitiveTopology::LineList,
                None,
            )
        });
        self.pipelines.insert(
            surface,
            Pipelines {
                closed_shapes,
                open_shapes,
                lines,
            },
        );
    }

    /// New per-view buffers, for a view drawn into a pass of someone else's (the window's).
    pub fn create_view_buffers(&self) -> ViewBuffers {
        ViewBuffers::new(&self.device, &self.view_layout)
    }

    /// A new offscreen camera target, with a metric depth image if `depth`.
    pub fn create_target(&self, width: u32, height: u32, depth: bool) -> RenderTarget {
        RenderTarget::new(&self.device, &self.view_layout, width, height, depth)
    }

    /// Uploads what `camera` sees of `visuals` (and `overlay` lines) into `buffers`, ready
    /// for [`Self::record`].
    pub fn prepare(
        &mut self,
        buffers: &mut ViewBuffers,
        camera: &Pinhole,
        visuals: &[Visual],
        overlay: Option<&Lines>,
    ) {
        let view = camera.view_matrix();
        let uniform = ViewUniform {
            view_proj: (camera.projection_matrix() * view).to_cols_array_2d(),
            view: view.to_cols_array_2d(),
            light_dir: Vector::from_array(LIGHT_DIR)
                .normalize()
                .extend(0.0)
                .to_array(),
            eye: camera.pose.translation.extend(1.0).to_array(),
        };
        self.queue
            .write_buffer(&buffers.uniform, 0, bytemuck::bytes_of(&uniform));

        self.prepares += 1;
        let now = self.prepares;
        if now.is_multiple_of(MESH_EVICTION_PREPARES) {
            self.meshes.retain(|key, mesh| {
                !matches!(key, GeometryKey::Mesh(_))
                    || mesh
                        .as_ref()
                        .is_some_and(|m| now - m.last_used < MESH_EVICTION_PREPARES)
            });
        }
        // Group instances by mesh, in a stable order.
        let mut batches: BTreeMap<GeometryKey, Vec<Instance>> = BTreeMap::new();
        for visual in visuals {
            let (key, scale) = geometry_of(&visual.shape);
            if !self.meshes.contains_key(&key) {
                let data = tessellate(&key, &visual.shape);
                let mesh = (!data.indices.is_empty()).then(|| {
                    let source = match &visual.shape {
                        Shape::Mesh { mesh, .. } => Some(mesh.clone()),
                        _ => None,
                    };
                    self.upload(&data, source)
                });
                self.meshes.insert(key.clone(), mesh);
            }
            match self.meshes.get_mut(&key) {
                Some(Some(mesh)) => mesh.last_used = now,
                _ => continue,
            }
            let model = visual.pose.to_mat4() * tandem_sim::Mat4::from_scale(scale);
            let normal = Mat3::from_mat4(model).inverse().transpose();
            batches.entry(key).or_default().push(Instance {
                model: model.to_cols_array_2d(),
                normal: normal.to_cols_array_2d(),
                color: visual.rgba,
            });
        }
        let instances: Vec<Instance> = batches.values().flatten().copied().collect();
        write_growing(
            &self.device,
            &self.queue,
            &mut buffers.instances,
            bytemuck::cast_slice(&instances),
        );
        buffers.batches = batches
            .into_iter()
            .map(|(key, batch)| (key, batch.len() as u32))
            .collect();
        let line_vertices = overlay.map(|l| l.vertices.as_slice()).unwrap_or(&[]);
        write_growing(
            &self.device,
            &self.queue,
            &mut buffers.lines,
            bytemuck::cast_slice(line_vertices),
        );
        buffers.line_vertices = line_vertices.len() as u32;
    }

    /// Draws prepared `buffers` into `pass`, whose attachments match `surface` (with a
    /// [`DEPTH_BUFFER_FORMAT`] depth buffer).
    pub fn record(&self, pass: &mut wgpu::RenderPass<'_>, buffers: &ViewBuffers, surface: Surface) {
        let Some(pipelines) = self.pipelines.get(&surface) else {
            tracing::error!("no pipelines for {surface:?}; call ensure_pipelines first");
            return;
        };
        pass.set_bind_group(0, &buffers.bind_group, &[]);
        if let Some(instance_buffer) = &buffers.instances {
            pass.set_vertex_buffer(1, instance_buffer.slice(..));
            let mut first = 0u32;
            for (key, count) in &buffers.batches {
                if let Some(Some(mesh)) = self.meshes.get(key) {
                    pass.set_pipeline(if key.is_closed() {
                        &pipelines.closed_shapes
                    } else {
                        &pipelines.open_shapes
                    });
                    pass.set_vertex_buffer(0, mesh.vertices.slice(..));
                    pass.set_index_buffer(mesh.indices.slice(..), wgpu::IndexFormat::Uint32);
                    pass.draw_indexed(0..mesh.index_count, 0, first..first + count);
                }
                first += count;
            }
        }
        if let (Some(line_buffer), Some(lines), true) =
            (&buffers.lines, &pipelines.lines, buffers.line_vertices > 0)
        {
            pass.set_pipeline(lines);
            pass.set_vertex_buffer(0, line_buffer.slice(..));
            pass.draw(0..buffers.line_vertices, 0..1);
        }
    }

    /// Records the drawing of what `camera` sees of `visuals` into the camera `target`
    /// (colour, metric depth if it has a depth image, no overlays). The images are there once `encoder` is
    /// submitted.
    pub fn draw_camera(
        &mut self,
        encoder: &mut wgpu::CommandEncoder,
        target: &mut RenderTarget,
        camera: &Pinhole,
        visuals: &[Visual],
    ) {
        self.prepare(&mut target.buffers, camera, visuals, None);
        let [r, g, b] = BACKGROUND;
        let mut attachments = vec![Some(wgpu::RenderPassColorAttachment {
            view: &target.color_view,
            depth_slice: None,
            resolve_target: None,
            ops: wgpu::Operations {
                load: wgpu::LoadOp::Clear(wgpu::Color { r, g, b, a: 1.0 }),
                store: wgpu::StoreOp::Store,
            },
        })];
        if let Some((_, view)) = &target.depth_image {
            attachments.push(Some(wgpu::RenderPassColorAttachment {
                view,
                depth_slice: None,
                resolve_target: None,
                ops: wgpu::Operations {
                    load: wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT),
                    store: wgpu::StoreOp::Store,
                },
            }));
        }
        let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("camera"),
            color_attachments: &attachments,
            depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                view: &target.depth_buffer_view,
                depth_ops: Some(wgpu::Operations {
                    load: wgpu::LoadOp::Clear(1.0),
                    store: wgpu::StoreOp::Discard,
                }),
                stencil_ops: None,
            }),
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        });
        let surface = Surface::camera(target.depth_image.is_some());
        self.record(&mut pass, &target.buffers, surface);
    }

    fn upload(
        &self,
        data: &crate::geometry::MeshData,
        source: Option<Arc<TriangleMesh>>,
    ) -> GpuMesh {
        GpuMesh {
            vertices: self
                .device
                .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some("mesh vertices"),
                    contents: bytemuck::cast_slice(&data.vertices),
                    usage: wgpu::BufferUsages::VERTEX,
                }),
            indices: self
                .device
                .create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some("mesh indices"),
                    contents: bytemuck::cast_slice(&data.indices),
                    usage: wgpu::BufferUsages::INDEX,
                }),
            index_count: data.indices.len() as u32,
            _source: source,
            last_used: self.prepares,
        }
    }
}

/// Writes `bytes` to `buffer`, replacing it with a larger one when they do not fit.
fn write_growing(
    device: &wgpu::Device,
    queue: &wgpu::Queue,
    buffer: &mut Option<wgpu::Buffer>,
    bytes: &[u8],
) {
    if bytes.is_empty() {
        return;
    }
    let needed = bytes.len() as u64;
    if buffer.as_ref().is_none_or(|b| b.size() < needed) {
        *buffer = Some(device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("per-view data"),
            size: needed.next_power_of_two().max(4096),
            usage: wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        }));
    }
    if let Some(buffer) = buffer {
        queue.write_buffer(buffer, 0, bytes);
    }
}
