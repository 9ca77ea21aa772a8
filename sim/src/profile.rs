//! What the simulator needs to know about an operator's robot beyond its URDF: the tool link,
//! a home posture, the gripper and the base. Read from a profile beside the URDF
//! (`NAME.tandem.toml`, or one named on the command line), with the home posture from a MoveIt
//! SRDF (`NAME.srdf`) when there is one; whatever neither gives is inferred from the URDF, and
//! every inference is said ([`ResolvedProfile::notes`]). `tandem robot inspect` prints it and
//! writes the profile for the operator to edit.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use rand::{Rng, SeedableRng};
use rapier3d::prelude::nalgebra;
use serde::{Deserialize, Serialize};

use crate::assets::RobotSetup;
use crate::control::IkParams;
use crate::description::{JointKind, RobotDescription};
use crate::task::lift::{CUBE_HALF, Layout};
use crate::{Pose, Vector};

/// A robot profile as written in `NAME.tandem.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotProfile {
    /// The link whose origin is the tool centre point (offset by `tool_offset`).
    pub tcp_link: String,
    /// The tool centre point in `tcp_link`'s frame, where no link of the URDF sits there (a
    /// single-jaw gripper's grasp point between its jaws); absent: `tcp_link`'s origin.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tool_offset: Option<ToolOffset>,
    /// Home posture: joint name → position (rad or m). Joints not named start at zero.
    #[serde(default)]
    pub home: BTreeMap<String, f32>,
    /// The gripper, if the robot has one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gripper: Option<GripperProfile>,
    /// How the robot stands: bolted down, or on a base that drives.
    #[serde(default)]
    pub base: BaseKind,
    /// Cameras on the robot: camera name → the link that is its optical frame (z forward,
    /// x right, y down).
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub cameras: BTreeMap<String, String>,
    /// Where the lift task's cube starts, when the built-in region is out of the robot's
    /// reach (inferred from the reach measured from the home posture).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lift: Option<Layout>,
}

/// A pose in a link's frame as a URDF `<origin>` writes it.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ToolOffset {
    /// Translation (m).
    pub xyz: [f32; 3],
    /// Roll, pitch, yaw (rad), applied about x, then y, then z (URDF's convention).
    #[serde(default)]
    pub rpy: [f32; 3],
}

impl ToolOffset {
    /// The offset as a pose.
    pub fn pose(&self) -> Pose {
        let [r, p, y] = self.rpy;
        Pose::from_parts(Vector::from(self.xyz), crate::description::rpy(r, p, y))
    }

    /// The offset of `pose`, rounded to 0.1 mm and 0.001 rad as a profile writes it.
    pub fn of(pose: Pose) -> Self {
        let (yaw, pitch, roll) = pose.rotation.to_euler(rapier3d::glamx::EulerRot::ZYX);
        let round = |v: f32, unit: f32| (v / unit).round() * unit;
        Self {
            xyz: pose.translation.to_array().map(|v| round(v, 1e-4)),
            rpy: [roll, pitch, yaw].map(|v| round(v, 1e-3)),
        }
    }
}

/// A gripper: one joint drives it, and the other fingers mimic it or are fixed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GripperProfile {
    /// The driver joint: prismatic (its upper limit is open, its lower closed), revolute
    /// moving a linkage (open and closed are read from the fingers' kinematics), or one jaw,
    /// revolute or prismatic, against a jaw fixed to its parent link (its opening read from
    /// the jaws' geometry, see [`crate::jaw`]).
    pub joint: String,
}

/// How a robot stands in a scene.
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, strum::IntoStaticStr,
)]
#[serde(rename_all = "snake_case")]
#[strum(serialize_all = "snake_case")]
pub enum BaseKind {
    /// Bolted to the world (an arm on a table).
    #[default]
    Fixed,
    /// A base that drives on the floor (differential drive: forward speed and yaw rate).
    Mobile,
}

/// Where a resolved profile came from.
#[derive(Clone, Debug, PartialEq)]
pub enum ProfileSource {
    /// A profile file.
    File(PathBuf),
    /// Inferred from the URDF (the home posture from this SRDF, if any).
    Inferred {
        /// The SRDF whose group state gave the home posture.
        srdf: Option<PathBuf>,
    },
}

/// A profile ready to drive, with what was inferred and what looks wrong.
#[derive(Clone, Debug, PartialEq)]
pub struct ResolvedProfile {
    /// The profile.
    pub profile: RobotProfile,
    /// Where it came from.
    pub source: ProfileSource,
    /// What was inferred, and from what (empty for a complete profile file).
    pub notes: Vec<String>,
    /// Links the physics may not simulate stably (tiny masses, impossible inertias).
    pub warnings: Vec<String>,
}

/// A profile that cannot be used, naming the file and the problem.
#[derive(Debug, thiserror::Error)]
pub enum ProfileError {
    /// The profile file could not be read or parsed.
    #[error("{file}: {problem}")]
    BadFile {
        /// The profile (or SRDF) file.
        file: PathBuf,
        /// What is wrong with it.
        problem: String,
    },
    /// The profile names something the URDF does not have, or misuses it.
    #[error("{file}: {problem} (in the robot {urdf})")]
    Mismatch {
        /// The profile (or SRDF) file.
        file: PathBuf,
        /// The URDF it was checked against.
        urdf: PathBuf,
        /// What does not match.
        problem: String,
    },
}

/// The profile file that goes with a URDF: `NAME.tandem.toml` beside `NAME.urdf`.
pub fn profile_path_for(urdf: &Path) -> PathBuf {
    urdf.with_extension("tandem.toml")
}

/// Link names that say "this is the tool point", in order of preference.
const TCP_NAMES: [&str; 9] = [
    "tcp",
    "tool0",
    "tool_center_point",
    "grasptarget",
    "grasp",
    "eef",
    "end_effector",
    "ee_link",
    "flange",
];

/// Candidate postures tried when inferring a home posture.
const HOME_CANDIDATES: usize = 2000;
/// The best-scoring candidates whose room to move is then measured.
const HOME_FINALISTS: usize = 24;
/// How far (m) the room-to-move test jogs the tool each way.
const ROOM_M: f32 = 0.45;

impl RobotProfile {
    /// Reads a profile file (TOML), errors naming the file and the line.
    pub fn load(path: &Path) -> Result<Self, ProfileError> {
        let bad = |problem: String| ProfileError::BadFile {
            file: path.to_path_buf(),
            problem,
        };
        let text = crate::files::read_text(path, crate::files::MAX_DESCRIPTION_BYTES)
            .map_err(|e| bad(format!("cannot read: {e}")))?;
        Self::parse(&text, path)
    }

    /// Reads a profile from its TOML text (`origin` names it in errors: the file, or the
    /// episode it was recorded in).
    pub fn parse(text: &str, origin: &Path) -> Result<Self, ProfileError> {
        toml::from_str(text).map_err(|e| ProfileError::BadFile {
            file: origin.to_path_buf(),
            problem: format!("not a robot profile: {e}"),
        })
    }

    /// The profile as TOML, with a header saying what each field is for.
    pub fn to_toml(&self) -> String {
        let body = toml::to_string_pretty(self).unwrap_or_default();
        format!(
            "# Tandem robot profile: what the simulator needs beyond the URDF.\n\
             # tcp_link: the tool centre point, [tool_offset] xyz, rpy: where it is in that link;\n\
             # [home]: joint = position (rad or m);\n\
             # [gripper] joint: the driver, prismatic, a revolute linkage (other fingers mimic it)\n\
             # or a single jaw against a fixed one;\n\
             # base: fixed | mobile; [cameras]: name = optical-frame link;\n\
             # [lift] cube_x, cube_y: where the cube starts (m), when nearer than the built-in arm's.\n{body}"
        )
    }

    /// The simulator's setup for this profile.
    pub fn setup(&self) -> RobotSetup {
        RobotSetup {
            tcp_link: self.tcp_link.clone(),
            tool_offset: self.tool_offset.map(|o| o.pose()),
            gripper_joint: self.gripper.as_ref().map(|g| g.joint.clone()),
            home: self.home.iter().map(|(j, q)| (j.clone(), *q)).collect(),
            cameras: self
                .cameras
                .iter()
                .map(|(c, l)| (c.clone(), l.clone()))
                .collect(),
            base: self.base,
            lift_layout: self.lift,
        }
    }

    /// Checks the profile against the URDF: every name exists, the gripper is a prismatic
    /// or revolute driver that mimics nothing, the home posture is within the joints'
    /// limits.
    pub fn check(&self, d: &RobotDescription, file: &Path) -> Result<(), ProfileError> {
        let mismatch = |problem: String| ProfileError::Mismatch {
            file: file.to_path_buf(),
            urdf: d.source.clone(),
            problem,
        };
        if d.link_index(&self.tcp_link).is_none() {
            return Err(mismatch(format!(
                "tcp_link `{}` is not a link of the robot",
                self.tcp_link
            )));
        }
        for (joint, &q) in &self.home {
            let Some(j) = d.joint_index(joint) else {
                return Err(mismatch(format!(
                    "home: `{joint}` is not a joint of the robot"
                )));
            };
            if let Some([lo, hi]) = limits(&d.joints[j].kind)
                && !(lo - 1e-4..=hi + 1e-4).contains(&q)
            {
                return Err(mismatch(format!(
                    "home: `{joint}` = {q} is outside its limits [{lo}, {hi}]"
                )));
            }
        }
        if let Some(g) = &self.gripper {
            match d.joint_index(&g.joint).map(|j| &d.joints[j]) {
                None => {
                    return Err(mismatch(format!(
                        "gripper joint `{}` is not a joint of the robot",
                        g.joint
                    )));
                }
                Some(j) if matches!(j.kind, JointKind::Fixed) || j.mimic.is_some() => {
                    return Err(mismatch(format!(
                        "gripper joint `{}` must be a prismatic or revolute joint that mimics no other (its fingers mimic it)",
                        g.joint
                    )));
                }
                Some(_) => {}
            }
        }
        for (camera, link) in &self.cameras {
            let named = !camera.is_empty()
                && camera
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-');
            if !named {
                return Err(mismatch(format!(
                    "camera `{camera}`: a camera's name is letters, digits, `_` and `-` (it names the topic /camera/NAME/image)"
                )));
            }
            if d.link_index(link).is_none() {
                return Err(mismatch(format!(
                    "camera `{camera}`: `{link}` is not a link of the robot"
                )));
            }
        }
        Ok(())
    }
}

impl ResolvedProfile {
    /// The profile for `description`: from `explicit` if given, else from the profile file
    /// beside the URDF if there is one, else inferred (with the home posture from an SRDF
    /// beside the URDF when there is one).
    pub fn resolve(d: &RobotDescription, explicit: Option<&Path>) -> Result<Self, ProfileError> {
        let beside = profile_path_for(&d.source);
        let file = explicit
            .map(Path::to_path_buf)
            .or_else(|| beside.is_file().then_some(beside));
        let mut warnings = inertia_warnings(d);
        if let Some(file) = file {
            let profile = RobotProfile::load(&file)?;
            profile.check(d, &file)?;
            warnings.extend(gripper_warnings(d, &profile));
            return Ok(Self {
                profile,
                source: ProfileSource::File(file),
                notes: Vec::new(),
                warnings,
            });
        }
        let (mut profile, mut notes) = infer(d);
        let srdf = d.source.with_extension("srdf");
        let srdf = if srdf.is_file() {
            let (state, home) = srdf_home(&srdf, d)?;
            notes.retain(|n| !n.starts_with("home:"));
            notes.push(format!("home: group state `{state}` of {}", srdf.display()));
            profile.home = home;
            profile.check(d, &srdf)?;
            Some(srdf)
        } else {
            None
        };
        warnings.extend(gripper_warnings(d, &profile));
        Ok(Self {
            profile,
            source: ProfileSource::Inferred { srdf },
            notes,
            warnings,
        })
    }
}

/// A profile inferred from the URDF alone, and what was inferred from what.
pub fn infer(d: &RobotDescription) -> (RobotProfile, Vec<String>) {
    let mut notes = Vec::new();
    let (gripper, jaw) = match infer_gripper(d) {
        Some(Gripper::Driver(g)) => (Some(g), None),
        Some(Gripper::Jaw(g)) => match crate::jaw::measure(d, g) {
            Ok(jaw) => (Some(g), Some(jaw)),
            Err(why) => {
                notes.push(format!(
                    "gripper: joint `{}` looks like a single jaw, but {why}",
                    d.joints[g].name
                ));
                (None, None)
            }
        },
        None => (None, None),
    };
    // A finger: carried by the driver or by one of its followers.
    let in_gripper = |link: usize| {
        gripper.is_some_and(|g| {
            d.chain_to(link).iter().skip(1).any(|&l| {
                let j = l - 1;
                j == g || d.joints[j].mimic.is_some_and(|(t, _, _)| t == g)
            })
        })
    };
    let wheels = wheel_joints(d);
    let (tcp, named) = infer_tcp(d, gripper, &wheels, &in_gripper);
    let tcp_name = d.links[tcp].name.clone();
    notes.push(match (gripper, &jaw) {
        (Some(g), Some(jaw)) => format!(
            "gripper: single jaw `{}` (revolute) against a jaw fixed to `{}`, opening {:.0} mm (measured from their geometry)",
            d.joints[g].name,
            d.links[d.joints[g].parent].name,
            jaw.table.iter().map(|[_, w]| *w).fold(0.0, f32::max) * 1000.0
        ),
        (Some(g), None) => format!(
            "gripper: {} joint `{}`{}",
            match d.joints[g].kind {
                JointKind::Revolute { .. } => "revolute (linkage)",
                _ => "prismatic",
            },
            d.joints[g].name,
            match mimics_of(d, g) {
                0 => String::new(),
                n => format!(" with {n} mimic joint(s)"),
            }
        ),
        (None, _) => "gripper: none (no prismatic finger, revolute joint with mimic followers, or single jaw named like one, after the wrist)".to_string(),
    });
    // A single jaw's tool point is between the jaws, where the URDF has no link.
    let tool_offset = jaw.filter(|_| !named).map(|jaw| jaw.grasp);
    notes.push(match tool_offset {
        Some(_) => {
            format!("tcp_link: `{tcp_name}`, offset to the middle of the jaws' gap (tool_offset)")
        }
        None => format!("tcp_link: `{tcp_name}`"),
    });
    let base = if wheels.len() >= 2 {
        let names: Vec<&str> = wheels.iter().map(|&j| d.joints[j].name.as_str()).collect();
        notes.push(format!(
            "base: mobile (continuous wheel joints {}; driven as a differential-drive base)",
            names.join(", ")
        ));
        BaseKind::Mobile
    } else {
        notes.push("base: fixed".to_string());
        BaseKind::Fixed
    };
    let arm = arm_joints(d, tcp);
    // The home posture is scored on the tool point itself.
    let (tooled, tool) = with_tool(d, tcp, tool_offset);
    let home = if arm.is_empty() {
        notes.push("home: no arm joints between the root and the tool".to_string());
        BTreeMap::new()
    } else {
        let (q, how) = infer_home(&tooled, tool, &arm);
        notes.push(format!("home: {how}"));
        arm.iter()
            .zip(q)
            .map(|(&j, q)| (d.joints[j].name.clone(), q))
            .collect()
    };
    let lift = (base == BaseKind::Fixed && !arm.is_empty())
        .then(|| lift_layout(&tooled, tool, &arm, &home_posture(d, &arm, &home)))
        .flatten();
    if let Some(layout) = &lift {
        notes.push(format!(
            "lift: the cube starts nearer the base (x {:.2}–{:.2} m, y {:.2}–{:.2} m): the tool reaches the table {} from it",
            layout.cube_x[0],
            layout.cube_x[1],
            layout.cube_y[0],
            layout.cube_y[1],
            layout
                .reach
                .map(|[lo, hi]| format!("{lo:.2}–{hi:.2} m"))
                .unwrap_or_default()
        ));
    }
    let profile = RobotProfile {
        tcp_link: tcp_name,
        tool_offset: tool_offset.map(ToolOffset::of),
        lift,
        home,
        gripper: gripper.map(|g| GripperProfile {
            joint: d.joints[g].name.clone(),
        }),
        base,
        cameras: BTreeMap::new(),
    };
    (profile, notes)
}

/// The joint limits of a movable joint (continuous: one turn either way).
fn limits(kind: &JointKind) -> Option<[f32; 2]> {
    match kind {
        JointKind::Revolute { limits, .. } => {
            Some(limits.unwrap_or([-std::f32::consts::PI, std::f32::consts::PI]))
        }
        JointKind::Prismatic { limits, .. } => Some(*limits),
        JointKind::Fixed => None,
    }
}

fn mimics_of(d: &RobotDescription, joint: usize) -> usize {
    d.joints
        .iter()
        .filter(|j| j.mimic.is_some_and(|(t, _, _)| t == joint))
        .count()
}

/// Whether link `link` has no movable joint below it.
fn is_leaf(d: &RobotDescription, link: usize) -> bool {
    !d.joints
        .iter()
        .any(|j| j.is_movable() && d.chain_to(j.child).contains(&link) && j.child != link)
}

/// An inferred gripper's driver joint.
enum Gripper {
    /// Fingers that move with the driver (prismatic, or a linkage of mimic joints).
    Driver(usize),
    /// One revolute jaw against a fixed one.
    Jaw(usize),
}

/// Names of links or joints that say "this moves a jaw".
const JAW_NAMES: [&str; 4] = ["jaw", "finger", "gripper", "grip"];

/// A gripper's driver, below at least one other movable joint (after the wrist), mimicking
/// none: a prismatic finger with nothing movable below it (a Panda hand), or a revolute
/// joint that at least two others mimic with nothing below it but its followers (a
/// linkage, as UFactory's and Robotiq's), the one with the most mimic followers first; else
/// the one revolute joint with nothing movable below it whose name or child link's name says
/// jaw, finger or gripper (a single jaw, LeRobot's SO-100: a hand has many such joints, and
/// is no gripper).
fn infer_gripper(d: &RobotDescription) -> Option<Gripper> {
    let after_wrist = |j: &crate::description::JointDescription| {
        d.chain_to(j.parent)
            .iter()
            .filter_map(|&l| d.parent_joint(l))
            .any(|p| p.is_movable())
    };
    if let Some(driver) = infer_finger_driver(d, &after_wrist) {
        return Some(Gripper::Driver(driver));
    }
    let named = |j: &crate::description::JointDescription| {
        let names = [j.name.to_lowercase(), d.links[j.child].name.to_lowercase()];
        names
            .iter()
            .any(|n| JAW_NAMES.iter().any(|jaw| n.contains(jaw)))
    };
    let mut jaws = (0..d.joints.len()).filter(|&j| {
        crate::jaw::is_single_jaw(d, j) && after_wrist(&d.joints[j]) && named(&d.joints[j])
    });
    match (jaws.next(), jaws.next()) {
        (Some(j), None) => Some(Gripper::Jaw(j)),
        _ => None,
    }
}

/// A driver whose fingers move with it: see [`infer_gripper`].
fn infer_finger_driver(
    d: &RobotDescription,
    after_wrist: &dyn Fn(&crate::description::JointDescription) -> bool,
) -> Option<usize> {
    let only_followers_below = |driver: usize| {
        d.joints.iter().enumerate().all(|(k, j)| {
            !j.is_movable()
                || k == driver
                || !d.chain_to(j.child).contains(&d.joints[driver].child)
                || j.mimic.is_some_and(|(t, _, _)| t == driver)
        })
    };
    d.joints
        .iter()
        .enumerate()
        .filter(|(_, j)| j.mimic.is_none())
        .filter(|(i, j)| match j.kind {
            JointKind::Prismatic { .. } => is_leaf(d, j.child),
            JointKind::Revolute {
                limits: Some(_), ..
            } => mimics_of(d, *i) >= 2 && only_followers_below(*i),
            _ => false,
        })
        .filter(|(_, j)| after_wrist(j))
        .max_by_key(|(i, _)| (mimics_of(d, *i), std::cmp::Reverse(*i)))
        .map(|(i, _)| i)
}

/// The links a gripper grips with: the driver's and its followers' child links, and for a
/// single jaw the link its fixed jaw is part of.
pub fn gripper_links(d: &RobotDescription, driver: usize) -> Vec<usize> {
    let mut links: Vec<usize> = d
        .joints
        .iter()
        .enumerate()
        .filter(|(k, j)| *k == driver || j.mimic.is_some_and(|(t, _, _)| t == driver))
        .map(|(_, j)| j.child)
        .collect();
    if crate::jaw::is_single_jaw(d, driver) {
        links.push(d.joints[driver].parent);
    }
    links
}

/// Gripper links with no collision shapes: they collide as drawn (see
/// [`RobotDescription::collide_as_drawn`]), which the operator should know.
fn gripper_warnings(d: &RobotDescription, profile: &RobotProfile) -> Vec<String> {
    let Some(driver) = profile
        .gripper
        .as_ref()
        .and_then(|g| d.joint_index(&g.joint))
    else {
        return Vec::new();
    };
    let bare: Vec<String> = gripper_links(d, driver)
        .into_iter()
        .filter(|&l| d.links[l].drawn_only())
        .map(|l| format!("`{}`", d.links[l].name))
        .collect();
    if bare.is_empty() {
        return Vec::new();
    }
    vec![format!(
        "gripper link(s) {} have no collision shapes: they collide as drawn (their visual shapes' convex hulls)",
        bare.join(", ")
    )]
}

/// Wheels: continuous joints whose child link is a leaf, not mimicking anything.
fn wheel_joints(d: &RobotDescription) -> Vec<usize> {
    d.joints
        .iter()
        .enumerate()
        .filter(|(_, j)| {
            matches!(j.kind, JointKind::Revolute { limits: None, .. })
                && j.mimic.is_none()
                && is_leaf(d, j.child)
                && d.links[j.child].name.to_lowercase().contains("wheel")
        })
        .map(|(i, _)| i)
        .collect()
}

/// The tool link, and whether it was named like one: a link named like one (outside the
/// gripper's fingers), else the link the gripper hangs from, else the palm of a hand (the
/// deepest link three or more movable chains start from), else the far end of the longest
/// chain.
fn infer_tcp(
    d: &RobotDescription,
    gripper: Option<usize>,
    wheels: &[usize],
    in_gripper: &dyn Fn(usize) -> bool,
) -> (usize, bool) {
    let on_wheel = |link: usize| {
        wheels
            .iter()
            .any(|&w| d.chain_to(link).contains(&d.joints[w].child))
    };
    let candidates = (0..d.links.len()).filter(|&l| !in_gripper(l) && !on_wheel(l));
    let named = candidates.clone().filter_map(|l| {
        let name = d.links[l].name.to_lowercase();
        TCP_NAMES
            .iter()
            .position(|t| name.ends_with(t) || name.contains(&format!("{t}_")))
            .map(|rank| (rank, std::cmp::Reverse(d.chain_to(l).len()), l))
    });
    if let Some((_, _, l)) = named.min() {
        return (l, true);
    }
    if let Some(g) = gripper {
        return (d.joints[g].parent, false);
    }
    // A chain that moves: a joint from `link` with a movable joint in its subtree (a wheel's
    // is the base's, not a finger's).
    let moving_chains = |link: usize| {
        d.joints
            .iter()
            .enumerate()
            .filter(|(k, j)| j.parent == link && !wheels.contains(k))
            .filter(|(_, j)| {
                d.joints.iter().enumerate().any(|(k, below)| {
                    below.is_movable()
                        && !wheels.contains(&k)
                        && d.chain_to(below.child).contains(&j.child)
                })
            })
            .count()
    };
    let palm = candidates
        .clone()
        .filter(|&l| moving_chains(l) >= 3)
        .max_by_key(|&l| (d.chain_to(l).len(), std::cmp::Reverse(l)));
    if let Some(palm) = palm {
        return (palm, false);
    }
    let far_end = candidates
        .max_by_key(|&l| (d.chain_to(l).len(), std::cmp::Reverse(l)))
        .unwrap_or(0);
    (far_end, false)
}

/// The description with the tool point `offset` from link `tcp` as a link of its own (the
/// profile's tool point), and that link; `d` itself without an offset.
fn with_tool(
    d: &RobotDescription,
    tcp: usize,
    offset: Option<Pose>,
) -> (std::borrow::Cow<'_, RobotDescription>, usize) {
    match offset {
        Some(offset) => {
            let (tooled, tool) = d.with_tool_frame(tcp, offset);
            (std::borrow::Cow::Owned(tooled), tool)
        }
        None => (std::borrow::Cow::Borrowed(d), tcp),
    }
}

/// The arm joints' positions in a home posture (joint name → position; a joint not named
/// at zero).
fn home_posture(d: &RobotDescription, arm: &[usize], home: &BTreeMap<String, f32>) -> Vec<f32> {
    arm.iter()
        .map(|&j| home.get(&d.joints[j].name).copied().unwrap_or(0.0))
        .collect()
}

/// The arm joints' limits, in order (a joint without limits held at zero).
fn arm_bounds(d: &RobotDescription, arm: &[usize]) -> Vec<[f32; 2]> {
    arm.iter()
        .map(|&j| limits(&d.joints[j].kind).unwrap_or([0.0, 0.0]))
        .collect()
}

/// The movable, non-mimic joints from the root to `tcp`, in order.
fn arm_joints(d: &RobotDescription, tcp: usize) -> Vec<usize> {
    d.chain_to(tcp)
        .iter()
        .filter_map(|&l| l.checked_sub(1))
        .filter(|&j| d.joints[j].is_movable() && d.joints[j].mimic.is_none())
        .collect()
}

/// The tool's pose in the root frame with the arm joints at `q` (others at zero).
fn tool_pose(d: &RobotDescription, tcp: usize, arm: &[usize], q: &[f32]) -> Pose {
    d.link_pose_at(tcp, |j| {
        arm.iter().position(|&a| a == j).map_or(0.0, |k| q[k])
    })
}

/// A home posture for the arm joints, and how it was chosen: of the limits' mid-points and
/// random postures within the limits, those with the tool in front of the base and above it,
/// pointing down, away from the limits and moving evenly every way score best; of the best
/// few, the one with the most room to jog the tool in its worst direction (a "ready"
/// posture).
fn infer_home(d: &RobotDescription, tcp: usize, arm: &[usize]) -> (Vec<f32>, String) {
    let bounds = arm_bounds(d, arm);
    let reach: f32 = d
        .chain_to(tcp)
        .iter()
        .skip(1)
        .map(|&l| d.joints[l - 1].origin.translation.length())
        .sum::<f32>()
        .max(1e-3);
    let mid: Vec<f32> = bounds.iter().map(|[lo, hi]| 0.5 * (lo + hi)).collect();
    let score = |q: &[f32]| -> Option<f32> {
        let margin = q
            .iter()
            .zip(&bounds)
            .map(|(&v, [lo, hi])| (v - lo).min(hi - v) / (hi - lo).max(1e-6))
            .fold(f32::INFINITY, f32::min);
        let tool = tool_pose(d, tcp, arm, q);
        let p = tool.translation;
        let down = -(tool.rotation * Vector::Z).z;
        let (forward, height) = (p.x / reach, p.z / reach);
        if margin < 0.1
            || !(0.1..=0.45).contains(&forward)
            || !(0.15..=0.5).contains(&height)
            || down < 0.7
        {
            return None;
        }
        // Near a Panda's "ready" tool point (a fifth of the reach forward, a third up),
        // which leaves room to move every way.
        let offset = (forward - 0.22).powi(2) + (height - 0.3).powi(2);
        let near = (-offset / (2.0 * 0.06f32.powi(2))).exp();
        Some(isotropy(d, tcp, arm, q) * margin.min(0.25) * down * near)
    };
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let mut scored: Vec<(f32, Vec<f32>)> =
        score(&mid).map(|s| (s, mid.clone())).into_iter().collect();
    for _ in 0..HOME_CANDIDATES {
        let q: Vec<f32> = bounds
            .iter()
            .map(|&[lo, hi]| {
                if hi > lo {
                    rng.random_range(lo..hi)
                } else {
                    lo
                }
            })
            .collect();
        if let Some(s) = score(&q) {
            scored.push((s, q));
        }
    }
    // Of the best few, the one with the most room to jog the tool every way.
    scored.sort_by(|a, b| b.0.total_cmp(&a.0));
    scored.truncate(HOME_FINALISTS);
    let best = scored
        .into_iter()
        .map(|(s, q)| (room(d, tcp, arm, &bounds, &q), s, q))
        .max_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)))
        .map(|(_, s, q)| (s, q));
    match best {
        Some((_, q)) => (
            q.iter().map(|v| (v * 1000.0).round() / 1000.0).collect(),
            "the tool in front of the base, pointing down, away from joint limits and singularities".to_string(),
        ),
        None => (
            mid,
            "the joint limits' mid-points (no posture put the tool in front of the base pointing down)".to_string(),
        ),
    }
}

/// How far the tool can jog from `q` in its worst direction of ±x, ±y, ±z (up to
/// [`ROOM_M`]).
fn room(d: &RobotDescription, tcp: usize, arm: &[usize], bounds: &[[f32; 2]], q: &[f32]) -> f32 {
    [
        Vector::X,
        -Vector::X,
        Vector::Y,
        -Vector::Y,
        Vector::Z,
        -Vector::Z,
    ]
    .iter()
    .map(|&dir| jog(d, tcp, arm, bounds, q, dir, ROOM_M, Orientation::Held).0)
    .fold(f32::INFINITY, f32::min)
}

/// What a [`jog`] does with the tool's orientation.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Orientation {
    /// Holds it, as the teleop controller does.
    Held,
    /// Turns it towards pointing down about the vertical it has (its yaw kept), as the lift
    /// expert turns the tool down.
    TurnedDown,
}

/// How far (rad) a [`jog`] step turns the tool towards pointing down.
const TURN_PER_STEP: f32 = 0.1;

/// Jogs the tool from `q` along `dir` (a unit vector) by up to `distance` (m), its orientation
/// as `orientation` says: damped least-squares steps within the joint limits, stopped when
/// the motion leaves its line or the tool would go below the base. How far it went, and the
/// posture it ended in.
#[expect(
    clippy::too_many_arguments,
    reason = "the robot, its posture and the motion: grouping them would only name the call's arguments twice"
)]
fn jog(
    d: &RobotDescription,
    tcp: usize,
    arm: &[usize],
    bounds: &[[f32; 2]],
    q: &[f32],
    dir: Vector,
    distance: f32,
    orientation: Orientation,
) -> (f32, Vec<f32>) {
    const STEP: f32 = 0.015;
    let start = tool_pose(d, tcp, arm, q).translation;
    let mut qk = q.to_vec();
    let mut moved = 0.0f32;
    // Whole steps, the last one shorter (a distance a hair over a whole number of steps
    // takes no extra sliver of a step).
    let steps = (distance / STEP - 1e-3).ceil().max(0.0) as usize;
    for k in 1..=steps {
        let step = (distance - (k - 1) as f32 * STEP).min(STEP);
        let Some(next) = jog_step(d, tcp, arm, bounds, &qk, dir * step, orientation) else {
            break;
        };
        let p = tool_pose(d, tcp, arm, &next).translation;
        let along = (p - start).dot(dir);
        let off_line = ((p - start) - dir * along).length();
        if p.z < 0.02 || along <= moved || off_line > 0.2 * along {
            break;
        }
        moved = along;
        qk = next;
    }
    (moved, qk)
}

/// One least-squares step of [`jog`] from `q`: the tool moved by `linear` (m), its orientation
/// as `orientation` says, the joints kept within `bounds`. `None` where the solve fails.
fn jog_step(
    d: &RobotDescription,
    tcp: usize,
    arm: &[usize],
    bounds: &[[f32; 2]],
    q: &[f32],
    linear: Vector,
    orientation: Orientation,
) -> Option<Vec<f32>> {
    let j = pose_jacobian(d, tcp, arm, q);
    let turn = match orientation {
        Orientation::Held => Vector::ZERO,
        Orientation::TurnedDown => {
            let tool = tool_pose(d, tcp, arm, q).rotation;
            (crate::robot::pointing_down(crate::robot::yaw_of(tool)) * tool.inverse())
                .to_scaled_axis()
                .clamp_length_max(TURN_PER_STEP)
        }
    };
    let twist = nalgebra::Vector6::new(linear.x, linear.y, linear.z, turn.x, turn.y, turn.z);
    let dq = if arm.len() < 6 {
        // As the controller drives an arm this short: position first.
        let j = nalgebra::DMatrix::from_fn(6, arm.len(), |r, c| j[(r, c)]);
        crate::control::position_first(&j, &twist, &IkParams::default())?
    } else {
        let jjt = &j * j.transpose() + nalgebra::Matrix6::identity() * 1e-4;
        j.transpose() * jjt.try_inverse()? * twist
    };
    Some(
        q.iter()
            .enumerate()
            .map(|(k, v)| (v + dq[k]).clamp(bounds[k][0], bounds[k][1]))
            .collect(),
    )
}

/// Heights (m above the table) the lift's tool works at: the grasp, and the hover above it.
const LIFT_HEIGHTS: [f32; 2] = [CUBE_HALF + 0.01, CUBE_HALF + 0.11];
/// Room (m) kept between the cube's start region and the edge of the reach.
const REACH_MARGIN: f32 = 0.03;

/// The lift's cube region for a robot whose reach does not cover the built-in one: the tool
/// is lowered from home `q` to the grasp and the hover heights and jogged towards and away
/// from the base there (pointing down, as the expert works); the region is centred in the
/// radial reach both heights share, as deep as it allows up to the built-in's 15 cm, up to
/// twice as wide, every corner inside the reach. `None` when the built-in region is in
/// reach.
fn lift_layout(d: &RobotDescription, tcp: usize, arm: &[usize], q: &[f32]) -> Option<Layout> {
    let bounds = arm_bounds(d, arm);
    let home = tool_pose(d, tcp, arm, q).translation;
    let heading = Vector::new(home.x, home.y, 0.0).normalize_or(Vector::X);
    let radius = |q: &[f32]| tool_pose(d, tcp, arm, q).translation.dot(heading);
    let (mut lo, mut hi) = (0.0f32, f32::INFINITY);
    for z in LIFT_HEIGHTS {
        let dz = z - home.z;
        let (went, at) = jog(
            d,
            tcp,
            arm,
            &bounds,
            q,
            Vector::Z * dz.signum(),
            dz.abs(),
            Orientation::Held,
        );
        let r = radius(&at);
        if went < dz.abs() - 0.015 {
            // The tool cannot get down to the table in front of the base at all.
            (lo, hi) = (r, r);
            break;
        }
        let out = jog(d, tcp, arm, &bounds, &at, heading, 1.5, Orientation::Held).0;
        let back = jog(d, tcp, arm, &bounds, &at, -heading, r, Orientation::Held).0;
        lo = lo.max(r - back);
        hi = hi.min(r + out);
    }
    let builtin = Layout::BUILTIN;
    let far_corner = builtin.cube_x[1].hypot(builtin.cube_y[1]);
    if lo <= builtin.cube_x[0] - REACH_MARGIN && hi >= far_corner + REACH_MARGIN {
        return None;
    }
    // A box about the middle of the reach along the heading, deep along the axis nearer the
    // heading (up to the built-in's 15 cm) and up to twice as wide across it, shrunk until
    // every corner is inside the reach.
    let centre = heading * (0.5 * (lo + hi));
    let radial_is_x = heading.x.abs() >= heading.y.abs();
    let mut deep =
        ((hi - lo) / 2.0 - REACH_MARGIN).clamp(0.0, (builtin.cube_x[1] - builtin.cube_x[0]) / 2.0);
    let mut wide = (2.0 * deep).min(builtin.cube_y[1]);
    let inside = |deep: f32, wide: f32| {
        let (hx, hy) = if radial_is_x {
            (deep, wide)
        } else {
            (wide, deep)
        };
        [(-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0)]
            .iter()
            .map(|&(sx, sy)| (centre.x + sx * hx).hypot(centre.y + sy * hy))
            .all(|r| (lo + REACH_MARGIN / 2.0..=hi - REACH_MARGIN / 2.0).contains(&r))
    };
    while (deep > 0.0 || wide > 0.0) && !inside(deep, wide) {
        wide = (wide - 0.005).max(0.0);
        if wide == 0.0 {
            deep = (deep - 0.005).max(0.0);
        }
    }
    let (hx, hy) = if radial_is_x {
        (deep, wide)
    } else {
        (wide, deep)
    };
    let round = |v: f32| (v * 1000.0).round() / 1000.0;
    Some(Layout {
        cube_x: [round(centre.x - hx), round(centre.x + hx)],
        cube_y: [round(centre.y - hy), round(centre.y + hy)],
        reach: Some([round(lo), round(hi.max(lo))]),
    })
}

/// What the kinematics of `d` under `profile` say about why the lift refused it (its
/// measured reach across the table shorter than the cube): how high its tool gets pointing
/// down from its home posture, against the heights the lift works at, and what may help.
/// `None` for a robot without arm joints or a tool link.
pub(crate) fn lift_kinematics(d: &RobotDescription, profile: &RobotProfile) -> Option<String> {
    let tcp = d.link_index(&profile.tcp_link)?;
    let (tooled, tool) = with_tool(d, tcp, profile.tool_offset.as_ref().map(ToolOffset::pose));
    let arm = arm_joints(&tooled, tool);
    if arm.is_empty() {
        return None;
    }
    let q = home_posture(&tooled, &arm, &profile.home);
    let hover = LIFT_HEIGHTS[1];
    Some(match highest_pointing_down(&tooled, tool, &arm, &q) {
        None => format!(
            "turned to point down from its home posture, the tool does not get down to the cube's height ({:.3} m above the table): a [home] in its profile from which it can point down there may do",
            LIFT_HEIGHTS[0]
        ),
        Some((highest, stop)) if highest < hover => format!(
            "raised pointing down from the cube's height from this home posture, the tool {} {highest:.3} m above the table, below the {hover:.3} m the lift hovers at",
            match stop {
                RiseStop::Tilted =>
                    format!("tilts more than {POINTING_DOWN_TILT} rad from pointing down above"),
                RiseStop::CannotRise => "rises no higher than".to_string(),
            }
        ),
        Some((highest, _)) => format!(
            "raised pointing down from the cube's height, the tool gets {highest:.3} m above the table, but not across {:.0} mm of it: a [home] in its profile nearer the table's middle may do",
            2000.0 * CUBE_HALF
        ),
    })
}

/// How far (rad) from pointing down the tool may tilt and still count as pointing down: what
/// the lift expert accepts at its hover point once it has tried for a second.
const POINTING_DOWN_TILT: f32 = crate::expert::lift::ALIGNED_TILT;

/// What ended a [`highest_pointing_down`] rise.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum RiseStop {
    /// The tool tilted more than [`POINTING_DOWN_TILT`] from pointing down.
    Tilted,
    /// The tool could not rise further (the reach, a joint limit or a failed solve).
    CannotRise,
}

/// How high above the table (m) the tool gets pointing down in front of the base, and what
/// stopped it: lowered from home `q` to the grasp height turning down, then raised as far as
/// it stays within [`POINTING_DOWN_TILT`] of pointing down. `None` when it does not get
/// down to the grasp height pointing down. This tells a user why an arm that reaches the
/// table cannot do the lift (an SO-100's tool tilts away 9.6 cm up, below the hover).
fn highest_pointing_down(
    d: &RobotDescription,
    tcp: usize,
    arm: &[usize],
    q: &[f32],
) -> Option<(f32, RiseStop)> {
    /// Rises of [`RISE_STEP`] tried at most (2 m).
    const RISES: usize = 400;
    /// How far (m) each rise goes.
    const RISE_STEP: f32 = 0.005;
    let bounds = arm_bounds(d, arm);
    let tilt =
        |q: &[f32]| (tool_pose(d, tcp, arm, q).rotation * Vector::Z).angle_between(-Vector::Z);
    let dz = LIFT_HEIGHTS[0] - tool_pose(d, tcp, arm, q).translation.z;
    let (_, mut at) = jog(
        d,
        tcp,
        arm,
        &bounds,
        q,
        Vector::Z * dz.signum(),
        dz.abs(),
        Orientation::TurnedDown,
    );
    // Turning down can take a few steps more than the descent.
    for _ in 0..20 {
        match jog_step(
            d,
            tcp,
            arm,
            &bounds,
            &at,
            Vector::ZERO,
            Orientation::TurnedDown,
        ) {
            Some(next) => at = next,
            None => break,
        }
    }
    let at_grasp = tool_pose(d, tcp, arm, &at).translation.z < LIFT_HEIGHTS[0] + 0.015;
    if !at_grasp || tilt(&at) > POINTING_DOWN_TILT {
        return None;
    }
    let mut highest = tool_pose(d, tcp, arm, &at).translation.z;
    for _ in 0..RISES {
        let (went, next) = jog(
            d,
            tcp,
            arm,
            &bounds,
            &at,
            Vector::Z,
            RISE_STEP,
            Orientation::TurnedDown,
        );
        if went < 1e-4 {
            return Some((highest, RiseStop::CannotRise));
        }
        if tilt(&next) > POINTING_DOWN_TILT {
            return Some((highest, RiseStop::Tilted));
        }
        highest = tool_pose(d, tcp, arm, &next).translation.z;
        at = next;
    }
    Some((highest, RiseStop::CannotRise))
}

/// The tool pose's Jacobian at `q` by finite differences: rows 0-2 its position, rows 3-5
/// its rotation (as a world-frame rotation vector).
fn pose_jacobian(
    d: &RobotDescription,
    tcp: usize,
    arm: &[usize],
    q: &[f32],
) -> nalgebra::OMatrix<f32, nalgebra::U6, nalgebra::Dyn> {
    const H: f32 = 1e-3;
    let pose0 = tool_pose(d, tcp, arm, q);
    let mut j = nalgebra::OMatrix::<f32, nalgebra::U6, nalgebra::Dyn>::zeros(q.len());
    for k in 0..q.len() {
        let mut qk = q.to_vec();
        qk[k] += H;
        let pose = tool_pose(d, tcp, arm, &qk);
        let c = (pose.translation - pose0.translation) / H;
        let w = (pose.rotation * pose0.rotation.inverse()).to_scaled_axis() / H;
        j.set_column(k, &nalgebra::Vector6::new(c.x, c.y, c.z, w.x, w.y, w.z));
    }
    j
}

/// How evenly the tool can move in every direction: the ratio of the smallest to the largest
/// singular value of the tool position's Jacobian (finite differences); 0 at a singularity.
fn isotropy(d: &RobotDescription, tcp: usize, arm: &[usize], q: &[f32]) -> f32 {
    isotropy_of(
        &pose_jacobian(d, tcp, arm, q)
            .fixed_rows::<3>(0)
            .into_owned(),
    )
}

/// The smallest over the largest singular value of a tool position's Jacobian (rows x, y, z;
/// a column per joint): 1 when the tool moves as easily every way, 0 at a singularity.
pub(crate) fn isotropy_of(linear: &nalgebra::Matrix3xX<f32>) -> f32 {
    let eigen = (linear * linear.transpose()).symmetric_eigenvalues();
    let (lo, hi) = (eigen.min().max(0.0), eigen.max());
    if hi > 0.0 { (lo / hi).sqrt() } else { 0.0 }
}

/// The home posture from an SRDF's group states (`ready` or `home` first, else the first),
/// errors naming the file and line.
fn srdf_home(
    path: &Path,
    d: &RobotDescription,
) -> Result<(String, BTreeMap<String, f32>), ProfileError> {
    let bad = |problem: String| ProfileError::BadFile {
        file: path.to_path_buf(),
        problem,
    };
    let text = crate::files::read_text(path, crate::files::MAX_DESCRIPTION_BYTES)
        .map_err(|e| bad(format!("cannot read: {e}")))?;
    let doc = roxmltree::Document::parse(&text).map_err(|e| {
        bad(format!(
            "line {}, column {}: not well-formed XML: {e}",
            e.pos().row,
            e.pos().col
        ))
    })?;
    let states: Vec<roxmltree::Node> = doc
        .descendants()
        .filter(|n| n.has_tag_name("group_state"))
        .collect();
    let chosen = states
        .iter()
        .find(|n| matches!(n.attribute("name"), Some("ready" | "home")))
        .or(states.first())
        .ok_or_else(|| bad("no <group_state> to take a home posture from".into()))?;
    let mut home = BTreeMap::new();
    for joint in chosen.children().filter(|n| n.has_tag_name("joint")) {
        let line = doc.text_pos_at(joint.range().start).row;
        let (Some(name), Some(value)) = (joint.attribute("name"), joint.attribute("value")) else {
            return Err(bad(format!("line {line}: a <joint> without name or value")));
        };
        let value: f32 = value
            .parse()
            .ok()
            .filter(|v: &f32| v.is_finite())
            .ok_or_else(|| {
                bad(format!(
                    "line {line}: joint `{name}` value `{value}` is not a number"
                ))
            })?;
        if d.joint_index(name).is_some() {
            home.insert(name.to_string(), value);
        }
    }
    Ok((chosen.attribute("name").unwrap_or("").to_string(), home))
}

/// Links whose mass properties rapier may not simulate stably: a moving link lighter than
/// 10 g, or an inertia tensor that is not positive definite or breaks the triangle
/// inequality of its principal moments.
pub fn inertia_warnings(d: &RobotDescription) -> Vec<String> {
    let mut warnings = Vec::new();
    for joint in d.joints.iter().filter(|j| j.is_movable()) {
        let link = &d.links[joint.child];
        let Some(inertial) = &link.inertial else {
            warnings.push(format!(
                "link `{}` moves but has no mass: it is simulated with a placeholder 10 g",
                link.name
            ));
            continue;
        };
        if inertial.mass < 0.01 {
            warnings.push(format!(
                "link `{}` weighs {} kg: links this light make the solver stiff",
                link.name, inertial.mass
            ));
        }
        let m = crate::Mat3::from_cols_array_2d(&inertial.inertia);
        let minors = [
            m.x_axis.x,
            m.x_axis.x * m.y_axis.y - m.x_axis.y * m.y_axis.x,
            m.determinant(),
        ];
        let [a, b, c] = [m.x_axis.x, m.y_axis.y, m.z_axis.z];
        if minors.iter().any(|&v| v <= 0.0) {
            warnings.push(format!(
                "link `{}`: its inertia tensor is not positive definite",
                link.name
            ));
        } else if a + b < c * 0.999 || a + c < b * 0.999 || b + c < a * 0.999 {
            warnings.push(format!(
                "link `{}`: its principal inertias break the triangle inequality (no real body has them)",
                link.name
            ));
        }
    }
    warnings
}
