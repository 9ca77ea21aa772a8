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
    pub width: u32,
    pub height: u32,
    /// Gamma-encoded RGB, row-major, top row first.
    pub rgb: Vec<u8>,
    /// Optical-frame depth in metres (0 where nothing was hit).
    pub depth: Vec<f32>,
}

const IDLE: u8 = 0;
const COPIED: u8 = 1;
const MAPPING: u8 = 2;
const MAPPED: u8 = 3;
const FAILED: u8 = 4;

struct Slot {
    color: wgpu::Buffer,
    depth: wgpu::Buffer,
    state: Arc<AtomicU8>,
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
                depth: buffer("readback depth"),
                state: Arc::new(AtomicU8::new(IDLE)),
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
        if !self
            .slots
            .iter()
            .any(|s| s.state.load(Ordering::Acquire) == IDLE)
        {
            self.stalls += 1;
            let _ = device.poll(wgpu::PollType::wait_indefinitely());
            waited = self.collect();
        }
        let Some(slot) = self
            .slots
            .iter_mut()
            .find(|s| s.state.load(Ordering::Acquire) == IDLE)
        else {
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
        encoder.copy_texture_to_buffer(
            target.depth_image.as_image_copy(),
            wgpu::TexelCopyBufferInfo {
                buffer: &slot.depth,
                layout,
            },
            extent,
        );
        slot.tag = tag;
        slot.sequence = self.next_sequence;
        self.next_sequence += 1;
        slot.state.store(COPIED, Ordering::Release);
        waited
    }

    /// Starts mapping the buffers copied into since the last submission.
    pub fn after_submit(&mut self) {
        for slot in &self.slots {
            if slot.state.load(Ordering::Acquire) != COPIED {
                continue;
            }
            slot.state.store(MAPPING, Ordering::Release);
            let pending = Arc::new(AtomicU8::new(2));
            for buffer in [&slot.color, &slot.depth] {
                let state = slot.state.clone();
                let pending = pending.clone();
                buffer.map_async(wgpu::MapMode::Read, .., move |result| {
                    if result.is_err() {
                        state.store(FAILED, Ordering::Release);
                    } else if pending.fetch_sub(1, Ordering::AcqRel) == 1 {
                        let _ = state.compare_exchange(
                            MAPPING,
                            MAPPED,
                            Ordering::AcqRel,
                            Ordering::Acquire,
                        );
                    }
                });
            }
        }
    }

    /// The images whose copy has completed, oldest first (call after polling the device).
    pub fn collect(&mut self) -> Vec<Pixels> {
        let mut ready: Vec<&mut Slot> = self
            .slots
            .iter_mut()
            .filter(|s| matches!(s.state.load(Ordering::Acquire), MAPPED | FAILED))
            .collect();
        ready.sort_by_key(|s| s.sequence);
        let (width, height, padded_row) = (self.width, self.height, self.padded_row);
        let mut out = Vec::new();
        for slot in ready {
            let failed = slot.state.load(Ordering::Acquire) == FAILED;
            if !failed {
                let rgb = unpad(&slot.color, width, height, padded_row, |row, out| {
                    for px in row.chunks_exact(4) {
                        out.extend_from_slice(&px[..3]);
                    }
                });
                let depth = unpad(&slot.depth, width, height, padded_row, |row, out| {
                    out.extend(
                        row.chunks_exact(4)
                            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
                    );
                });
                if let (Some(rgb), Some(depth)) = (rgb, depth) {
                    out.push(Pixels {
                        tag: slot.tag,
                        width,
                        height,
                        rgb,
                        depth,
                    });
                }
            } else {
                tracing::error!("reading back a rendered image failed");
            }
            for buffer in [&slot.color, &slot.depth] {
                if !failed {
                    buffer.unmap();
                }
            }
            slot.state.store(IDLE, Ordering::Release);
        }
        out
    }

    /// Waits for every pending copy and returns the images.
    pub fn finish(&mut self, device: &wgpu::Device) -> Vec<Pixels> {
        let _ = device.poll(wgpu::PollType::wait_indefinitely());
        self.collect()
    }
}

/// Copies a mapped buffer's rows without their padding, `width` pixels of 4 bytes each.
fn unpad<T>(
    buffer: &wgpu::Buffer,
    width: u32,
    height: u32,
    padded_row: u32,
    mut convert: impl FnMut(&[u8], &mut Vec<T>),
) -> Option<Vec<T>> {
    let view = buffer.slice(..).get_mapped_range().ok()?;
    let mut out = Vec::with_capacity((width * height) as usize * 4);
    for row in view.chunks_exact(padded_row as usize).take(height as usize) {
        convert(&row[..width as usize * 4], &mut out);
    }
    Some(out)
}
