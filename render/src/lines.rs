//! Overlay lines the viewport draws over the scene: the floor grid and gizmos.

use tandem_sim::{Pose, Vector};

/// A line vertex as the line pipeline reads it (pairs of vertices make segments).
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct LineVertex {
    /// Position in the world (m).
    pub position: [f32; 3],
    /// Linear RGBA.
    pub color: [f32; 4],
}

/// Line segments to draw.
#[derive(Clone, Debug, Default)]
pub struct Lines {
    /// Segment end points, two vertices per segment.
    pub vertices: Vec<LineVertex>,
}

/// Axis colours: x red, y green, z blue.
const AXIS_RGBA: [[f32; 4]; 3] = [
    [0.9, 0.1, 0.1, 1.0],
    [0.1, 0.8, 0.1, 1.0],
    [0.1, 0.3, 0.95, 1.0],
];

impl Lines {
    /// One segment.
    pub fn segment(&mut self, a: Vector, b: Vector, color: [f32; 4]) {
        self.vertices.push(LineVertex {
            position: a.to_array(),
            color,
        });
        self.vertices.push(LineVertex {
            position: b.to_array(),
            color,
        });
    }

    /// A square grid on the plane z = `z`, `half_extent` around the origin, every `spacing`.
    pub fn grid(&mut self, half_extent: f32, spacing: f32, z: f32) {
        let n = (half_extent / spacing).round() as i32;
        for i in -n..=n {
            let c = i as f32 * spacing;
            let rgba = if i == 0 {
                [0.25, 0.25, 0.25, 1.0]
            } else {
                [0.45, 0.45, 0.45, 1.0]
            };
            self.segment(
                Vector::new(c, -half_extent, z),
                Vector::new(c, half_extent, z),
                rgba,
            );
            self.segment(
                Vector::new(-half_extent, c, z),
                Vector::new(half_extent, c, z),
                rgba,
            );
        }
    }

    /// A horizontal circle of `radius` around `centre` (a shadow on a table), as 24 segments.
    pub fn ring(&mut self, centre: Vector, radius: f32, color: [f32; 4]) {
        const SEGMENTS: usize = 24;
        let at = |i: usize| {
            let a = i as f32 / SEGMENTS as f32 * std::f32::consts::TAU;
            centre + Vector::new(a.cos(), a.sin(), 0.0) * radius
        };
        for i in 0..SEGMENTS {
            self.segment(at(i), at(i + 1), color);
        }
    }

    /// The axes of a frame, `length` long.
    pub fn axes(&mut self, pose: Pose, length: f32) {
        for (axis, rgba) in [Vector::X, Vector::Y, Vector::Z].into_iter().zip(AXIS_RGBA) {
            self.segment(pose.translation, pose.transform_point(axis * length), rgba);
        }
    }

    /// An arrow from `from` along `vector`, with a two-stroke head.
    pub fn arrow(&mut self, from: Vector, vector: Vector, color: [f32; 4]) {
        let length = vector.length();
        if length < 1e-6 {
            return;
        }
        let to = from + vector;
        let dir = vector / length;
        let side = dir.any_orthonormal_vector();
        let head = 0.25 * length;
        self.segment(from, to, color);
        self.segment(to, to - dir * head + side * head * 0.5, color);
        self.segment(to, to - dir * head - side * head * 0.5, color);
    }
}
