//! Robot descriptions read from URDF files.
//!
//! A [`RobotDescription`] is the validated, physics-engine-independent form of a URDF: links
//! with their inertia and geometry (meshes already loaded), joints with their kinematics, and
//! the links sorted so that every parent comes before its children. Everything that can be
//! wrong with an outside file is checked here, and every problem is an [`UrdfError`] that
//! names the file and the element; nothing is skipped silently.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use rapier3d::math::{Pose, Rotation, Vector};

use crate::mesh::{self, TriangleMesh};

/// Everything that can be wrong with a URDF file, each naming the file and the element.
#[derive(Debug, thiserror::Error)]
pub enum UrdfError {
    /// The file could not be read at all.
    #[error("{file}: cannot read: {cause}")]
    Read {
        /// The file that could not be read.
        file: PathBuf,
        /// Why reading it failed (in the message, not chained again as the source).
        cause: std::io::Error,
    },
    /// The XML is broken or does not follow the URDF schema.
    #[error("{file}: not a valid URDF: {message}")]
    Parse {
        /// The URDF file.
        file: PathBuf,
        /// What is wrong with it.
        message: String,
    },
    /// The XML itself is broken: where, and what.
    #[error("{file}: line {line}, column {column}: not well-formed XML: {message}")]
    Xml {
        /// The URDF file.
        file: PathBuf,
        /// 1-based line of the error.
        line: u32,
        /// 1-based column of the error.
        column: u32,
        /// What the XML parser found wrong.
        message: String,
    },
    /// The file still holds xacro that only xacro can expand.
    #[error("{file}: line {line}: this is a xacro file: run xacro first ({detail})")]
    Xacro {
        /// The URDF file.
        file: PathBuf,
        /// 1-based line of the first piece of xacro.
        line: usize,
        /// What was found there.
        detail: String,
    },
    /// A joint type that this simulator cannot build inside a kinematic tree.
    #[error(
        "{file}: joint `{joint}` has type `{kind}`, which is not supported (use revolute, continuous, prismatic or fixed)"
    )]
    UnsupportedJoint {
        /// The URDF file.
        file: PathBuf,
        /// The joint's name.
        joint: String,
        /// The joint's URDF type (`floating`, `planar` or `spherical`).
        kind: String,
    },
    /// A joint names a parent or child link that does not exist.
    #[error("{file}: joint `{joint}` refers to link `{link}`, which is not defined")]
    UnknownLink {
        /// The URDF file.
        file: PathBuf,
        /// The joint that names the link.
        joint: String,
        /// The link name that is not defined.
        link: String,
    },
    /// Two links or two joints share a name.
    #[error("{file}: {element} `{name}` is defined twice")]
    DuplicateName {
        /// The URDF file.
        file: PathBuf,
        /// What is defined twice (`link` or `joint`).
        element: &'static str,
        /// The shared name.
        name: String,
    },
    /// The joints do not form a tree (a link with two parents, or a cycle).
    #[error("{file}: kinematic loop: {detail}")]
    Loop {
        /// The URDF file.
        file: PathBuf,
        /// Which links are at fault, and how.
        detail: String,
    },
    /// A mimic joint refers to a joint that does not exist or is not movable.
    #[error("{file}: joint `{joint}` mimics `{target}`, which is not a movable joint")]
    BadMimic {
        /// The URDF file.
        file: PathBuf,
        /// The mimic joint.
        joint: String,
        /// The joint it names to mimic.
        target: String,
    },
    /// A number that must be finite and positive (or an axis that must be non-zero) is not.
    #[error("{file}: {element}: {problem}")]
    InvalidValue {
        /// The URDF file.
        file: PathBuf,
        /// The element holding the value, such as a joint's `<mimic>`.
        element: String,
        /// What is wrong with the value.
        problem: String,
    },
    /// A mesh file referenced by a link is missing.
    #[error(
        "{file}: link `{link}` uses mesh `{uri}`, which was not found (looked for {looked_for})"
    )]
    MeshNotFound {
        /// The URDF file.
        file: PathBuf,
        /// The link that uses the mesh.
        link: String,
        /// The mesh URI as the URDF writes it.
        uri: String,
        /// The paths tried, comma-separated (or why there were none).
        looked_for: String,
    },
    /// A mesh file exists but could not be loaded.
    #[error("{file}: link `{link}`: mesh {mesh}: {message}")]
    MeshLoad {
        /// The URDF file.
        file: PathBuf,
        /// The link that uses the mesh.
        link: String,
        /// The mesh file.
        mesh: PathBuf,
        /// Why loading it failed.
        message: String,
    },
}

/// A validated robot: links in parent-before-child order and the joints between them.
#[derive(Clone, Debug)]
pub struct RobotDescription {
    /// The robot's name from the `<robot>` element.
    pub name: String,
    /// Where the description came from (shown in errors and recorded in episodes).
    pub source: PathBuf,
    /// The URDF text as read, for `/robot_description` in episode files.
    pub urdf_text: String,
    /// Links; index 0 is the root, and every link's parent joint comes before it.
    pub links: Vec<LinkDescription>,
    /// Joints; `joints[i]` has `child == i + 1` (one parent joint per non-root link).
    pub joints: Vec<JointDescription>,
}

/// One rigid link of a robot.
#[derive(Clone, Debug)]
pub struct LinkDescription {
    /// The link's name from the URDF.
    pub name: String,
    /// Mass properties; `None` when the URDF gives no (or a zero) mass.
    pub inertial: Option<Inertial>,
    /// Shapes to draw.
    pub visuals: Vec<GeometryInstance>,
    /// Shapes that collide.
    pub collisions: Vec<GeometryInstance>,
}

impl LinkDescription {
    /// Whether the link is drawn but has no collision shapes (a gripper's jaws left out of a
    /// URDF's collisions: see [`RobotDescription::collide_as_drawn`]).
    pub fn drawn_only(&self) -> bool {
        self.collisions.is_empty() && !self.visuals.is_empty()
    }
}

/// Mass, centre of mass and inertia tensor of a link, in the link frame.
#[derive(Clone, Copy, Debug)]
pub struct Inertial {
    /// Frame of the centre of mass (the inertia tensor is expressed in it).
    pub origin: Pose,
    /// Mass in kilograms.
    pub mass: f32,
    /// Inertia tensor rows, kg·m², about the centre of mass in `origin`'s axes.
    pub inertia: [[f32; 3]; 3],
}

/// A shape placed in a link's frame, with the colour to draw it in.
#[derive(Clone, Debug)]
pub struct GeometryInstance {
    /// Frame of the shape in the link frame.
    pub origin: Pose,
    /// The shape, in `origin`'s frame.
    pub shape: Shape,
    /// RGBA in 0..1 (visuals only; collisions carry a neutral grey).
    pub rgba: [f32; 4],
}

/// The largest collision or visual shape dimension accepted (m): the physics' contact code
/// fails on absurd sizes (a cylinder 10²⁰ m long), and no robot part is a kilometre long.
const MAX_SHAPE_M: f64 = 1000.0;

/// The deepest element nesting a URDF may have (a real one is about five deep).
const MAX_XML_DEPTH: usize = 256;

/// Links a description may have: a humanoid with hands has about a hundred; a chain of
/// 10,000 took 88 s to build.
const MAX_LINKS: usize = 1000;

/// Where the first element nested more than `max` deep starts in XML `text` (byte offset), if
/// one is: a scan of the tags alone (comments, processing instructions, CDATA and declarations
/// skipped), without building anything, so it cannot itself run out of stack.
fn too_deep(text: &str, max: usize) -> Option<usize> {
    let bytes = text.as_bytes();
    let (mut at, mut depth) = (0usize, 0usize);
    while let Some(offset) = text[at..].find('<') {
        let start = at + offset;
        let rest = &text[start..];
        let skip_to = |end: &str| rest.find(end).map(|i| start + i + end.len());
        let next = if rest.starts_with("<!--") {
            skip_to("-->")
        } else if rest.starts_with("<![CDATA[") {
            skip_to("]]>")
        } else if rest.starts_with("<?") || rest.starts_with("<!") {
            skip_to(">")
        } else if rest.starts_with("</") {
            depth = depth.saturating_sub(1);
            skip_to(">")
        } else {
            let end = skip_to(">")?;
            if bytes.get(end.wrapping_sub(2)) != Some(&b'/') {
                depth += 1;
                if depth > max {
                    return Some(start);
                }
            }
            Some(end)
        };
        at = next?;
    }
    None
}

/// Geometry in the link frame. Cylinders and capsules are along their local z axis, as in URDF.
#[derive(Clone, Debug)]
pub enum Shape {
    /// A box centred on the origin.
    Box {
        /// Half the size along each axis (m).
        half_extents: Vector,
    },
    /// A cylinder along z, centred on the origin.
    Cylinder {
        /// Radius (m).
        radius: f32,
        /// Length along z (m).
        length: f32,
    },
    /// A capsule along z, centred on the origin: a cylinder with hemispherical ends.
    Capsule {
        /// Radius of the cylinder and its end caps (m).
        radius: f32,
        /// Distance between the centres of the end caps (m).
        length: f32,
    },
    /// A sphere centred on the origin.
    Sphere {
        /// Radius (m).
        radius: f32,
    },
    /// A triangle mesh, already loaded and scaled.
    Mesh {
        /// The file the mesh was loaded from.
        path: PathBuf,
        /// The loaded, scaled triangles.
        mesh: Arc<TriangleMesh>,
    },
}

/// How a joint moves.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum JointKind {
    /// Rotation about `axis`; `limits` in radians (`None` for continuous joints).
    Revolute {
        /// Unit rotation axis in the joint frame.
        axis: Vector,
        /// Lower and upper limits (rad); `None` for continuous joints.
        limits: Option<[f32; 2]>,
    },
    /// Translation along `axis`; limits in metres.
    Prismatic {
        /// Unit translation axis in the joint frame.
        axis: Vector,
        /// Lower and upper limits (m).
        limits: [f32; 2],
    },
    /// No relative motion.
    Fixed,
}

/// A joint between a parent and a child link.
#[derive(Clone, Debug)]
pub struct JointDescription {
    /// The joint's name from the URDF.
    pub name: String,
    /// How the joint moves: its axis and limits.
    pub kind: JointKind,
    /// Index of the parent link in [`RobotDescription::links`].
    pub parent: usize,
    /// Index of the child link in [`RobotDescription::links`].
    pub child: usize,
    /// Child frame in the parent frame at zero joint position.
    pub origin: Pose,
    /// Maximum effort (N·m or N); infinite when the URDF gives none.
    pub effort: f32,
    /// Maximum speed (rad/s or m/s); infinite when the URDF gives none.
    pub velocity: f32,
    /// Viscous damping from `<dynamics>`.
    pub damping: f32,
    /// `Some((joint index, multiplier, offset))` if this joint mimics another.
    pub mimic: Option<(usize, f32, f32)>,
}

impl JointDescription {
    /// Whether the joint has a degree of freedom.
    pub fn is_movable(&self) -> bool {
        !matches!(self.kind, JointKind::Fixed)
    }
}

impl RobotDescription {
    /// Reads and validates a URDF file; meshes are resolved relative to it (see [`resolve_uri`]).
    pub fn from_file(path: &Path) -> Result<Self, UrdfError> {
        let text = crate::files::read_text(path, crate::files::MAX_DESCRIPTION_BYTES).map_err(
            |cause| UrdfError::Read {
                file: path.to_path_buf(),
                cause,
            },
        )?;
        Self::from_str_at(&text, path)
    }

    /// Parses URDF text as if it had been read from `path` (used for mesh resolution and errors).
    pub fn from_str_at(text: &str, path: &Path) -> Result<Self, UrdfError> {
        let file = path.to_path_buf();
        let text = &crate::xacro::expand(text, path)?;
        // The XML and URDF parsers recurse into every element: nesting far deeper than any
        // robot's (a URDF is about five deep) would overflow their stacks.
        if let Some(at) = too_deep(text, MAX_XML_DEPTH) {
            return Err(UrdfError::Xml {
                file,
                line: u32::try_from(crate::xacro::line_of(text, at)).unwrap_or(u32::MAX),
                column: u32::try_from(at - text[..at].rfind('\n').map_or(0, |n| n + 1) + 1)
                    .unwrap_or(u32::MAX),
                message: format!("elements nested more than {MAX_XML_DEPTH} deep"),
            });
        }
        if let Err(e) = roxmltree::Document::parse(text) {
            let at = e.pos();
            return Err(UrdfError::Xml {
                file,
                line: at.row,
                column: at.col,
                message: e.to_string(),
            });
        }
        // Third-party parsing of an outside file: a panic in it is the file's fault.
        let robot = std::panic::catch_unwind(|| urdf_rs::read_from_string(text))
            .map_err(|_| UrdfError::Parse {
                file: file.clone(),
                message: "the URDF reader failed on it (it is malformed)".into(),
            })?
            .map_err(|e| UrdfError::Parse {
                file: file.clone(),
                message: e.to_string(),
            })?;
        if robot.links.len() > MAX_LINKS {
            return Err(UrdfError::Parse {
                file,
                message: format!(
                    "{} links, more than a robot this simulator builds ({MAX_LINKS} at most)",
                    robot.links.len()
                ),
            });
        }
        Builder {
            file,
            dir: path.parent().unwrap_or(Path::new(".")).to_path_buf(),
        }
        .build(robot, text)
    }

    /// Index of the link called `name`.
    pub fn link_index(&self, name: &str) -> Option<usize> {
        self.links.iter().position(|l| l.name == name)
    }

    /// Index of the joint called `name`.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// The parent joint of link `link` (none for the root).
    pub fn parent_joint(&self, link: usize) -> Option<&JointDescription> {
        link.checked_sub(1).map(|i| &self.joints[i])
    }

    /// The pose of link `link` in the root's frame with each joint `j` at `value(j)`
    /// (forward kinematics on the description alone, no physics: home postures, gripper
    /// linkages).
    pub fn link_pose_at(&self, link: usize, value: impl Fn(usize) -> f32) -> Pose {
        let mut pose = Pose::IDENTITY;
        for child in self.chain_to(link).into_iter().skip(1) {
            let j = child - 1;
            let joint = &self.joints[j];
            let motion = match joint.kind {
                JointKind::Revolute { axis, .. } => {
                    Pose::from_rotation(Rotation::from_axis_angle(axis, value(j)))
                }
                JointKind::Prismatic { axis, .. } => Pose::from_translation(axis * value(j)),
                JointKind::Fixed => Pose::IDENTITY,
            };
            pose = pose * joint.origin * motion;
        }
        pose
    }

    /// The description with a massless link fixed to `link` at `offset`, and its index: the
    /// tool centre point a profile's `tool_offset` puts where the URDF has no link (named
    /// `tandem_tool`, or with a number after it if the URDF has a link of that name).
    pub fn with_tool_frame(&self, link: usize, offset: Pose) -> (Self, usize) {
        let mut d = self.clone();
        let name = std::iter::once("tandem_tool".to_string())
            .chain((2..).map(|k| format!("tandem_tool_{k}")))
            .find(|n| d.link_index(n).is_none())
            .unwrap_or_default();
        d.links.push(LinkDescription {
            name: name.clone(),
            inertial: None,
            visuals: Vec::new(),
            collisions: Vec::new(),
        });
        let child = d.links.len() - 1;
        d.joints.push(JointDescription {
            name: format!("{name}_joint"),
            kind: JointKind::Fixed,
            parent: link,
            child,
            origin: offset,
            effort: f32::INFINITY,
            velocity: f32::INFINITY,
            damping: 0.0,
            mimic: None,
        });
        (d, child)
    }

    /// Gives each of `links` that has no collision shape its visual ones to collide with (a
    /// gripper's jaws drawn but left out of the URDF's collisions cannot hold anything), and
    /// names the links it changed.
    pub fn collide_as_drawn(&mut self, links: &[usize]) -> Vec<String> {
        let mut changed = Vec::new();
        for &l in links {
            let link = &mut self.links[l];
            if link.drawn_only() {
                link.collisions = link.visuals.clone();
                changed.push(link.name.clone());
            }
        }
        changed
    }

    /// Link indices from the root to `link`, inclusive.
    pub fn chain_to(&self, link: usize) -> Vec<usize> {
        let mut chain = vec![link];
        let mut current = link;
        while let Some(joint) = self.parent_joint(current) {
            current = joint.parent;
            chain.push(current);
        }
        chain.reverse();
        chain
    }
}

struct Builder {
    file: PathBuf,
    dir: PathBuf,
}

impl Builder {
    #[expect(
        clippy::too_many_lines,
        reason = "the URDF's checks in the order the format defines them (links, joints, tree, limits); each is a few lines, and the error for each names its element"
    )]
    fn build(&self, robot: urdf_rs::Robot, text: &str) -> Result<RobotDescription, UrdfError> {
        let file = &self.file;
        let mut by_name: HashMap<&str, usize> = HashMap::new();
        for (i, link) in robot.links.iter().enumerate() {
            if by_name.insert(&link.name, i).is_some() {
                return Err(UrdfError::DuplicateName {
                    file: file.clone(),
                    element: "link",
                    name: link.name.clone(),
                });
            }
        }
        if robot.links.is_empty() {
            return Err(UrdfError::Parse {
                file: file.clone(),
                message: "no <link> elements".into(),
            });
        }

        // Parent joint of each URDF link, checking names and the tree property.
        let mut parent_joint: Vec<Option<usize>> = vec![None; robot.links.len()];
        let mut joint_names: HashMap<&str, usize> = HashMap::new();
        for (j, joint) in robot.joints.iter().enumerate() {
            if joint_names.insert(&joint.name, j).is_some() {
                return Err(UrdfError::DuplicateName {
                    file: file.clone(),
                    element: "joint",
                    name: joint.name.clone(),
                });
            }
            let lookup = |link: &str| {
                by_name
                    .get(link)
                    .copied()
                    .ok_or_else(|| UrdfError::UnknownLink {
                        file: file.clone(),
                        joint: joint.name.clone(),
                        link: link.to_string(),
                    })
            };
            let _ = lookup(&joint.parent.link)?;
            let child = lookup(&joint.child.link)?;
            if let Some(other) = parent_joint[child] {
                return Err(UrdfError::Loop {
                    file: file.clone(),
                    detail: format!(
                        "link `{}` is the child of both `{}` and `{}`",
                        joint.child.link, robot.joints[other].name, joint.name
                    ),
                });
            }
            parent_joint[child] = Some(j);
        }
        let roots: Vec<usize> = (0..robot.links.len())
            .filter(|&i| parent_joint[i].is_none())
            .collect();
        let root = match roots.as_slice() {
            [root] => *root,
            [] => {
                return Err(UrdfError::Loop {
                    file: file.clone(),
                    detail: "every link has a parent, so the joints form a cycle".into(),
                });
            }
            many => {
                return Err(UrdfError::Loop {
                    file: file.clone(),
                    detail: format!(
                        "the links do not form one tree: {} links have no parent ({})",
                        many.len(),
                        many.iter()
                            .map(|&i| robot.links[i].name.as_str())
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                });
            }
        };

        // Breadth-first order from the root; anything not reached sits on a cycle.
        let mut order = vec![root];
        let mut new_index = vec![usize::MAX; robot.links.len()];
        new_index[root] = 0;
        let mut head = 0;
        while head < order.len() {
            let parent_name = robot.links[order[head]].name.as_str();
            for joint in robot.joints.iter().filter(|j| j.parent.link == parent_name) {
                let child = by_name[joint.child.link.as_str()];
                if new_index[child] == usize::MAX {
                    new_index[child] = order.len();
                    order.push(child);
                }
            }
            head += 1;
        }
        if order.len() != robot.links.len() {
            let stuck: Vec<&str> = (0..robot.links.len())
                .filter(|&i| new_index[i] == usize::MAX)
                .map(|i| robot.links[i].name.as_str())
                .collect();
            return Err(UrdfError::Loop {
                file: file.clone(),
                detail: format!(
                    "links {} form a cycle unreachable from root `{}`",
                    stuck.join(", "),
                    robot.links[root].name
                ),
            });
        }

        let materials: HashMap<&str, [f32; 4]> = robot
            .materials
            .iter()
            .filter_map(|m| m.color.as_ref().map(|c| (m.name.as_str(), rgba(c.rgba.0))))
            .collect();

        let mut links = Vec::with_capacity(order.len());
        for &old in &order {
            links.push(self.link(&robot.links[old], &materials)?);
        }

        let mut joints = Vec::with_capacity(order.len() - 1);
        let mut joint_index_of_urdf = vec![usize::MAX; robot.joints.len()];
        for (new_child, &old) in order.iter().enumerate().skip(1) {
            let Some(j) = parent_joint[old] else { continue };
            joint_index_of_urdf[j] = joints.len();
            let joint = &robot.joints[j];
            joints.push(self.joint(
                joint,
                new_index[by_name[joint.parent.link.as_str()]],
                new_child,
            )?);
        }
        for (j, joint) in robot.joints.iter().enumerate() {
            let Some(mimic) = &joint.mimic else { continue };
            let target = joint_names
                .get(mimic.joint.as_str())
                .map(|&t| joint_index_of_urdf[t])
                .filter(|&t| joints[t].is_movable() && joint_index_of_urdf[j] != t);
            let Some(target) = target else {
                return Err(UrdfError::BadMimic {
                    file: file.clone(),
                    joint: joint.name.clone(),
                    target: mimic.joint.clone(),
                });
            };
            let multiplier = mimic.multiplier.unwrap_or(1.0) as f32;
            let offset = mimic.offset.unwrap_or(0.0) as f32;
            if !multiplier.is_finite() || !offset.is_finite() {
                return Err(UrdfError::InvalidValue {
                    file: file.clone(),
                    element: format!("joint `{}` <mimic>", joint.name),
                    problem: format!("multiplier {multiplier} and offset {offset} must be finite"),
                });
            }
            joints[joint_index_of_urdf[j]].mimic = Some((target, multiplier, offset));
        }

        Ok(RobotDescription {
            name: robot.name,
            source: file.clone(),
            urdf_text: text.to_string(),
            links,
            joints,
        })
    }

    fn link(
        &self,
        link: &urdf_rs::Link,
        materials: &HashMap<&str, [f32; 4]>,
    ) -> Result<LinkDescription, UrdfError> {
        // Zero (or none) is "no mass given"; anything else must be a real mass (NaN became the
        // placeholder mass before).
        let inertial = if link.inertial.mass.value != 0.0 {
            let i = &link.inertial.inertia;
            let inertial = Inertial {
                origin: self.pose(&link.inertial.origin, || {
                    format!("link `{}` <inertial>", link.name)
                })?,
                mass: link.inertial.mass.value as f32,
                inertia: [
                    [i.ixx as f32, i.ixy as f32, i.ixz as f32],
                    [i.ixy as f32, i.iyy as f32, i.iyz as f32],
                    [i.ixz as f32, i.iyz as f32, i.izz as f32],
                ],
            };
            if !(inertial.mass.is_finite() && inertial.mass > 0.0)
                || inertial.inertia.iter().flatten().any(|v| !v.is_finite())
            {
                return Err(self.invalid(
                    format!("link `{}` <inertial>", link.name),
                    &format!(
                        "mass {} must be positive and finite, and the inertia finite",
                        link.inertial.mass.value
                    ),
                ));
            }
            Some(inertial)
        } else {
            None
        };
        let mut visuals = Vec::new();
        for visual in &link.visual {
            // The URDF's material, else the mesh file's own colours, else a light grey.
            let colour = visual.material.as_ref().and_then(|m| {
                m.color
                    .as_ref()
                    .map(|c| rgba(c.rgba.0))
                    .or_else(|| materials.get(m.name.as_str()).copied())
            });
            let origin = self.pose(&visual.origin, || format!("link `{}` <visual>", link.name))?;
            if let urdf_rs::Geometry::Mesh { filename, scale } = &visual.geometry {
                let path = self.mesh_path(&link.name, filename)?;
                let parts = mesh::load_parts(&path, mesh_scale(scale))
                    .map_err(|message| self.mesh_error(&link.name, &path, message))?;
                for part in parts {
                    visuals.push(GeometryInstance {
                        origin,
                        shape: Shape::Mesh {
                            path: path.clone(),
                            mesh: Arc::new(part.mesh),
                        },
                        rgba: colour.or(part.rgba).unwrap_or(DEFAULT_VISUAL_RGBA),
                    });
                }
            } else {
                visuals.push(GeometryInstance {
                    origin,
                    shape: self.shape(&link.name, &visual.geometry)?,
                    rgba: colour.unwrap_or(DEFAULT_VISUAL_RGBA),
                });
            }
        }
        let mut collisions = Vec::new();
        for collision in &link.collision {
            collisions.push(GeometryInstance {
                origin: self.pose(&collision.origin, || {
                    format!("link `{}` <collision>", link.name)
                })?,
                shape: self.shape(&link.name, &collision.geometry)?,
                rgba: [0.5, 0.5, 0.5, 1.0],
            });
        }
        Ok(LinkDescription {
            name: link.name.clone(),
            inertial,
            visuals,
            collisions,
        })
    }

    /// The file a mesh URI names: the first of its candidates (beside the URDF, ancestor
    /// folders, `ROS_PACKAGE_PATH`) that exists, or an error listing where it was looked for.
    fn mesh_path(&self, link: &str, filename: &str) -> Result<PathBuf, UrdfError> {
        let candidates = resolve_uri(filename, &self.dir);
        let Some(path) = candidates.iter().find(|p| p.is_file()).cloned() else {
            return Err(UrdfError::MeshNotFound {
                file: self.file.clone(),
                link: link.to_string(),
                uri: filename.to_string(),
                looked_for: if candidates.is_empty() {
                    "nowhere: no package path knows this package".to_string()
                } else {
                    candidates
                        .iter()
                        .map(|p| p.display().to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                },
            });
        };
        Ok(path)
    }

    fn mesh_error(&self, link: &str, path: &Path, message: String) -> UrdfError {
        UrdfError::MeshLoad {
            file: self.file.clone(),
            link: link.to_string(),
            mesh: path.to_path_buf(),
            message,
        }
    }

    fn shape(&self, link: &str, geometry: &urdf_rs::Geometry) -> Result<Shape, UrdfError> {
        let positive = |what: &str, v: f64| {
            if v.is_finite() && v > 0.0 && v <= MAX_SHAPE_M {
                Ok(v as f32)
            } else {
                Err(self.invalid(
                    format!("link `{link}` geometry"),
                    &format!("{what} must be positive and at most {MAX_SHAPE_M} m, got {v}"),
                ))
            }
        };
        Ok(match geometry {
            urdf_rs::Geometry::Box { size } => Shape::Box {
                half_extents: Vector::new(
                    positive("box size x", size.0[0])? / 2.0,
                    positive("box size y", size.0[1])? / 2.0,
                    positive("box size z", size.0[2])? / 2.0,
                ),
            },
            urdf_rs::Geometry::Cylinder { radius, length } => Shape::Cylinder {
                radius: positive("cylinder radius", *radius)?,
                length: positive("cylinder length", *length)?,
            },
            urdf_rs::Geometry::Capsule { radius, length } => Shape::Capsule {
                radius: positive("capsule radius", *radius)?,
                length: positive("capsule length", *length)?,
            },
            urdf_rs::Geometry::Sphere { radius } => Shape::Sphere {
                radius: positive("sphere radius", *radius)?,
            },
            urdf_rs::Geometry::Mesh { filename, scale } => {
                let path = self.mesh_path(link, filename)?;
                let mesh = mesh::load(&path, mesh_scale(scale))
                    .map_err(|message| self.mesh_error(link, &path, message))?;
                Shape::Mesh {
                    path,
                    mesh: Arc::new(mesh),
                }
            }
        })
    }

    fn joint(
        &self,
        joint: &urdf_rs::Joint,
        parent: usize,
        child: usize,
    ) -> Result<JointDescription, UrdfError> {
        use urdf_rs::JointType;
        let element = || format!("joint `{}`", joint.name);
        let axis = || {
            let a = joint.axis.xyz.0;
            let v = Vector::new(a[0] as f32, a[1] as f32, a[2] as f32);
            let n = v.length();
            if n.is_finite() && n > 1e-6 {
                Ok(v / n)
            } else {
                Err(self.invalid(element(), "axis must be a non-zero vector"))
            }
        };
        let limits = || {
            let (lo, hi) = (joint.limit.lower as f32, joint.limit.upper as f32);
            if !lo.is_finite() || !hi.is_finite() || lo > hi {
                Err(self.invalid(
                    element(),
                    &format!("limit lower {lo} must be finite and not exceed upper {hi}"),
                ))
            } else {
                Ok([lo, hi])
            }
        };
        let kind = match joint.joint_type {
            JointType::Revolute => JointKind::Revolute {
                axis: axis()?,
                limits: Some(limits()?),
            },
            JointType::Continuous => JointKind::Revolute {
                axis: axis()?,
                limits: None,
            },
            JointType::Prismatic => JointKind::Prismatic {
                axis: axis()?,
                limits: limits()?,
            },
            JointType::Fixed => JointKind::Fixed,
            JointType::Floating | JointType::Planar | JointType::Spherical => {
                return Err(UrdfError::UnsupportedJoint {
                    file: self.file.clone(),
                    joint: joint.name.clone(),
                    kind: format!("{:?}", joint.joint_type).to_lowercase(),
                });
            }
        };
        let positive_or_inf = |v: f64| {
            if v.is_finite() && v > 0.0 {
                v as f32
            } else {
                f32::INFINITY
            }
        };
        for (what, v) in [
            ("effort", joint.limit.effort),
            ("velocity", joint.limit.velocity),
        ] {
            if v.is_nan() || v < 0.0 {
                return Err(self.invalid(
                    element(),
                    &format!("limit {what} {v} must not be negative (0 or none: unlimited)"),
                ));
            }
        }
        let damping = joint.dynamics.as_ref().map_or(0.0, |d| d.damping as f32);
        if !(damping.is_finite() && damping >= 0.0) {
            return Err(self.invalid(
                element(),
                &format!("damping {damping} must be finite and not negative"),
            ));
        }
        Ok(JointDescription {
            name: joint.name.clone(),
            kind,
            parent,
            child,
            origin: self.pose(&joint.origin, element)?,
            effort: positive_or_inf(joint.limit.effort),
            velocity: positive_or_inf(joint.limit.velocity),
            damping,
            mimic: None,
        })
    }

    /// An `<origin>` (xyz, fixed-axis roll-pitch-yaw) as a pose; every number must be finite.
    fn pose(
        &self,
        origin: &urdf_rs::Pose,
        element: impl FnOnce() -> String,
    ) -> Result<Pose, UrdfError> {
        // Checked as the physics gets them: 1e39 is finite as f64 but not as f32.
        let [x, y, z] = origin.xyz.0.map(|v| v as f32);
        let [roll, pitch, yaw] = origin.rpy.0.map(|v| v as f32);
        if [x, y, z, roll, pitch, yaw].iter().any(|v| !v.is_finite()) {
            return Err(self.invalid(
                element(),
                &format!(
                    "origin xyz {:?} rpy {:?} must be finite",
                    origin.xyz.0, origin.rpy.0
                ),
            ));
        }
        Ok(Pose::from_parts(
            Vector::new(x, y, z),
            rpy(roll, pitch, yaw),
        ))
    }

    fn invalid(&self, element: String, problem: &str) -> UrdfError {
        UrdfError::InvalidValue {
            file: self.file.clone(),
            element,
            problem: problem.to_string(),
        }
    }
}

/// Candidate files for a mesh URI, in the order they are tried.
///
/// `package://NAME/REST` is looked up in every directory of `ROS_PACKAGE_PATH`, under
/// `share/` of every `AMENT_PREFIX_PATH` entry, and in the URDF's own ancestors (a directory
/// called `NAME`, or one containing `NAME/`), which covers a package checked out anywhere.
/// `file://` paths are absolute; anything else is relative to the URDF's directory.
pub fn resolve_uri(uri: &str, urdf_dir: &Path) -> Vec<PathBuf> {
    if let Some(rest) = uri.strip_prefix("package://") {
        let (package, relative) = rest.split_once('/').unwrap_or((rest, ""));
        let mut roots: Vec<PathBuf> = Vec::new();
        for var in ["ROS_PACKAGE_PATH"] {
            if let Some(paths) = std::env::var_os(var) {
                roots.extend(std::env::split_paths(&paths).map(|p| p.join(package)));
            }
        }
        if let Some(paths) = std::env::var_os("AMENT_PREFIX_PATH") {
            roots.extend(std::env::split_paths(&paths).map(|p| p.join("share").join(package)));
        }
        let absolute = urdf_dir
            .canonicalize()
            .unwrap_or_else(|_| urdf_dir.to_path_buf());
        for ancestor in absolute.ancestors() {
            if ancestor.file_name().is_some_and(|n| n == package) {
                roots.push(ancestor.to_path_buf());
            }
            roots.push(ancestor.join(package));
        }
        roots.into_iter().map(|r| r.join(relative)).collect()
    } else if let Some(path) = uri.strip_prefix("file://") {
        vec![PathBuf::from(path)]
    } else {
        let path = Path::new(uri);
        vec![if path.is_absolute() {
            path.to_path_buf()
        } else {
            urdf_dir.join(path)
        }]
    }
}

/// Colour of a visual neither its URDF nor its mesh file colours: a light grey.
const DEFAULT_VISUAL_RGBA: [f32; 4] = [0.7, 0.7, 0.72, 1.0];

/// A mesh's `scale` attribute (1 where absent).
fn mesh_scale(scale: &Option<urdf_rs::Vec3>) -> Vector {
    let s = scale.as_ref().map(|s| s.0).unwrap_or([1.0; 3]);
    Vector::new(s[0] as f32, s[1] as f32, s[2] as f32)
}

fn rgba(c: [f64; 4]) -> [f32; 4] {
    c.map(|v| v.clamp(0.0, 1.0) as f32)
}

/// URDF's roll-pitch-yaw: R = Rz(yaw) · Ry(pitch) · Rx(roll).
pub fn rpy(roll: f32, pitch: f32, yaw: f32) -> Rotation {
    Rotation::from_rotation_z(yaw)
        * Rotation::from_rotation_y(pitch)
        * Rotation::from_rotation_x(roll)
}
