//! Where a picture is taken from: the pinhole model every render uses (task cameras and the
//! viewport alike), and the orbit camera the operator moves with the mouse.

use tandem_sim::task::CameraSpec;
pub use tandem_sim::task::optical_look_at;
use tandem_sim::{Mat4, Pose, Vec4, Vector};

/// Nearest distance drawn (m).
pub const NEAR: f32 = 0.02;
/// Farthest distance drawn (m).
pub const FAR: f32 = 40.0;

/// A pinhole camera: optical frame (x right, y down, z forward) in the world, vertical field of
/// view and image size. Depth images hold the optical-frame z of each pixel, in metres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pinhole {
    /// Optical frame in the world.
    pub pose: Pose,
    /// Vertical field of view (rad).
    pub fov_y: f32,
    /// Image width (px).
    pub width: u32,
    /// Image height (px).
    pub height: u32,
}

impl Pinhole {
    /// The model of a task camera.
    pub fn from_spec(spec: &CameraSpec) -> Self {
        Self {
            pose: spec.pose,
            fov_y: spec.fov_y,
            width: spec.width,
            height: spec.height,
        }
    }

    /// Focal length in pixels (square pixels, principal point at the image centre), as in
    /// [`CameraSpec::focal_px`].
    pub fn focal_px(&self) -> f32 {
        self.height as f32 / 2.0 / (self.fov_y / 2.0).tan()
    }

    /// World to optical frame.
    pub fn view_matrix(&self) -> Mat4 {
        self.pose.inverse().to_mat4()
    }

    /// Optical frame to wgpu clip space (x right, y up, depth 0 at [`NEAR`], 1 at [`FAR`]).
    pub fn projection_matrix(&self) -> Mat4 {
        let f = self.focal_px();
        let sx = 2.0 * f / self.width as f32;
        let sy = 2.0 * f / self.height as f32;
        let a = FAR / (FAR - NEAR);
        let b = -FAR * NEAR / (FAR - NEAR);
        Mat4::from_cols(
            Vec4::new(sx, 0.0, 0.0, 0.0),
            Vec4::new(0.0, -sy, 0.0, 0.0),
            Vec4::new(0.0, 0.0, a, 1.0),
            Vec4::new(0.0, 0.0, b, 0.0),
        )
    }

    /// Where a world point appears: pixel coordinates (u right, v down, pixel centres at
    /// half-integers) and depth, or `None` behind the camera.
    pub fn project(&self, world: Vector) -> Option<([f32; 2], f32)> {
        let p = self.pose.inverse_transform_point(world);
        if p.z <= 0.0 {
            return None;
        }
        let f = self.focal_px();
        let u = self.width as f32 / 2.0 + f * p.x / p.z;
        let v = self.height as f32 / 2.0 + f * p.y / p.z;
        Some(([u, v], p.z))
    }

    /// World direction of the ray through pixel `(u, v)`.
    pub fn ray(&self, u: f32, v: f32) -> Vector {
        let f = self.focal_px();
        let d = Vector::new(
            (u - self.width as f32 / 2.0) / f,
            (v - self.height as f32 / 2.0) / f,
            1.0,
        );
        self.pose.rotation * d.normalize()
    }
}

/// The viewport's camera: it orbits a target point, pans and zooms.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OrbitCamera {
    /// The point orbited and looked at, in the world.
    pub target: Vector,
    /// Angle about world z, from +x (rad).
    pub yaw: f32,
    /// Elevation above the horizontal (rad).
    pub pitch: f32,
    /// Distance from the eye to the target (m).
    pub distance: f32,
    /// Vertical field of view (rad).
    pub fov_y: f32,
}

impl OrbitCamera {
    /// A three-quarter view of the workspace in front of a robot at the origin.
    pub fn looking_at(target: Vector, distance: f32) -> Self {
        Self {
            target,
            yaw: 0.6,
            pitch: 0.5,
            distance,
            fov_y: 0.9,
        }
    }

    /// Eye position in the world.
    pub fn eye(&self) -> Vector {
        let (sy, cy) = self.yaw.sin_cos();
        let (sp, cp) = self.pitch.sin_cos();
        self.target + self.distance * Vector::new(cp * cy, cp * sy, sp)
    }

    /// The pinhole model of this view for an image of `width` × `height`.
    pub fn pinhole(&self, width: u32, height: u32) -> Pinhole {
        Pinhole {
            pose: optical_look_at(self.eye(), self.target),
            fov_y: self.fov_y,
            width: width.max(1),
            height: height.max(1),
        }
    }

    /// Orbits by a mouse drag of `(dx, dy)` pixels.
    pub fn orbit(&mut self, dx: f32, dy: f32) {
        self.yaw -= dx * 0.008;
        self.pitch = (self.pitch + dy * 0.008).clamp(-1.45, 1.45);
    }

    /// Moves the target in the view plane by a drag of `(dx, dy)` pixels in an image
    /// `height` pixels tall, so the point under the cursor stays under it.
    pub fn pan(&mut self, dx: f32, dy: f32, height: f32) {
        let pose = optical_look_at(self.eye(), self.target);
        let metres_per_px = 2.0 * self.distance * (self.fov_y / 2.0).tan() / height.max(1.0);
        let right = pose.rotation * Vector::X;
        let down = pose.rotation * Vector::Y;
        self.target -= (right * dx + down * dy) * metres_per_px;
    }

    /// Zooms by a scroll of `amount` (positive: closer).
    pub fn zoom(&mut self, amount: f32) {
        self.distance = (self.distance * (-amount * 0.002).exp()).clamp(0.2, 20.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera() -> Pinhole {
        Pinhole {
            pose: optical_look_at(Vector::new(1.0, 0.5, 0.8), Vector::new(0.4, 0.0, 0.0)),
            fov_y: 0.9,
            width: 640,
            height: 360,
        }
    }

    #[test]
    fn projection_matrix_agrees_with_the_pixel_model() {
        let cam = camera();
        let clip_from_world = cam.projection_matrix() * cam.view_matrix();
        for p in [
            Vector::new(0.4, 0.0, 0.0),
            Vector::new(0.6, -0.2, 0.1),
            Vector::new(0.2, 0.3, -0.05),
        ] {
            let ([u, v], depth) = cam.project(p).expect("in front");
            let clip = clip_from_world * p.extend(1.0);
            let ndc = clip.truncate() / clip.w;
            let u_clip = (ndc.x + 1.0) / 2.0 * 640.0;
            let v_clip = (1.0 - ndc.y) / 2.0 * 360.0;
            assert!((u - u_clip).abs() < 1e-2 && (v - v_clip).abs() < 1e-2);
            assert!((clip.w - depth).abs() < 1e-5);
            assert!((0.0..=1.0).contains(&ndc.z));
            // The ray through the pixel passes through the point.
            let ray = cam.ray(u, v);
            let to_p = (p - cam.pose.translation).normalize();
            assert!(ray.dot(to_p) > 1.0 - 1e-6);
        }
    }

    #[test]
    fn orbit_pan_and_zoom_keep_looking_at_the_target() {
        let mut orbit = OrbitCamera::looking_at(Vector::new(0.4, 0.0, 0.1), 2.0);
        orbit.orbit(120.0, -40.0);
        orbit.zoom(300.0);
        assert!(orbit.distance < 2.0);
        let before = orbit.target;
        orbit.pan(50.0, 0.0, 720.0);
        assert!((orbit.target - before).length() > 0.0);
        let cam = orbit.pinhole(1280, 720);
        let ([u, v], _) = cam.project(orbit.target).expect("target in front");
        assert!((u - 640.0).abs() < 1e-2 && (v - 360.0).abs() < 1e-2);
    }
}
