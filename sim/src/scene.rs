//! What the renderer draws: every visual of the robot and every collider of the task scene,
//! posed in the world.
//!
//! Robot links are drawn from the URDF's visual geometry. Task objects have no separate
//! visuals; their colliders are drawn with the colour the task packed into the collider's
//! `user_data` with [`color_tag`] (untagged colliders are drawn in [`UNTAGGED_RGBA`]).

use std::collections::HashSet;

use rapier3d::prelude::*;

use crate::description::Shape;
use crate::env::Env;

/// One thing to draw: a shape in its world pose, with a colour.
#[derive(Clone, Debug)]
pub struct Visual {
    /// World pose of the shape's frame (cylinders and capsules along local z).
    pub pose: Pose,
    /// The shape to draw, in `pose`'s frame.
    pub shape: Shape,
    /// Linear RGBA in 0..1.
    pub rgba: [f32; 4],
}

/// Colour of scene colliders a task did not tag.
pub const UNTAGGED_RGBA: [f32; 4] = [0.6, 0.6, 0.6, 1.0];

/// Packs an RGBA colour into a collider's `user_data` (bit 64 marks the value as a colour).
pub fn color_tag(rgba: [f32; 4]) -> u128 {
    let bytes = rgba.map(|c| (c.clamp(0.0, 1.0) * 255.0).round() as u8);
    (1u128 << 64) | u32::from_le_bytes(bytes) as u128
}

/// The colour packed by [`color_tag`], if `user_data` holds one.
pub fn tagged_color(user_data: u128) -> Option<[f32; 4]> {
    if user_data >> 64 != 1 {
        return None;
    }
    let bytes = (user_data as u32).to_le_bytes();
    Some(bytes.map(|b| b as f32 / 255.0))
}

/// Every visual of `env`: the robot's, then the scene's.
pub fn visuals(env: &Env) -> Vec<Visual> {
    let world = env.world();
    let robot = env.robot();
    let description = env.description();
    let mut out = Vec::new();
    for (index, link) in description.links.iter().enumerate() {
        if link.visuals.is_empty() {
            continue;
        }
        let link_pose = robot.link_pose(world, index);
        for visual in &link.visuals {
            out.push(Visual {
                pose: link_pose * visual.origin,
                shape: visual.shape.clone(),
                rgba: visual.rgba,
            });
        }
    }
    let robot_colliders: HashSet<ColliderHandle> = robot.colliders().collect();
    for (handle, collider) in world.colliders.iter() {
        if robot_colliders.contains(&handle) || collider.is_sensor() {
            continue;
        }
        if let Some((pose, shape)) = collider_shape(collider) {
            out.push(Visual {
                pose,
                shape,
                rgba: tagged_color(collider.user_data).unwrap_or(UNTAGGED_RGBA),
            });
        }
    }
    out
}

/// A collider's shape as a drawable [`Shape`] and the pose of that shape's frame.
/// Shapes with no drawable counterpart (heightfields, compounds) give `None`.
fn collider_shape(collider: &Collider) -> Option<(Pose, Shape)> {
    let pose = *collider.position();
    let shape = collider.shape();
    if let Some(cuboid) = shape.as_cuboid() {
        return Some((
            pose,
            Shape::Box {
                half_extents: cuboid.half_extents,
            },
        ));
    }
    if let Some(ball) = shape.as_ball() {
        return Some((
            pose,
            Shape::Sphere {
                radius: ball.radius,
            },
        ));
    }
    // Parry's cylinders stand along y; ours along z.
    let y_to_z = Rotation::from_rotation_x(-std::f32::consts::FRAC_PI_2);
    if let Some(cylinder) = shape.as_cylinder() {
        return Some((
            pose * Pose::from_rotation(y_to_z),
            Shape::Cylinder {
                radius: cylinder.radius,
                length: 2.0 * cylinder.half_height,
            },
        ));
    }
    if let Some(capsule) = shape.as_capsule() {
        let a = capsule.segment.a;
        let b = capsule.segment.b;
        let axis = (b - a).normalize_or(Vector::Z);
        let centre = (a + b) / 2.0;
        let local = Pose::from_parts(centre, Rotation::from_rotation_arc(Vector::Z, axis));
        return Some((
            pose * local,
            Shape::Capsule {
                radius: capsule.radius,
                length: (b - a).length(),
            },
        ));
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colour_tags_round_trip_and_plain_user_data_is_not_a_colour() {
        let rgba = [1.0, 0.5, 0.0, 1.0];
        let back = tagged_color(color_tag(rgba)).expect("a colour");
        for (a, b) in rgba.iter().zip(back) {
            assert!((a - b).abs() < 1.0 / 255.0);
        }
        assert_eq!(tagged_color(0), None);
        assert_eq!(tagged_color(42), None);
    }
}
