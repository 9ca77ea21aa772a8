//! Single-jaw grippers (LeRobot's SO-100 and SO-101): one revolute jaw closing against a jaw
//! that is part of its parent link, with no mimic joint. (A prismatic jaw against a fixed one
//! needs none of this: its position is its opening.) Nothing in the URDF
//! says how wide such a gripper opens or where it grasps, so both are read from the two
//! jaws' geometry (collision shapes, else visual ones) moved through the driver's range:
//! the opening is the gap between the moving jaw's far end and the fixed jaw, and the grasp
//! point half the opening out from the fixed jaw's tip.

use crate::description::{JointKind, LinkDescription, RobotDescription, Shape};
use crate::{Mat3, Pose, Rotation, Vector};

/// Driver positions sampled between the joint's limits.
const SAMPLES: usize = 64;
/// Points of each jaw kept for the gap (every n-th vertex of larger meshes).
const MAX_POINTS: usize = 1500;
/// The part of the moving jaw that grips: points at least this share of the farthest one's
/// distance from the hinge.
const DISTAL_SHARE: f32 = 0.8;
/// How far back from the fixed jaw's tip (m) the grasp point is.
const GRIP_DEPTH: f32 = 0.015;
/// How nearly (cosine) the wrist's last axis must point the jaws' way to be the approach.
const WRIST_ALIGNED: f32 = 0.7;
/// The share of its widest gap at which a jaw counts as fully open.
const SATURATION: f32 = 0.95;
/// The least opening (m) a jaw must give to be a gripper.
const MIN_OPENING: f32 = 0.01;

/// What a single jaw's geometry says about it.
#[derive(Clone, Debug, PartialEq)]
pub struct Jaw {
    /// `(driver position, opening)` ordered by position, the opening (m, 0 closed) changing
    /// steadily along it: the stretch of the driver's range over which the gap widens.
    pub table: Vec<[f32; 2]>,
    /// The grasp frame in the fixed jaw's (the driver's parent link's) frame: half the
    /// opening out from the fixed jaw's tip towards the moving jaw, a little back from the
    /// tip; z the approach (along the wrist's roll axis when that points the jaws' way, else
    /// from the hinge towards the tips), y across the gap towards the moving jaw.
    pub grasp: Pose,
}

/// Whether the joint `driver` of `d` could drive a single jaw: revolute with limits, it mimics
/// nothing, no joint mimics it, and nothing movable hangs below it.
pub fn is_single_jaw(d: &RobotDescription, driver: usize) -> bool {
    let joint = &d.joints[driver];
    let moves = matches!(
        joint.kind,
        JointKind::Revolute {
            limits: Some(_),
            ..
        }
    );
    let followed = d
        .joints
        .iter()
        .any(|j| j.mimic.is_some_and(|(t, _, _)| t == driver));
    let below = d.joints.iter().any(|j| {
        j.is_movable() && j.child != joint.child && d.chain_to(j.child).contains(&joint.child)
    });
    moves && joint.mimic.is_none() && !followed && !below
}

/// Reads the opening and the grasp frame of the single jaw that `driver` moves (see
/// [`is_single_jaw`]); the reason is the error when the geometry gives no opening.
pub fn measure(d: &RobotDescription, driver: usize) -> Result<Jaw, String> {
    let joint = &d.joints[driver];
    let name = &joint.name;
    let JointKind::Revolute {
        axis,
        limits: Some([lo, hi]),
    } = joint.kind
    else {
        return Err(format!(
            "gripper joint `{name}` is not a revolute joint with limits, so it swings no jaw"
        ));
    };
    let (distal, fixed) = jaw_points(d, driver, axis)?;
    let place = |q: f32| joint.origin * Pose::from_rotation(Rotation::from_axis_angle(axis, q));
    // The gap at each driver position: the closest approach of the moving jaw's gripping part
    // to the fixed jaw.
    let gap = |q: f32| {
        let place = place(q);
        distal
            .iter()
            .map(|&p| {
                let p = place * p;
                fixed
                    .iter()
                    .map(|&f| (f - p).length_squared())
                    .fold(f32::INFINITY, f32::min)
            })
            .fold(f32::INFINITY, f32::min)
            .sqrt()
    };
    let opening = opening_stretch(
        (0..SAMPLES)
            .map(|k| lo + (hi - lo) * k as f32 / (SAMPLES - 1) as f32)
            .map(|q| [q, gap(q)])
            .collect(),
    );
    let widest = opening[opening.len() - 1][1];
    if widest < MIN_OPENING {
        return Err(format!(
            "gripper joint `{name}` opens its jaw {:.1} mm from the fixed one over its range [{lo}, {hi}] (a gripper opens at least {:.0} mm)",
            widest * 1000.0,
            MIN_OPENING * 1000.0
        ));
    }
    // The jaws' tips: the moving jaw's point farthest from the hinge, closed and fully open,
    // and the fixed jaw's point it closes onto.
    let radius = |p: Vector| (p - axis * p.dot(axis)).length();
    let tip = distal
        .iter()
        .copied()
        .max_by(|a, b| radius(*a).total_cmp(&radius(*b)))
        .unwrap_or(Vector::ZERO);
    let closed_tip = place(opening[0][0]) * tip;
    let fixed_tip = fixed
        .iter()
        .copied()
        .min_by(|a, b| {
            (*a - closed_tip)
                .length()
                .total_cmp(&(*b - closed_tip).length())
        })
        .unwrap_or(closed_tip);
    let open_tip = place(opening[opening.len() - 1][0]) * tip;
    let grasp = grasp_frame(d, driver, fixed_tip, open_tip, widest);
    let mut table = opening;
    table.sort_by(|a, b| a[0].total_cmp(&b[0]));
    Ok(Jaw { table, grasp })
}

/// The moving jaw's gripping part (in its own frame, far from the hinge's `axis`) and the
/// fixed jaw's points (in the parent link's frame: the parent and what is bolted to it), or
/// why there are none.
fn jaw_points(
    d: &RobotDescription,
    driver: usize,
    axis: Vector,
) -> Result<(Vec<Vector>, Vec<Vector>), String> {
    let joint = &d.joints[driver];
    let moving = link_points(&d.links[joint.child]);
    let mut fixed = link_points(&d.links[joint.parent]);
    for j in d
        .joints
        .iter()
        .filter(|j| j.parent == joint.parent && !j.is_movable())
    {
        fixed.extend(
            link_points(&d.links[j.child])
                .into_iter()
                .map(|p| j.origin * p),
        );
    }
    let no_geometry = |link: usize| {
        format!(
            "gripper joint `{}`: link `{}` has no geometry to grip with, so its opening cannot be measured",
            joint.name, d.links[link].name
        )
    };
    if moving.is_empty() {
        return Err(no_geometry(joint.child));
    }
    if fixed.is_empty() {
        return Err(no_geometry(joint.parent));
    }
    Ok((distal_points(&moving, axis), fixed))
}

/// From sampled `[driver position, gap]`, the stretch from the closed end (the narrower one)
/// over which the gap widens, as far as it first gets within [`SATURATION`] of its widest (a
/// jaw swung far past square gains little gap: its tip goes round, away from the object),
/// the gap less its closed value: `[position, opening]`, closed first.
fn opening_stretch(mut samples: Vec<[f32; 2]>) -> Vec<[f32; 2]> {
    if samples[0][1] > samples[samples.len() - 1][1] {
        samples.reverse();
    }
    let mut opening = vec![samples[0]];
    for &s in &samples[1..] {
        if s[1] + 1e-4 < opening[opening.len() - 1][1] {
            break;
        }
        opening.push(s);
    }
    let closed = opening[0][1];
    let most = opening[opening.len() - 1][1] - closed;
    if let Some(end) = opening
        .iter()
        .position(|s| s[1] - closed >= SATURATION * most)
    {
        opening.truncate(end + 1);
    }
    opening.iter().map(|[q, g]| [*q, g - closed]).collect()
}

/// The grasp frame (see [`Jaw::grasp`]) from the fixed jaw's tip, the moving jaw's tip fully
/// open and the opening, in the parent link's frame.
fn grasp_frame(
    d: &RobotDescription,
    driver: usize,
    fixed_tip: Vector,
    open_tip: Vector,
    widest: f32,
) -> Pose {
    let joint = &d.joints[driver];
    // The approach: along the wrist's last axis when it points the jaws' way (so the wrist's
    // roll turns the jaws about the approach, and an arm of five joints can point the jaws
    // down and turn them), else from the hinge towards the tips.
    let tips = (fixed_tip + open_tip) / 2.0;
    let outward = (tips - joint.origin.translation).normalize_or(Vector::Z);
    let approach = match wrist_axis(d, joint.parent) {
        Some(wrist) if wrist.dot(outward).abs() > WRIST_ALIGNED => {
            wrist * wrist.dot(outward).signum()
        }
        _ => outward,
    };
    // Across the gap, square to the approach; the grasp point half the opening out from the
    // fixed jaw's tip (an object as wide as the opening fits), a little back from it.
    let gap = open_tip - fixed_tip;
    let across =
        (gap - approach * gap.dot(approach)).normalize_or(approach.any_orthonormal_vector());
    let centre = fixed_tip + across * (widest / 2.0) - approach * GRIP_DEPTH;
    let x = across.cross(approach);
    Pose::from_parts(
        centre,
        Rotation::from_mat3(&Mat3::from_cols(x, across, approach)),
    )
}

/// The axis of the nearest movable joint above `link` (a wrist's roll), in `link`'s frame,
/// if it is revolute.
fn wrist_axis(d: &RobotDescription, link: usize) -> Option<Vector> {
    // `link`'s orientation in the frame of the link the joint moves.
    let mut to_link = Rotation::IDENTITY;
    let mut current = link;
    while let Some(joint) = d.parent_joint(current) {
        match joint.kind {
            JointKind::Revolute { axis, .. } => return Some(to_link.inverse() * axis),
            JointKind::Prismatic { .. } => return None,
            JointKind::Fixed => {
                to_link = joint.origin.rotation * to_link;
                current = joint.parent;
            }
        }
    }
    None
}

/// Points on a link's collision shapes (its visual ones when it has none), in the link's
/// frame: mesh vertices (at most [`MAX_POINTS`], evenly picked), a box's corners, the ends
/// and rims of round shapes.
pub fn link_points(link: &LinkDescription) -> Vec<Vector> {
    let geometry = if link.collisions.is_empty() {
        &link.visuals
    } else {
        &link.collisions
    };
    let mut points = Vec::new();
    for g in geometry {
        let local: Vec<Vector> = match &g.shape {
            Shape::Mesh { mesh, .. } => {
                let stride = mesh.vertices.len().div_ceil(MAX_POINTS).max(1);
                mesh.vertices.iter().step_by(stride).copied().collect()
            }
            Shape::Box { half_extents: h } => (0..8)
                .map(|k| {
                    let s = |bit: usize| if k & bit == 0 { -1.0 } else { 1.0 };
                    Vector::new(s(1) * h.x, s(2) * h.y, s(4) * h.z)
                })
                .collect(),
            Shape::Sphere { radius } => round(*radius, 0.0),
            Shape::Cylinder { radius, length } | Shape::Capsule { radius, length } => {
                round(*radius, length / 2.0)
            }
        };
        points.extend(local.into_iter().map(|p| g.origin * p));
    }
    points
}

/// Points on a round shape about z: rims of radius `radius` at ±`half_length`, and its ends.
fn round(radius: f32, half_length: f32) -> Vec<Vector> {
    let mut points = vec![
        Vector::new(0.0, 0.0, half_length + radius),
        Vector::new(0.0, 0.0, -half_length - radius),
    ];
    for k in 0..8 {
        let a = k as f32 * std::f32::consts::FRAC_PI_4;
        for z in [-half_length, half_length] {
            points.push(Vector::new(radius * a.cos(), radius * a.sin(), z));
        }
    }
    points
}

/// The moving jaw's gripping part: the points far from the hinge's `axis` (through the link's
/// origin).
fn distal_points(points: &[Vector], axis: Vector) -> Vec<Vector> {
    let radius = |p: Vector| (p - axis * p.dot(axis)).length();
    let far = points.iter().map(|&p| radius(p)).fold(0.0, f32::max);
    points
        .iter()
        .copied()
        .filter(|&p| radius(p) >= DISTAL_SHARE * far)
        .collect()
}
