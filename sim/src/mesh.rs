//! Triangle meshes loaded from STL, OBJ and COLLADA (DAE) files.

use std::path::Path;

use rapier3d::math::Vector;

/// An indexed triangle mesh in a link's frame (already scaled), shared by physics and renderer.
#[derive(Clone, Debug, PartialEq)]
pub struct TriangleMesh {
    /// Vertex positions (m).
    pub vertices: Vec<Vector>,
    /// Each triangle's three indices into `vertices`.
    pub triangles: Vec<[u32; 3]>,
}

/// Loads every mesh in `path` into one triangle mesh, scaled per axis.
///
/// The error is a message for [`crate::description::UrdfError::MeshLoad`], which adds the
/// file names. An empty mesh, out-of-range indices or non-finite vertices are errors.
pub fn load(path: &Path, scale: Vector) -> Result<TriangleMesh, String> {
    let scene = mesh_loader::Loader::default()
        .load(path)
        .map_err(|e| e.to_string())?;
    let mut vertices = Vec::new();
    let mut triangles = Vec::new();
    for mesh in scene.meshes {
        let base = vertices.len() as u32;
        let count = mesh.vertices.len() as u32;
        for face in &mesh.faces {
            if face.iter().any(|&i| i >= count) {
                return Err(format!(
                    "mesh `{}` has a face with an index past its {count} vertices",
                    mesh.name
                ));
            }
            triangles.push(face.map(|i| i + base));
        }
        for [x, y, z] in mesh.vertices {
            let v = Vector::new(x, y, z) * scale;
            if !v.is_finite() {
                return Err(format!("mesh `{}` has a non-finite vertex", mesh.name));
            }
            vertices.push(v);
        }
    }
    if triangles.is_empty() {
        return Err("the file contains no triangles".to_string());
    }
    Ok(TriangleMesh {
        vertices,
        triangles,
    })
}
