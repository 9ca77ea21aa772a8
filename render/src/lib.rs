//! Tandem's scene renderer, on wgpu.
//!
//! One renderer draws both the operator's 3D viewport and the task's cameras, with or without
//! a window:
//! - [`view`]: the pinhole model (task cameras and the viewport) and the orbit camera;
//! - [`geometry`]: shapes tessellated into meshes;
//! - [`renderer`]: the pipelines, drawing posed [`tandem_sim::scene::Visual`]s into a render
//!   pass (a camera's [`target::RenderTarget`], or the window's);
//! - [`lines`]: the viewport's overlays (grid, frames, arrows);
//! - [`image_painter`]: camera images drawn into the window's pass;
//! - [`readback`]: images copied back to the CPU without waiting;
//! - [`cameras`]: every task camera rendered and read back for a control step;
//! - [`gpu`]: the device, the window's or a headless one.

pub mod cameras;
pub mod geometry;
pub mod gpu;
pub mod image_painter;
pub mod lines;
pub mod readback;
pub mod renderer;
pub mod target;
pub mod view;

pub use cameras::{CameraImage, CameraRig, RenderError};
pub use gpu::{Gpu, GpuError};
pub use image_painter::{ImagePainter, PaintedImage};
pub use lines::Lines;
pub use renderer::{SceneRenderer, Surface};
pub use target::{DEPTH_BUFFER_FORMAT, RenderTarget, ViewBuffers};
pub use view::{OrbitCamera, Pinhole};
/// The wgpu this renderer uses (the same as eframe's).
pub use wgpu;
