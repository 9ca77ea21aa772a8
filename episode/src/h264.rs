//! H.264 for camera streams: RGB frames to Annex B access units and back, with Cisco's
//! OpenH264 built from source (BSD; no system library).
//!
//! One encoder per camera stream. Every access unit is one frame; a keyframe (IDR) starts a
//! stream and comes every `keyframe_interval` frames, carrying the SPS and PPS, so decoding
//! from any keyframe needs nothing before it. There are no B-frames (OpenH264's baseline
//! profile), so frames decode in the order they were written; the quantiser is constant
//! (no rate control that could drop a frame), and one thread encodes, so the same frames give
//! the same bytes. Colour is BT.601 limited range, signalled in the stream.

use openh264::encoder::{
    Complexity, Encoder, EncoderConfig, FrameRate, FrameType, IntraFramePeriod, QpRange,
    RateControlMode, VuiConfig,
};
use openh264::formats::{RgbSliceU8, YUVBuffer, YUVSource};
use openh264::{OpenH264API, Timestamp};

/// The default quantiser: the lowest at which the built-in cameras' streams stay near the
/// size goal (`tandem bench record` measures it).
pub const DEFAULT_QP: u8 = 24;

/// How a camera stream is encoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct H264Settings {
    /// Frames between keyframes (seeking decodes from the previous one).
    pub keyframe_interval: u32,
    /// The quantiser of every frame (0-51; lower keeps more detail and takes more bytes).
    pub qp: u8,
}

impl H264Settings {
    /// A keyframe a second at `fps`, the quantiser [`DEFAULT_QP`].
    pub fn at(fps: u32) -> Self {
        H264Settings {
            keyframe_interval: fps.max(1),
            qp: DEFAULT_QP,
        }
    }
}

/// One encoded frame.
#[derive(Clone, Debug, PartialEq)]
pub struct EncodedFrame {
    /// The access unit, Annex B (start codes before each NAL unit).
    pub annex_b: Vec<u8>,
    /// Whether it is a keyframe (an IDR picture, with the SPS and PPS before it).
    pub keyframe: bool,
}

/// An H.264 encoder of one camera's `width` × `height` RGB frames.
pub struct H264Encoder {
    width: usize,
    height: usize,
    fps: u32,
    encoder: Encoder,
    yuv: YUVBuffer,
    frames: u64,
}

impl H264Encoder {
    /// An encoder for frames of `width` × `height` (both even: 4:2:0 chroma) at `fps`.
    pub fn new(
        width: usize,
        height: usize,
        fps: u32,
        settings: H264Settings,
    ) -> Result<Self, String> {
        if width == 0 || height == 0 || width % 2 == 1 || height % 2 == 1 {
            return Err(format!(
                "{width}×{height} images cannot be encoded as H.264 4:2:0 (both sides must be even and non-zero)"
            ));
        }
        let qp = settings.qp.min(51);
        let config = EncoderConfig::new()
            .skip_frames(false)
            .max_frame_rate(FrameRate::from_hz(fps.max(1) as f32))
            .rate_control_mode(RateControlMode::Off)
            .complexity(Complexity::Medium)
            .qp(QpRange::new(qp, qp))
            .intra_frame_period(IntraFramePeriod::from_num_frames(
                settings.keyframe_interval.max(1),
            ))
            .scene_change_detect(false)
            .num_threads(1)
            // OpenH264's RGB conversion is BT.601, limited range.
            .vui(VuiConfig::bt601());
        let encoder = Encoder::with_api_config(OpenH264API::from_source(), config)
            .map_err(|e| format!("the H.264 encoder did not start: {e}"))?;
        Ok(H264Encoder {
            width,
            height,
            fps: fps.max(1),
            encoder,
            yuv: YUVBuffer::new(width, height),
            frames: 0,
        })
    }

    /// The frame size this encoder takes.
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }

    /// Makes the next frame a keyframe (an exported episode starts there).
    pub fn force_keyframe(&mut self) {
        self.encoder.force_intra_frame();
    }

    /// Encodes one frame of tightly packed `rgb8` pixels (`width × height × 3` bytes).
    pub fn encode(&mut self, rgb: &[u8]) -> Result<EncodedFrame, String> {
        if rgb.len() != self.width * self.height * 3 {
            return Err(format!(
                "a frame of {} bytes is not {}×{} rgb8",
                rgb.len(),
                self.width,
                self.height
            ));
        }
        self.yuv
            .read_rgb8(RgbSliceU8::new(rgb, (self.width, self.height)));
        let at = Timestamp::from_millis(self.frames * 1000 / u64::from(self.fps));
        let stream = self
            .encoder
            .encode_at(&self.yuv, at)
            .map_err(|e| format!("frame {}: {e}", self.frames))?;
        let keyframe = matches!(stream.frame_type(), FrameType::IDR | FrameType::I);
        let annex_b = stream.to_vec();
        if annex_b.is_empty() {
            return Err(format!(
                "frame {}: the encoder produced no picture",
                self.frames
            ));
        }
        self.frames += 1;
        Ok(EncodedFrame { annex_b, keyframe })
    }
}

/// An H.264 decoder of one stream, fed access units in order: those before its first
/// keyframe are skipped (they cannot be decoded alone).
pub struct H264Decoder {
    decoder: openh264::decoder::Decoder,
    started: bool,
}

/// A decoded frame: its size and tightly packed `rgb8` pixels.
#[derive(Clone, Debug, PartialEq)]
pub struct DecodedFrame {
    /// Width (pixels).
    pub width: usize,
    /// Height (pixels).
    pub height: usize,
    /// `width × height × 3` bytes, row 0 at the top.
    pub rgb: Vec<u8>,
}

impl H264Decoder {
    /// A decoder with no state (the next access unit must be a keyframe).
    pub fn new() -> Result<Self, String> {
        openh264::decoder::Decoder::new()
            .map(|decoder| H264Decoder {
                decoder,
                started: false,
            })
            .map_err(|e| format!("the H.264 decoder did not start: {e}"))
    }

    /// Decodes one access unit (Annex B); `None` if it holds no picture or comes before the
    /// stream's first keyframe.
    pub fn decode(&mut self, annex_b: &[u8]) -> Result<Option<DecodedFrame>, String> {
        if !self.started {
            if !is_keyframe(annex_b) {
                return Ok(None);
            }
            self.started = true;
        }
        let picture = self
            .decoder
            .decode(annex_b)
            .map_err(|e| format!("H.264 that does not decode: {e}"))?;
        Ok(picture.map(|p| {
            let (width, height) = p.dimensions();
            let mut rgb = vec![0; width * height * 3];
            p.write_rgb8(&mut rgb);
            DecodedFrame { width, height, rgb }
        }))
    }
}

/// The NAL units of an Annex B stream, without their start codes.
pub fn nal_units(annex_b: &[u8]) -> Vec<&[u8]> {
    let mut starts = Vec::new();
    let mut i = 0;
    while i + 3 <= annex_b.len() {
        if annex_b[i] == 0 && annex_b[i + 1] == 0 && annex_b[i + 2] == 1 {
            starts.push((i, i + 3));
            i += 3;
        } else {
            i += 1;
        }
    }
    let mut units = Vec::with_capacity(starts.len());
    for (k, &(_, begin)) in starts.iter().enumerate() {
        let mut end = starts.get(k + 1).map_or(annex_b.len(), |&(next, _)| next);
        // A four-byte start code's leading zero belongs to no unit.
        while end > begin && annex_b[end - 1] == 0 && k + 1 < starts.len() {
            end -= 1;
        }
        units.push(&annex_b[begin..end]);
    }
    units
}

/// The type of a NAL unit (its header's low five bits: 5 IDR slice, 7 SPS, 8 PPS).
pub fn nal_type(unit: &[u8]) -> Option<u8> {
    unit.first().map(|b| b & 0x1f)
}

/// Whether an access unit is a keyframe: it holds an IDR slice.
pub fn is_keyframe(annex_b: &[u8]) -> bool {
    nal_units(annex_b).iter().any(|u| nal_type(u) == Some(5))
}

/// The peak signal-to-noise ratio (dB) of 8-bit `decoded` against `original`: how close a
/// decoded frame is to what was encoded (the codec's figure, in tests and `bench record`).
pub fn psnr(original: &[u8], decoded: &[u8]) -> f64 {
    let mse = original
        .iter()
        .zip(decoded)
        .map(|(x, y)| (f64::from(*x) - f64::from(*y)).powi(2))
        .sum::<f64>()
        / original.len().max(1) as f64;
    10.0 * (255.0f64 * 255.0 / mse.max(1e-12)).log10()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A grey square moving over smooth colour gradients.
    pub(crate) fn frame(width: usize, height: usize, k: usize) -> Vec<u8> {
        let mut rgb = vec![0u8; width * height * 3];
        for y in 0..height {
            for x in 0..width {
                let i = 3 * (y * width + x);
                let inside = (x + width - 2 * k % width) % width < 16 && y > 8 && y < 24;
                let lift = if inside { 60 } else { 0 };
                rgb[i] = (x * 150 / width + lift) as u8;
                rgb[i + 1] = (y * 150 / height + lift) as u8;
                rgb[i + 2] = (60 + k + lift) as u8;
            }
        }
        rgb
    }

    #[test]
    fn frames_decode_close_to_the_originals_with_keyframes_where_asked() {
        let (w, h) = (64, 48);
        let settings = H264Settings {
            keyframe_interval: 10,
            qp: 16,
        };
        let mut encoder = H264Encoder::new(w, h, 20, settings).unwrap();
        let frames: Vec<EncodedFrame> = (0..25)
            .map(|k| encoder.encode(&frame(w, h, k)).unwrap())
            .collect();
        for (k, f) in frames.iter().enumerate() {
            assert_eq!(f.keyframe, k % 10 == 0, "frame {k}");
            assert_eq!(is_keyframe(&f.annex_b), f.keyframe, "frame {k}");
            let types: Vec<u8> = nal_units(&f.annex_b)
                .iter()
                .filter_map(|u| nal_type(u))
                .collect();
            assert_eq!(
                types.contains(&7) && types.contains(&8),
                f.keyframe,
                "{k}: {types:?}"
            );
        }
        // Decoding from the second keyframe needs nothing before it; frames before a
        // keyframe are skipped.
        let mut decoder = H264Decoder::new().unwrap();
        assert_eq!(decoder.decode(&frames[9].annex_b).unwrap(), None);
        for (k, f) in frames.iter().enumerate().skip(10) {
            let picture = decoder
                .decode(&f.annex_b)
                .unwrap()
                .expect("a picture per frame");
            assert_eq!((picture.width, picture.height), (w, h));
            let p = psnr(&picture.rgb, &frame(w, h, k));
            assert!(p > 34.0, "frame {k}: PSNR {p:.1} dB");
        }
        // The same frames, the same bytes.
        let mut again = H264Encoder::new(w, h, 20, settings).unwrap();
        for (k, f) in frames.iter().enumerate() {
            assert_eq!(again.encode(&frame(w, h, k)).unwrap(), *f, "frame {k}");
        }
    }

    #[test]
    fn bad_sizes_and_frames_are_refused() {
        assert!(
            H264Encoder::new(63, 48, 20, H264Settings::at(20))
                .err()
                .unwrap()
                .contains("even")
        );
        let mut e = H264Encoder::new(64, 48, 20, H264Settings::at(20)).unwrap();
        assert!(e.encode(&[0; 10]).unwrap_err().contains("not 64×48"));
    }

    #[test]
    fn nal_units_split_on_three_and_four_byte_start_codes() {
        let stream = [
            0, 0, 0, 1, 0x67, 1, 2, 0, 0, 1, 0x68, 3, 0, 0, 0, 1, 0x65, 4, 5,
        ];
        assert_eq!(
            nal_units(&stream),
            vec![&[0x67, 1, 2][..], &[0x68, 3][..], &[0x65, 4, 5][..]]
        );
        assert!(is_keyframe(&stream));
    }
}
