//! Copying rendered camera images (colour and depth) back to the CPU without waiting for them.
//!
//! Each target has a small ring of staging buffers. A render copies into a free one; once the
//! submission is made the buffer is mapped asynchronously, and [`Readback::collect`] hands over
//! the images whose mapping has completed. While the GPU finishes one image the next render
//! goes into the other buffer, so the caller never waits — unless every buffer is still busy,
//! which is counted as a stall and then waited for (an image is never dropped).

use std::sync::Arc;
use std::sync::atomic::{AtomicU8, Ordering};

use crate::target::RenderTarget;

/// Staging buffers per target: two is double buffering; the third absorbs a slow frame.
const SLOTS: usize = 3;

/// The pixels of one rendered target.
#[derive(Clone, Debug, PartialEq)]
pub struct Pixels {
    /// What the caller tagged the render with (the control step, for cameras).
    pub tag: u64,
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
    /// Gamma-encoded RGB, row-major, top row first.
    pub rgb: Vec<u8>,
    /// Optical-frame depth in metres (0 where nothing was hit), if the target has a depth
    /// image.
    pub depth: Option<Vec<f32>>,
}

// Slot states.
const IDLE: u8 = 0;
const COPIED: u8 = 1;
const MAPPING: u8 = 2;
// Mapping states of one buffer.
const PENDING: u8 = 0;
const OK: u8 = 1;
const FAILED: u8 = 2;

struct Slot {
    color: wgpu::Buffer,
    depth: Option<wgpu::Buffer>,
    state: u8,
    /// Mapping state of each buffer while the slot is `MAPPING`.
    mapped: Vec<Arc<AtomicU8>>,
    tag: u64,
    /// Order of the copy, so images come out in render order.
    sequence: u64,
}

/// The staging ring of one target.
pub struct Readback {
    slots: Vec<Slot>,
    width: u32,
    height: u32,
    padded_row: u32,
    next_sequence: u64,
    stalls: u64,
    failures: u64,
}

impl Readback {
    /// Staging buffers for `target`'s images.
    pub fn new(device: &wgpu::Device, target: &RenderTarget) -> Self {
        let padded_row = (target.width * 4).next_multiple_of(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT);
        let size = padded_row as u64 * target.height as u64;
        let buffer = |label| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size,
                usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
                mapped_at_creation: false,
            })
        };
        let slots = (0..SLOTS)
            .map(|_| Slot {
                color: buffer("readback colour"),
                depth: target
                    .depth_image
                    .as_ref()
                    .map(|_| buffer("readback depth")),
                state: IDLE,
                mapped: Vec::new(),
                tag: 0,
                sequence: 0,
            })
            .collect();
        Self {
            slots,
            width: target.width,
            height: target.height,
            padded_row,
            next_sequence: 0,
            stalls: 0,
            failures: 0,
        }
    }

    /// Times every staging buffer was busy and a copy had to wait for one.
    pub fn stalls(&self) -> u64 {
        self.stalls
    }

    /// Records the copy of `target` into a free staging buffer. Call [`Self::after_submit`]
    /// once `encoder` is submitted.
    pub fn copy(
        &mut self,
        device: &wgpu::Device,
        encoder: &mut wgpu::CommandEncoder,
        target: &RenderTarget,
        tag: u64,
    ) -> Vec<Pixels> {
        let mut waited = Vec::new();
        if !self.slots.iter().any(|s| s.state == IDLE) {
            self.stalls += 1;
            let _ = device.poll(wgpu::PollType::wait_indefinitely());
            waited = self.collect();
        }
        let Some(slot) = self.slots.iter_mut().find(|s| s.state == IDLE) else {
            tracing::error!("a render target's copies were never submitted; image dropped");
            return waited;
        };
        let extent = wgpu::Extent3d {
            width: self.width,
            height: self.height,
            depth_or_array_layers: 1,
        };
        let layout = wgpu::TexelCopyBufferLayout {
            offset: 0,
            bytes_per_row: Some(self.padded_row),
            rows_per_image: None,
        };
        encoder.copy_texture_to_buffer(
            target.color.as_image_copy(),
            wgpu::TexelCopyBufferInfo {
                buffer: &slot.color,
                layout,
            },
            extent,
        );
        if let (Some((texture, _)), Some(buffer)) = (&target.depth_image, &slot.depth) {
            encoder.copy_texture_to_buffer(
                texture.as_image_copy(),
                wgpu::TexelCopyBufferInfo { buffer, layout },
                extent,
            );
        }
        slot.tag = tag;
        slot.sequence = self.next_sequence;
        self.next_sequence += 1;
        slot.state = COPIED;
        waited
    }

    /// Starts mapping the buffers copied into since the last submission.
    pub fn after_submit(&mut self) {
        for slot in &mut self.slots {
            if slot.state != COPIED {
                continue;
            }
            slot.state = MAPPING;
            slot.mapped = slot
                .buffers()
                .map(|_| Arc::new(AtomicU8::new(PENDING)))
                .collect();
            for (buffer, status) in slot.buffers().zip(&slot.mapped) {
                let status = status.clone();
                buffer.map_async(wgpu::MapMode::Read, .., move |result| {
                    status.store(if result.is_ok() { OK } else { FAILED }, Ordering::Release);
                });
            }
        }
    }

    /// The images whose copy has completed, oldest first (call after polling the device).
    /// A copy that failed is counted (see [`Self::take_failures`]) and its slot reused.
    pub fn collect(&mut self) -> Vec<Pixels> {
        let mut ready: Vec<&mut Slot> = self
            .slots
            .iter_mut()
            .filter(|s| {
                s.state == MAPPING
                    && s.mapped
                        .iter()
                        .all(|m| m.load(Ordering::Acquire) != PENDING)
            })
            .collect();
        ready.sort_by_key(|s| s.sequence);
        let (width, height, padded_row) = (self.width, self.height, self.padded_row);
        let mut out = Vec::new();
        for slot in ready {
            let all_ok = slot.mapped.iter().all(|m| m.load(Ordering::Acquire) == OK);
            if all_ok {
                let rgb = unpad(&slot.color, width, height, padded_row, 3, |row, out| {
                    let start = out.len();
                    out.resize(start + row.len() / 4 * 3, 0);
                    for (rgb, rgba) in out[start..].chunks_exact_mut(3).zip(row.chunks_exact(4)) {
                        rgb.copy_from_slice(&rgba[..3]);
                    }
                });
                let depth = slot.depth.as_ref().map(|buffer| {
                    unpad(buffer, width, height, padded_row, 1, |row, out| {
                        out.extend(
                            row.chunks_exact(4)
                                .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
                        );
                    })
                });
                let pixels = |rgb, depth| Pixels {
                    tag: slot.tag,
                    width,
                    height,
                    rgb,
                    depth,
                };
                match (rgb, depth) {
                    (Some(rgb), None) => out.push(pixels(rgb, None)),
                    (Some(rgb), Some(Some(depth))) => out.push(pixels(rgb, Some(depth))),
                    _ => self.failures += 1,
                }
            } else {
                self.failures += 1;
            }
            // Unmap only what was mapped: unmapping a buffer whose mapping failed is an error.
            for (buffer, status) in slot.buffers().zip(&slot.mapped) {
                if status.load(Ordering::Acquire) == OK {
                    buffer.unmap();
                }
            }
            slot.mapped.clear();
            slot.state = IDLE;
        }
        out
    }

    /// Copies that failed since the last call (the image is lost; the caller reports it).
    pub fn take_failures(&mut self) -> u64 {
        std::mem::take(&mut self.failures)
    }
}

impl Slot {
    fn buffers(&self) -> impl Iterator<Item = &wgpu::Buffer> {
        std::iter::once(&self.color).chain(self.depth.as_ref())
    }
}

/// Copies a mapped buffer's rows without their padding, `width` pixels of 4 bytes each,
/// converted into `values_per_pixel` values each.
fn unpad<T>(
    buffer: &wgpu::Buffer,
    width: u32,
    height: u32,
    padded_row: u32,
    values_per_pixel: usize,
    mut convert: impl FnMut(&[u8], &mut Vec<T>),
) -> Option<Vec<T>> {
    let view = buffer.slice(..).get_mapped_range().ok()?;
    let mut out = Vec::with_capacity((width * height) as usize * values_per_pixel);
    for row in view.chunks_exact(padded_row as usize).take(height as usize) {
        convert(&row[..width as usize * 4], &mut out);
    }
    Some(out)
}
