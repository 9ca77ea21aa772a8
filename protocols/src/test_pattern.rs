//! Synthetic camera frames that look like a render (lit gradients, a floor checker seen in
//! perspective, a moving object, optional sensor noise), so pipelines, consumers and the recorder
//! benchmark can be exercised before — or without — the renderer. Frames carrying this
//! pattern are labelled by their source in the recording command; they are never passed off
//! as rendered images.

use foxglove::messages::RawImage;
use tandem_sim::task::CameraSpec;

/// Sensor noise of a rasterised frame: none (a clean GPU render).
pub const RENDER_NOISE: u8 = 0;
/// Sensor noise of a camera-like frame: ±3 levels per channel.
pub const CAMERA_NOISE: u8 = 3;

/// An `rgb8` frame of `camera` (top row first), varying with the TCP position and the step,
/// with uniform noise of ±`noise` levels per channel.
pub fn image(camera: &CameraSpec, tcp: [f32; 3], step: u32, noise: u8) -> RawImage {
    let (w, h) = (camera.width as usize, camera.height as usize);
    let mut data = vec![0u8; w * h * 3];
    let horizon = h as f32 * 0.45;
    // The object's place in the image follows the TCP (x right, y up the image).
    let ox = w as f32 * (0.5 + tcp[1].clamp(-1.0, 1.0) * 0.4);
    let oy = h as f32 * (0.7 - tcp[2].clamp(-1.0, 1.0) * 0.4);
    let radius = h as f32 * 0.08;
    let mut state = step.wrapping_mul(0x9e37_79b9) | 1;
    for (y, row) in data.chunks_exact_mut(w * 3).enumerate() {
        let yf = y as f32;
        for (x, px) in row.chunks_exact_mut(3).enumerate() {
            let xf = x as f32;
            let mut rgb = if yf < horizon {
                // Sky: a soft vertical gradient.
                let s = yf / horizon;
                [150.0 + 60.0 * s, 180.0 + 40.0 * s, 230.0 - 10.0 * s]
            } else {
                // Floor: a checker shrinking towards the horizon, lit from the left.
                let depth = (yf - horizon + 1.0) / (h as f32 - horizon);
                let u = ((xf - w as f32 / 2.0) / (depth * 60.0 + 1.0)).floor() as i32;
                let v = (8.0 / depth).floor() as i32;
                let light = 0.6 + 0.4 * (1.0 - xf / w as f32);
                let base = if (u + v) & 1 == 0 { 170.0 } else { 110.0 };
                [base * light, base * light * 0.95, base * light * 0.85]
            };
            let (dx, dy) = (xf - ox, yf - oy);
            let r2 = dx * dx + dy * dy;
            if r2 < radius * radius {
                // The object: a red sphere shaded by its normal.
                let shade = 1.0 - r2 / (radius * radius) * 0.6;
                rgb = [220.0 * shade, 40.0 * shade, 30.0 * shade];
            }
            // xorshift noise, ±`noise` levels.
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            let d = (state % (2 * noise as u32 + 1)) as f32 - noise as f32;
            for (out, value) in px.iter_mut().zip(rgb) {
                *out = (value + d).clamp(0.0, 255.0) as u8;
            }
        }
    }
    RawImage {
        timestamp: None,
        frame_id: camera.name.clone(),
        width: camera.width,
        height: camera.height,
        encoding: "rgb8".into(),
        step: camera.width * 3,
        data: data.into(),
    }
}
