// Tandem's scene shader: lit, instanced shapes and unlit lines.
//
// Colours are linear in and sRGB-encoded out, written to an Rgba8Unorm target: the bytes are
// what cameras record and what egui shows (egui's textures are gamma-space Rgba8Unorm).
// Lighting and the encoding happen per vertex (the `_linear` vertex stages leave the encoding
// to an sRGB target), so the fragment stages only pass the interpolated colour on: a software
// rasteriser does almost nothing per pixel, and pixels are what it is slow at.
// Camera renders also write the optical-frame depth (metres along the view axis) to a second
// R32Float target.

struct View {
    view_proj: mat4x4<f32>,
    view: mat4x4<f32>,
    // Direction towards the light, world frame (w unused).
    light_dir: vec4<f32>,
    eye: vec4<f32>,
};

@group(0) @binding(0) var<uniform> u: View;

struct Instance {
    @location(2) model0: vec4<f32>,
    @location(3) model1: vec4<f32>,
    @location(4) model2: vec4<f32>,
    @location(5) model3: vec4<f32>,
    @location(6) normal0: vec3<f32>,
    @location(7) normal1: vec3<f32>,
    @location(8) normal2: vec3<f32>,
    @location(9) color: vec4<f32>,
};

struct Lit {
    @builtin(position) clip: vec4<f32>,
    // Lit colour, encoded as the target needs (see the vertex stages); alpha passed through.
    @location(0) color: vec4<f32>,
    @location(1) view_depth: f32,
};

// The posed vertex with its lit colour in linear RGB.
fn lit(position: vec3<f32>, normal: vec3<f32>, inst: Instance) -> Lit {
    let model = mat4x4<f32>(inst.model0, inst.model1, inst.model2, inst.model3);
    let normal_matrix = mat3x3<f32>(inst.normal0, inst.normal1, inst.normal2);
    let world = model * vec4<f32>(position, 1.0);
    var out: Lit;
    out.clip = u.view_proj * world;
    out.color = vec4<f32>(shade_linear(world.xyz, normalize(normal_matrix * normal), inst.color.rgb), inst.color.a);
    out.view_depth = (u.view * world).z;
    return out;
}

// Into a gamma-space target (Rgba8Unorm, Bgra8Unorm).
@vertex
fn vs_shape(@location(0) position: vec3<f32>, @location(1) normal: vec3<f32>, inst: Instance) -> Lit {
    var out = lit(position, normal, inst);
    out.color = vec4<f32>(srgb_from_linear(out.color.rgb), out.color.a);
    return out;
}

// Into an sRGB-encoding target (the window surface on some systems).
@vertex
fn vs_shape_linear(@location(0) position: vec3<f32>, @location(1) normal: vec3<f32>, inst: Instance) -> Lit {
    var out = lit(position, normal, inst);
    out.color = vec4<f32>(clamp(out.color.rgb, vec3<f32>(0.0), vec3<f32>(1.0)), out.color.a);
    return out;
}

// Linear to sRGB without `pow`, which software rasterisers evaluate slowly: Ian Taylor's
// three-square-root fit of the sRGB curve (within 3 levels of 8-bit output near black,
// under 1 level above a tenth of full scale).
fn srgb_from_linear(rgb: vec3<f32>) -> vec3<f32> {
    let c = clamp(rgb, vec3<f32>(0.0), vec3<f32>(1.0));
    let s1 = sqrt(c);
    let s2 = sqrt(s1);
    let s3 = sqrt(s2);
    return clamp(0.585122381 * s1 + 0.783140355 * s2 - 0.368262736 * s3, vec3<f32>(0.0), vec3<f32>(1.0));
}

fn shade_linear(world_pos: vec3<f32>, normal: vec3<f32>, albedo: vec3<f32>) -> vec3<f32> {
    var n = normal;
    // Light both faces (open meshes, the inside of a cylinder seen through its end).
    let to_eye = normalize(u.eye.xyz - world_pos);
    if dot(n, to_eye) < 0.0 {
        n = -n;
    }
    let l = normalize(u.light_dir.xyz);
    let diffuse = max(dot(n, l), 0.0);
    // Sky-ground hemisphere ambient keeps shadowed faces readable.
    let ambient = mix(0.25, 0.42, 0.5 + 0.5 * n.z);
    let half_vec = normalize(l + to_eye);
    // (n·h)^32 by squaring.
    let s1 = max(dot(n, half_vec), 0.0);
    let s2 = s1 * s1;
    let s4 = s2 * s2;
    let s8 = s4 * s4;
    let s16 = s8 * s8;
    let specular = 0.12 * s16 * s16;
    return albedo * (ambient + 0.7 * diffuse) + vec3<f32>(specular);
}

@fragment
fn fs_shape(in: Lit) -> @location(0) vec4<f32> {
    return in.color;
}

struct CameraOut {
    @location(0) color: vec4<f32>,
    @location(1) depth: f32,
};

@fragment
fn fs_shape_camera(in: Lit) -> CameraOut {
    var out: CameraOut;
    out.color = in.color;
    out.depth = in.view_depth;
    return out;
}

struct LineOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) color: vec4<f32>,
};

fn line(position: vec3<f32>, color: vec4<f32>) -> LineOut {
    var out: LineOut;
    out.clip = u.view_proj * vec4<f32>(position, 1.0);
    out.color = color;
    return out;
}

// Into a gamma-space target.
@vertex
fn vs_line(@location(0) position: vec3<f32>, @location(1) color: vec4<f32>) -> LineOut {
    return line(position, vec4<f32>(srgb_from_linear(color.rgb), color.a));
}

// Into an sRGB-encoding target.
@vertex
fn vs_line_linear(@location(0) position: vec3<f32>, @location(1) color: vec4<f32>) -> LineOut {
    return line(position, color);
}

@fragment
fn fs_line(in: LineOut) -> @location(0) vec4<f32> {
    return in.color;
}
