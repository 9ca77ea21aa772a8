//! Triangle meshes of the shapes the scene is made of, tessellated once and scaled per
//! instance where the shape allows it.
//!
//! Boxes, spheres and cylinders are unit shapes stretched by the instance transform;
//! capsules (whose caps must stay round) and loaded meshes get a mesh of their own.

use std::f32::consts::{PI, TAU};
use std::sync::Arc;

use tandem_sim::Vector;
use tandem_sim::description::Shape;
use tandem_sim::mesh::TriangleMesh;

/// A vertex as the shape pipeline reads it.
#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
pub struct Vertex {
    /// Position in the mesh's frame.
    pub position: [f32; 3],
    /// Unit normal in the mesh's frame.
    pub normal: [f32; 3],
}

/// An indexed triangle list.
#[derive(Clone, Debug, Default)]
pub struct MeshData {
    /// The vertices the indices refer to.
    pub vertices: Vec<Vertex>,
    /// Three vertex indices per triangle.
    pub indices: Vec<u32>,
}

/// Which mesh a shape is drawn with: shapes with the same key share one GPU mesh.
#[derive(Clone, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum GeometryKey {
    /// The cube [-1, 1]³, stretched to a box's half extents.
    UnitBox,
    /// The sphere of radius 1, scaled to a sphere's radius.
    UnitSphere,
    /// The cylinder of radius 1 from z = -1 to 1, stretched to a cylinder's size.
    UnitCylinder,
    /// Radius and length in micrometres.
    Capsule {
        /// Radius (µm).
        radius_um: u32,
        /// Distance between the centres of the end caps (µm).
        length_um: u32,
    },
    /// A loaded mesh, by the address of its shared data (the renderer holds the data while
    /// the mesh is cached, so the address stays unique).
    Mesh(usize),
}

impl GeometryKey {
    /// Whether the mesh is closed with every triangle wound counter-clockwise seen from
    /// outside, so its back faces can be culled. Loaded meshes make no such promise.
    pub fn is_closed(&self) -> bool {
        !matches!(self, GeometryKey::Mesh(_))
    }
}

/// Segments around a circle: a 5 cm sphere stays within 1 mm of round (about a pixel in the
/// wrist camera, less in the viewport), and a software rasteriser pays for every triangle.
const SEGMENTS: u32 = 16;
/// Rings from pole to pole of a sphere.
const RINGS: u32 = 8;

/// The mesh a shape is drawn with and the scale that stretches it to the shape's size.
pub fn geometry_of(shape: &Shape) -> (GeometryKey, Vector) {
    match shape {
        Shape::Box { half_extents } => (GeometryKey::UnitBox, *half_extents),
        Shape::Sphere { radius } => (GeometryKey::UnitSphere, Vector::splat(*radius)),
        Shape::Cylinder { radius, length } => (
            GeometryKey::UnitCylinder,
            Vector::new(*radius, *radius, *length / 2.0),
        ),
        Shape::Capsule { radius, length } => (
            GeometryKey::Capsule {
                radius_um: (radius * 1e6).round() as u32,
                length_um: (length * 1e6).round() as u32,
            },
            Vector::ONE,
        ),
        Shape::Mesh { mesh, .. } => (GeometryKey::Mesh(Arc::as_ptr(mesh) as usize), Vector::ONE),
    }
}

/// Tessellates the mesh for `key`; `shape` supplies the data of loaded meshes.
pub fn tessellate(key: &GeometryKey, shape: &Shape) -> MeshData {
    match (key, shape) {
        (GeometryKey::UnitBox, _) => unit_box(),
        (GeometryKey::UnitSphere, _) => capsule(1.0, 0.0),
        (GeometryKey::UnitCylinder, _) => unit_cylinder(),
        (
            GeometryKey::Capsule {
                radius_um,
                length_um,
            },
            _,
        ) => capsule(*radius_um as f32 * 1e-6, *length_um as f32 * 1e-6),
        (GeometryKey::Mesh(_), Shape::Mesh { mesh, .. }) => triangle_mesh(mesh),
        (GeometryKey::Mesh(_), _) => MeshData::default(),
    }
}

/// The cube [-1, 1]³ with flat faces.
fn unit_box() -> MeshData {
    let mut mesh = MeshData::default();
    for axis in 0..3 {
        for sign in [-1.0f32, 1.0] {
            let mut normal = [0.0; 3];
            normal[axis] = sign;
            let u_axis = (axis + 1) % 3;
            let v_axis = (axis + 2) % 3;
            let base = mesh.vertices.len() as u32;
            for (u, v) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                let mut position = [0.0; 3];
                position[axis] = sign;
                position[u_axis] = u;
                position[v_axis] = v * sign;
                mesh.vertices.push(Vertex { position, normal });
            }
            mesh.indices
                .extend([base, base + 1, base + 2, base, base + 2, base + 3]);
        }
    }
    mesh
}

/// A cylinder of radius 1 from z = -1 to z = 1, with flat caps.
fn unit_cylinder() -> MeshData {
    let mut mesh = MeshData::default();
    for i in 0..=SEGMENTS {
        let a = TAU * i as f32 / SEGMENTS as f32;
        let (s, c) = a.sin_cos();
        for z in [-1.0, 1.0] {
            mesh.vertices.push(Vertex {
                position: [c, s, z],
                normal: [c, s, 0.0],
            });
        }
    }
    for i in 0..SEGMENTS {
        let k = 2 * i;
        mesh.indices.extend([k, k + 2, k + 1, k + 1, k + 2, k + 3]);
    }
    for z in [-1.0f32, 1.0] {
        let centre = mesh.vertices.len() as u32;
        mesh.vertices.push(Vertex {
            position: [0.0, 0.0, z],
            normal: [0.0, 0.0, z],
        });
        for i in 0..=SEGMENTS {
            let (s, c) = (TAU * i as f32 / SEGMENTS as f32).sin_cos();
            mesh.vertices.push(Vertex {
                position: [c, s, z],
                normal: [0.0, 0.0, z],
            });
        }
        for i in 0..SEGMENTS {
            let (a, b) = (centre + 1 + i, centre + 2 + i);
            if z > 0.0 {
                mesh.indices.extend([centre, a, b]);
            } else {
                mesh.indices.extend([centre, b, a]);
            }
        }
    }
    mesh
}

/// A capsule along z: a cylinder of `length` between two hemispheres of `radius`
/// (a sphere when `length` is 0).
fn capsule(radius: f32, length: f32) -> MeshData {
    let mut mesh = MeshData::default();
    let half = length / 2.0;
    // Rings from the south pole up; the equator is duplicated so the cylinder part has
    // straight sides.
    let mut rings = Vec::new();
    for r in 0..=RINGS {
        let polar = PI * r as f32 / RINGS as f32 - PI / 2.0;
        let offset = if r <= RINGS / 2 { -half } else { half };
        rings.push((polar, offset));
        if r == RINGS / 2 && length > 0.0 {
            rings.push((polar, half));
        }
    }
    let columns = SEGMENTS + 1;
    for (polar, offset) in &rings {
        let (sp, cp) = polar.sin_cos();
        for i in 0..columns {
            let (s, c) = (TAU * i as f32 / SEGMENTS as f32).sin_cos();
            let normal = [cp * c, cp * s, sp];
            mesh.vertices.push(Vertex {
                position: [
                    radius * normal[0],
                    radius * normal[1],
                    radius * normal[2] + offset,
                ],
                normal,
            });
        }
    }
    for ring in 0..rings.len() as u32 - 1 {
        for i in 0..SEGMENTS {
            let a = ring * columns + i;
            let b = a + columns;
            mesh.indices.extend([a, a + 1, b, b, a + 1, b + 1]);
        }
    }
    mesh
}

/// A loaded mesh with flat shading (each triangle gets its own vertices and face normal).
fn triangle_mesh(source: &TriangleMesh) -> MeshData {
    let mut mesh = MeshData::default();
    for triangle in &source.triangles {
        let [a, b, c] = triangle.map(|i| {
            source
                .vertices
                .get(i as usize)
                .copied()
                .unwrap_or(Vector::ZERO)
        });
        let normal = (b - a).cross(c - a).normalize_or_zero().to_array();
        for p in [a, b, c] {
            mesh.indices.push(mesh.vertices.len() as u32);
            mesh.vertices.push(Vertex {
                position: p.to_array(),
                normal,
            });
        }
    }
    mesh
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every triangle of a closed convex shape centred at the origin faces outwards.
    fn assert_outward(mesh: &MeshData) {
        for t in mesh.indices.chunks(3) {
            let [a, b, c] =
                [t[0], t[1], t[2]].map(|i| Vector::from_array(mesh.vertices[i as usize].position));
            let n = (b - a).cross(c - a);
            let centre = (a + b + c) / 3.0;
            assert!(
                n.dot(centre) >= -1e-6,
                "triangle {t:?} faces inwards (n {n}, centre {centre})"
            );
        }
    }

    #[test]
    fn primitives_are_closed_outward_facing_and_sized() {
        for (shape, extent) in [
            (
                Shape::Box {
                    half_extents: Vector::ONE,
                },
                Vector::ONE,
            ),
            (Shape::Sphere { radius: 1.0 }, Vector::ONE),
            (
                Shape::Cylinder {
                    radius: 1.0,
                    length: 2.0,
                },
                Vector::ONE,
            ),
            (
                Shape::Capsule {
                    radius: 0.05,
                    length: 0.2,
                },
                Vector::new(0.05, 0.05, 0.15),
            ),
        ] {
            let (key, _) = geometry_of(&shape);
            let mesh = tessellate(&key, &shape);
            assert!(!mesh.indices.is_empty());
            assert_outward(&mesh);
            let max = mesh.vertices.iter().fold(Vector::ZERO, |m, v| {
                m.max(Vector::from_array(v.position).abs())
            });
            assert!(
                (max - extent).abs().max_element() < 1e-4,
                "{shape:?}: extent {max}, expected {extent}"
            );
        }
    }
}
