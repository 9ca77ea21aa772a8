//! A camera image painted into a pass lands in the viewport it is drawn in, with its pixels'
//! values, on plain and sRGB targets alike.

#![expect(
    clippy::expect_used,
    reason = "a test stops at the first thing that is not as it should be"
)]

use tandem_render::{Gpu, ImagePainter, wgpu};

const TARGET: (u32, u32) = (64, 32);
/// Where the image is drawn: x, y, width, height.
const RECT: (u32, u32, u32, u32) = (16, 8, 32, 16);
const RED: [u8; 3] = [200, 30, 20];
const BLUE: [u8; 3] = [20, 40, 210];

/// Paints a 4×2 image (left half red, right half blue) into a black `format` target and
/// reads the target back as RGBA rows.
fn paint(gpu: &Gpu, format: wgpu::TextureFormat) -> Vec<u8> {
    let painter = ImagePainter::new(&gpu.device, format, None);
    let rgb: Vec<u8> = (0..8)
        .flat_map(|i| if i % 4 < 2 { RED } else { BLUE })
        .collect();
    let mut image = None;
    painter.upload(&gpu.device, &gpu.queue, &mut image, 4, 2, &rgb);
    let image = image.expect("an image of the right size uploads");

    let target = gpu.device.create_texture(&wgpu::TextureDescriptor {
        label: None,
        size: wgpu::Extent3d {
            width: TARGET.0,
            height: TARGET.1,
            depth_or_array_layers: 1,
        },
        mip_level_count: 1,
        sample_count: 1,
        dimension: wgpu::TextureDimension::D2,
        format,
        usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
        view_formats: &[],
    });
    let view = target.create_view(&Default::default());
    let bytes_per_row = 256; // 64 px × 4 bytes, already aligned
    let readback = gpu.device.create_buffer(&wgpu::BufferDescriptor {
        label: None,
        size: (bytes_per_row * TARGET.1) as u64,
        usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
        mapped_at_creation: false,
    });
    let mut encoder = gpu.device.create_command_encoder(&Default::default());
    {
        let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: None,
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view: &view,
                depth_slice: None,
                resolve_target: None,
                ops: wgpu::Operations {
                    load: wgpu::LoadOp::Clear(wgpu::Color::BLACK),
                    store: wgpu::StoreOp::Store,
                },
            })],
            ..Default::default()
        });
        let (x, y, w, h) = RECT;
        pass.set_viewport(x as f32, y as f32, w as f32, h as f32, 0.0, 1.0);
        painter.draw(&mut pass, &image);
    }
    encoder.copy_texture_to_buffer(
        target.as_image_copy(),
        wgpu::TexelCopyBufferInfo {
            buffer: &readback,
            layout: wgpu::TexelCopyBufferLayout {
                offset: 0,
                bytes_per_row: Some(bytes_per_row),
                rows_per_image: None,
            },
        },
        target.size(),
    );
    gpu.queue.submit([encoder.finish()]);
    readback
        .slice(..)
        .map_async(wgpu::MapMode::Read, |r| r.expect("maps"));
    gpu.device
        .poll(wgpu::PollType::wait_indefinitely())
        .expect("the device finishes");
    readback
        .slice(..)
        .get_mapped_range()
        .expect("the read-back buffer is mapped")
        .to_vec()
}

fn rgb_at(rgba: &[u8], x: u32, y: u32) -> [u8; 3] {
    let i = ((y * TARGET.0 + x) * 4) as usize;
    [rgba[i], rgba[i + 1], rgba[i + 2]]
}

fn assert_close(got: [u8; 3], want: [u8; 3], at: (u32, u32), format: wgpu::TextureFormat) {
    let off = got
        .iter()
        .zip(want)
        .map(|(&g, w)| (g as i32 - w as i32).abs())
        .max()
        .unwrap_or(0);
    assert!(
        off <= 2,
        "{format:?} pixel {at:?} is {got:?}, the image says {want:?}"
    );
}

#[test]
fn the_image_fills_its_viewport_with_its_own_values() {
    let gpu = Gpu::headless().expect("a graphics adapter (CI installs mesa-vulkan-drivers)");
    for format in [
        wgpu::TextureFormat::Rgba8Unorm,
        wgpu::TextureFormat::Rgba8UnormSrgb,
    ] {
        let rgba = paint(&gpu, format);
        let (x, y, w, h) = RECT;
        let mid = y + h / 2;
        // Inside the left and right quarters of the rectangle: the two halves' colours.
        assert_close(rgb_at(&rgba, x + 2, mid), RED, (x + 2, mid), format);
        assert_close(
            rgb_at(&rgba, x + w - 3, mid),
            BLUE,
            (x + w - 3, mid),
            format,
        );
        // Outside the rectangle: the cleared target.
        for (px, py) in [(x - 1, mid), (x + w, mid), (x + 2, y - 1), (x + 2, y + h)] {
            assert_eq!(
                rgb_at(&rgba, px, py),
                [0, 0, 0],
                "{format:?} pixel ({px}, {py}) outside the image was painted"
            );
        }
        assert!(gpu.take_error().is_none(), "{format:?}: a validation error");
    }
}

#[test]
fn an_image_shorter_than_its_size_is_refused() {
    let gpu = Gpu::headless().expect("a graphics adapter (CI installs mesa-vulkan-drivers)");
    let painter = ImagePainter::new(&gpu.device, wgpu::TextureFormat::Rgba8Unorm, None);
    let mut slot = None;
    painter.upload(&gpu.device, &gpu.queue, &mut slot, 4, 2, &[0; 23]);
    assert!(slot.is_none(), "a truncated image made a texture");
}
