//! What the renderer draws: every visual of the robot and every collider of the task scene,
//! posed in the world.
//!
//! Robot links are drawn from the URDF's visual geometry. Task objects have no separate
//! visuals; their colliders are drawn with the colour the task packed into the collider's
//! `user_data` with [`color_tag`] (untagged colliders are drawn in [`UNTAGGED_RGBA`]).

use std::collections::HashSet;

use rapier3d::prelude::*;

use crate::description::{RobotDescription, Shape};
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
    out.extend(scene_colliders(env).map(|(_, visual)| visual));
    out
}

/// The task scene's drawable colliders (not the robot's, not sensors), each with the body it
/// is attached to.
fn scene_colliders(env: &Env) -> impl Iterator<Item = (Option<RigidBodyHandle>, Visual)> + '_ {
    let robot_colliders: HashSet<ColliderHandle> = env.robot().colliders().collect();
    env.world()
        .colliders
        .iter()
        .filter(move |(handle, collider)| {
            !robot_colliders.contains(handle) && !collider.is_sensor()
        })
        .filter_map(|(_, collider)| {
            let (pose, shape) = collider_shape(collider)?;
            let visual = Visual {
                pose,
                shape,
                rgba: tagged_color(collider.user_data).unwrap_or(UNTAGGED_RGBA),
            };
            Some((collider.parent(), visual))
        })
}

/// A scene whose moving parts are posed by named frames: a recorded episode drawn from its
/// `/tf` alone (the episode browser's replay), the shapes coming from the robot's description
/// and the task's scene, the poses from the file.
#[derive(Clone, Debug)]
pub struct PosedScene {
    parts: Vec<Part>,
}

/// One drawable of a [`PosedScene`]: its pose in the frame that carries it (`None`: the
/// world, for the scene's fixed parts).
#[derive(Clone, Debug)]
struct Part {
    frame: Option<String>,
    visual: Visual,
}

impl PosedScene {
    /// The links of `description` (each carried by the frame of its name) and the scene of
    /// `env`'s task: its objects carried by their frames ([`crate::task::Task::object_bodies`]),
    /// the rest fixed where `env` has it. `env`'s own robot is left out, so an operator's
    /// robot recorded in a task is drawn from its own description.
    pub fn new(description: &RobotDescription, env: &Env) -> Self {
        let mut parts = Vec::new();
        for link in &description.links {
            for visual in &link.visuals {
                parts.push(Part {
                    frame: Some(link.name.clone()),
                    visual: Visual {
                        pose: visual.origin,
                        shape: visual.shape.clone(),
                        rgba: visual.rgba,
                    },
                });
            }
        }
        let objects = env.task().object_bodies();
        let state = env.privileged_state();
        for (body, mut visual) in scene_colliders(env) {
            let object = body.and_then(|b| objects.iter().find(|(_, o)| *o == b));
            let frame = match object {
                Some(&(name, _)) => {
                    let body_pose = state.object(name).unwrap_or(Pose::IDENTITY);
                    visual.pose = body_pose.inverse() * visual.pose;
                    Some(name.to_string())
                }
                None => None,
            };
            parts.push(Part { frame, visual });
        }
        Self { parts }
    }

    /// The frames that pose the scene's moving parts (each once, in order).
    pub fn frames(&self) -> Vec<&str> {
        let mut names: Vec<&str> = Vec::new();
        for name in self.parts.iter().filter_map(|p| p.frame.as_deref()) {
            if !names.contains(&name) {
                names.push(name);
            }
        }
        names
    }

    /// Every visual, its frame posed by `frame` (a part whose frame it does not know is left
    /// out).
    pub fn visuals(&self, frame: impl Fn(&str) -> Option<Pose>) -> Vec<Visual> {
        self.parts
            .iter()
            .filter_map(|part| {
                let carrier = match &part.frame {
                    Some(name) => frame(name)?,
                    None => Pose::IDENTITY,
                };
                Some(Visual {
                    pose: carrier * part.visual.pose,
                    ..part.visual.clone()
                })
            })
            .collect()
    }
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

    #[test]
    fn a_posed_scene_posed_by_the_live_frames_draws_what_the_live_scene_draws() {
        use crate::env::EnvConfig;
        use crate::task::TaskKind;
        for task in [TaskKind::Lift, TaskKind::Door] {
            let mut env = Env::new(EnvConfig::new(task, 3)).expect("env");
            let scene = PosedScene::new(env.description(), &env);
            // Move things: the tool and the objects leave their reset poses.
            let command = tandem_command::TeleopCommand {
                linear: [0.1, 0.05, -0.1],
                ..Default::default()
            };
            for _ in 0..40 {
                env.step(&command);
            }
            let description = env.description().clone();
            let state = env.privileged_state();
            let frame = |name: &str| {
                description
                    .link_index(name)
                    .map(|i| env.robot().link_pose(env.world(), i))
                    .or_else(|| state.object(name))
            };
            let posed = scene.visuals(frame);
            let live = visuals(&env);
            assert_eq!(posed.len(), live.len(), "{task:?}");
            for (p, l) in posed.iter().zip(&live) {
                assert!((p.pose.translation - l.pose.translation).length() < 1e-5);
                assert!(p.pose.rotation.dot(l.pose.rotation).abs() > 1.0 - 1e-5);
            }
            assert!(
                scene
                    .frames()
                    .iter()
                    .any(|f| task.object_names().contains(f))
            );
        }
    }
}
