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

/// One mesh of a file, with the diffuse colour its file gives it (an OBJ's `.mtl`, a DAE's
/// material, a binary STL header's default colour; per-facet STL colours are not read), if
/// any.
#[derive(Clone, Debug, PartialEq)]
pub struct MeshPart {
    /// The triangles.
    pub mesh: TriangleMesh,
    /// Linear RGBA in 0..1, when the file says.
    pub rgba: Option<[f32; 4]>,
}

/// Loads every mesh in `path` into one triangle mesh, scaled per axis (collision shapes).
///
/// The error is a message for [`crate::description::UrdfError::MeshLoad`], which adds the
/// file names. An empty mesh, out-of-range indices or non-finite vertices are errors.
pub fn load(path: &Path, scale: Vector) -> Result<TriangleMesh, String> {
    let mut merged = TriangleMesh {
        vertices: Vec::new(),
        triangles: Vec::new(),
    };
    for part in load_parts(path, scale)? {
        let base = merged.vertices.len() as u32;
        merged.vertices.extend(part.mesh.vertices);
        merged
            .triangles
            .extend(part.mesh.triangles.iter().map(|t| t.map(|i| i + base)));
    }
    Ok(merged)
}

/// Loads each mesh in `path` with its colour, scaled per axis (visuals drawn in their
/// file's colours). Meshes without triangles are left out; a file with none is an error.
pub fn load_parts(path: &Path, scale: Vector) -> Result<Vec<MeshPart>, String> {
    let bytes = read_mesh_file(path).map_err(|e| e.to_string())?;
    if path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("stl"))
    {
        check_binary_stl(&bytes)?;
    }
    // An OBJ's material library goes through the same checks.
    // Third-party parsing of an outside file: a panic in it is the file's fault.
    let scene = std::panic::catch_unwind(|| {
        mesh_loader::Loader::default()
            .custom_reader(read_mesh_file)
            .load_from_slice(&bytes, path)
    })
    .map_err(|_| "the mesh reader failed on it (it is malformed)".to_string())?
    .map_err(|e| e.to_string())?;
    let mut parts = Vec::new();
    for (i, mesh) in scene.meshes.into_iter().enumerate() {
        let count = mesh.vertices.len() as u32;
        let mut triangles = Vec::with_capacity(mesh.faces.len());
        for face in &mesh.faces {
            if face.iter().any(|&i| i >= count) {
                return Err(format!(
                    "mesh `{}` has a face with an index past its {count} vertices",
                    mesh.name
                ));
            }
            triangles.push(*face);
        }
        let mut vertices = Vec::with_capacity(mesh.vertices.len());
        for [x, y, z] in mesh.vertices {
            let v = Vector::new(x, y, z) * scale;
            if !v.is_finite() {
                return Err(format!("mesh `{}` has a non-finite vertex", mesh.name));
            }
            vertices.push(v);
        }
        if triangles.is_empty() {
            continue;
        }
        let rgba = scene
            .materials
            .get(i)
            .and_then(|m| m.color.diffuse)
            .filter(|c| c.iter().all(|v| v.is_finite()))
            .map(|c| c.map(|v| v.clamp(0.0, 1.0)));
        parts.push(MeshPart {
            mesh: TriangleMesh {
                vertices,
                triangles,
            },
            rgba,
        });
    }
    if parts.is_empty() {
        return Err("the file contains no triangles".to_string());
    }
    Ok(parts)
}

/// A mesh file (or an OBJ's material library): a regular file of bounded size.
fn read_mesh_file(path: &Path) -> std::io::Result<Vec<u8>> {
    crate::files::read_bytes(path, crate::files::MAX_MESH_BYTES)
}

/// A binary STL's header claims a triangle count; a file holding fewer is cut short (or
/// not an STL), however many triangles the loader would make of what is there. An ASCII
/// STL (starting `solid` and holding no count) is left to the loader.
fn check_binary_stl(bytes: &[u8]) -> Result<(), String> {
    const HEADER: usize = 80;
    const TRIANGLE: u64 = 50;
    let ascii = bytes.trim_ascii_start().starts_with(b"solid") && bytes.is_ascii();
    let Some(count) = bytes.get(HEADER..HEADER + 4) else {
        return if ascii {
            Ok(())
        } else {
            Err(format!("{} bytes, too short for an STL", bytes.len()))
        };
    };
    if ascii {
        return Ok(());
    }
    let claimed = u64::from(u32::from_le_bytes([count[0], count[1], count[2], count[3]]));
    let held = (bytes.len() - HEADER - 4) as u64 / TRIANGLE;
    if claimed > held {
        return Err(format!(
            "its header claims {claimed} triangles ({} bytes), but the file has {} bytes ({held} triangles): it is cut short",
            HEADER as u64 + 4 + claimed * TRIANGLE,
            bytes.len()
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const OBJ: &str = r#"mtllib two.mtl
v 0 0 0
v 0.1 0 0
v 0 0.1 0
v 0 0 0.1
o first
usemtl red
f 1 2 3
o second
usemtl blue
f 1 2 4
"#;
    const MTL: &str = r#"newmtl red
Kd 0.8 0.1 0.1
newmtl blue
Kd 0.1 0.2 0.9
"#;
    const DAE: &str = r##"<?xml version="1.0" encoding="utf-8"?>
<COLLADA xmlns="http://www.collada.org/2005/11/COLLADASchema" version="1.4.1">
  <asset><unit name="meter" meter="1"/><up_axis>Z_UP</up_axis></asset>
  <library_effects>
    <effect id="green-effect"><profile_COMMON><technique sid="common"><phong>
      <diffuse><color sid="diffuse">0.1 0.7 0.2 1</color></diffuse>
    </phong></technique></profile_COMMON></effect>
  </library_effects>
  <library_materials><material id="green" name="green"><instance_effect url="#green-effect"/></material></library_materials>
  <library_geometries>
    <geometry id="tri" name="tri"><mesh>
      <source id="tri-pos"><float_array id="tri-pos-array" count="9">0 0 0 0.1 0 0 0 0.1 0</float_array>
        <technique_common><accessor source="#tri-pos-array" count="3" stride="3"><param name="X" type="float"/><param name="Y" type="float"/><param name="Z" type="float"/></accessor></technique_common></source>
      <vertices id="tri-vtx"><input semantic="POSITION" source="#tri-pos"/></vertices>
      <triangles material="green-material" count="1"><input semantic="VERTEX" source="#tri-vtx" offset="0"/><p>0 1 2</p></triangles>
    </mesh></geometry>
  </library_geometries>
  <library_visual_scenes><visual_scene id="Scene" name="Scene">
    <node id="tri-node" name="tri"><instance_geometry url="#tri"><bind_material><technique_common><instance_material symbol="green-material" target="#green"/></technique_common></bind_material></instance_geometry></node>
  </visual_scene></library_visual_scenes>
  <scene><instance_visual_scene url="#Scene"/></scene>
</COLLADA>
"##;

    fn close(a: Option<[f32; 4]>, b: [f32; 4]) -> bool {
        a.is_some_and(|a| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-3))
    }

    /// A binary STL of `held` triangles whose header claims `claimed`.
    fn binary_stl(claimed: u32, held: u32) -> Vec<u8> {
        let mut bytes = vec![0u8; 80];
        bytes.extend(claimed.to_le_bytes());
        for t in 0..held {
            let mut facet = vec![0f32; 3];
            let z = t as f32 * 0.01;
            facet.extend([0.0, 0.0, z, 0.1, 0.0, z, 0.0, 0.1, z]);
            bytes.extend(facet.iter().flat_map(|v| v.to_le_bytes()));
            bytes.extend([0, 0]);
        }
        bytes
    }

    #[test]
    fn a_binary_stl_cut_short_of_its_triangle_count_is_refused() {
        let dir = tempfile::tempdir().expect("tempdir");
        let whole = dir.path().join("whole.stl");
        std::fs::write(&whole, binary_stl(2, 2)).expect("write");
        let mesh = load(&whole, Vector::new(1.0, 1.0, 1.0)).expect("a whole STL loads");
        assert_eq!(mesh.triangles.len(), 2);
        // The campaign's file: 4.29·10⁹ triangles claimed in 184 bytes.
        let cut = dir.path().join("cut.stl");
        std::fs::write(&cut, binary_stl(u32::MAX, 2)).expect("write");
        assert_eq!(std::fs::metadata(&cut).expect("stat").len(), 184);
        let error = load(&cut, Vector::new(1.0, 1.0, 1.0)).expect_err("refused");
        assert!(
            error.contains("claims 4294967295 triangles") && error.contains("cut short"),
            "{error}"
        );
        #[cfg(unix)]
        {
            let fifo = crate::files::tests::make_fifo(&dir.path().join("fifo.stl"));
            let error = load(&fifo, Vector::new(1.0, 1.0, 1.0)).expect_err("refused");
            assert!(error.contains("a FIFO"), "{error}");
        }
    }

    #[test]
    fn obj_and_dae_meshes_keep_their_files_colours() {
        let dir = tempfile::tempdir().expect("tempdir");
        std::fs::write(dir.path().join("two.obj"), OBJ).expect("write");
        std::fs::write(dir.path().join("two.mtl"), MTL).expect("write");
        std::fs::write(dir.path().join("tri.dae"), DAE).expect("write");
        let parts = load_parts(&dir.path().join("two.obj"), Vector::ONE).expect("obj");
        assert_eq!(parts.len(), 2);
        assert!(
            close(parts[0].rgba, [0.8, 0.1, 0.1, 1.0]),
            "{:?}",
            parts[0].rgba
        );
        assert!(
            close(parts[1].rgba, [0.1, 0.2, 0.9, 1.0]),
            "{:?}",
            parts[1].rgba
        );
        let merged = load(&dir.path().join("two.obj"), Vector::splat(2.0)).expect("merged");
        assert_eq!(merged.triangles.len(), 2);
        assert!(
            merged.vertices.iter().any(|v| (v.x - 0.2).abs() < 1e-6),
            "scaled"
        );
        let parts = load_parts(&dir.path().join("tri.dae"), Vector::ONE).expect("dae");
        assert_eq!(parts.len(), 1);
        assert!(
            close(parts[0].rgba, [0.1, 0.7, 0.2, 1.0]),
            "{:?}",
            parts[0].rgba
        );
    }
}
