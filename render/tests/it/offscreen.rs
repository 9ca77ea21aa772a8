//! The overhead camera of a known `lift` scene, rendered headless: the cube, the robot and
//! the table appear where the camera model says, and depth matches the geometry.

#![expect(
    clippy::expect_used,
    reason = "a test stops at the first thing that is not as it should be"
)]

use tandem_render::view::Pinhole;
use tandem_render::{CameraRig, Gpu, SceneRenderer};
use tandem_sim::Vector;
use tandem_sim::env::{Env, EnvConfig};
use tandem_sim::scene;
use tandem_sim::task::TaskKind;
use tandem_sim::task::lift::{CUBE_HALF, TABLE_X, TABLE_Y};

fn pixel(image: &tandem_render::readback::Pixels, [u, v]: [f32; 2]) -> ([u8; 3], f32) {
    let (x, y) = (u.floor() as usize, v.floor() as usize);
    let i = y * image.width as usize + x;
    let rgb = [image.rgb[3 * i], image.rgb[3 * i + 1], image.rgb[3 * i + 2]];
    let depth = image.depth.as_ref().expect("a depth image")[i];
    (rgb, depth)
}

#[test]
fn overhead_camera_sees_the_scene_where_the_model_says() {
    let gpu = Gpu::headless().expect("a graphics adapter (CI installs mesa-vulkan-drivers)");
    let mut renderer = SceneRenderer::new(&gpu.device, &gpu.queue);
    let mut rig = CameraRig::new(true);
    let env = Env::new(EnvConfig::new(TaskKind::Lift, 7)).expect("lift builds");
    let specs: Vec<_> = env
        .cameras()
        .into_iter()
        .filter(|c| c.name == "overhead")
        .collect();
    assert_eq!(specs.len(), 1, "lift has an overhead camera");
    let visuals = scene::visuals(&env);
    let early = rig
        .render(&gpu, &mut renderer, &specs, &visuals, 3)
        .expect("render");
    assert!(early.is_empty());
    let images = rig.finish(&gpu).expect("read back");
    assert_eq!(images.len(), 1);
    let image = &images[0];
    assert_eq!((image.camera.as_str(), image.tag), ("overhead", 3));
    assert_eq!((image.pixels.width, image.pixels.height), (640, 360));
    assert_eq!(image.pixels.rgb.len(), 640 * 360 * 3);
    let camera = Pinhole::from_spec(&specs[0]);

    // The cube's top face is red, at the depth of the top face.
    let cube = env.privileged_state().object("cube").expect("cube pose");
    let top = cube.translation + Vector::new(0.0, 0.0, CUBE_HALF);
    let (uv, expected) = camera.project(top).expect("cube in view");
    let (rgb, depth) = pixel(&image.pixels, uv);
    assert!(
        rgb[0] as i32 > 2 * rgb[1] as i32 && rgb[0] as i32 > 2 * rgb[2] as i32,
        "cube top at {uv:?} is {rgb:?}, not red"
    );
    assert!(
        (depth - expected).abs() < 0.01,
        "cube depth {depth}, geometry {expected}"
    );

    // Table points clear of the robot and the cube: table-coloured (not red) and at the depth
    // of the plane z = 0.
    let mut checked = 0;
    for v in (0..360).step_by(12) {
        for u in (0..640).step_by(16) {
            let (u, v) = (u as f32 + 0.5, v as f32 + 0.5);
            let ray = camera.ray(u, v);
            let eye = camera.pose.translation;
            if ray.z >= -1e-3 {
                continue;
            }
            let hit = eye + ray * (-eye.z / ray.z);
            let on_table = hit.x > TABLE_X[0] + 0.02
                && hit.x < TABLE_X[1] - 0.02
                && hit.y > TABLE_Y[0] + 0.02
                && hit.y < TABLE_Y[1] - 0.02;
            // The arm stands over x < 0.45 in its home posture; keep off it and the cube.
            let clear = hit.x > 0.62 || hit.y.abs() > 0.3;
            let off_cube = (hit - cube.translation).length() > 0.12;
            if !(on_table && clear && off_cube) {
                continue;
            }
            let expected = camera.pose.inverse_transform_point(hit).z;
            let (rgb, depth) = pixel(&image.pixels, [u, v]);
            assert!(
                (depth - expected).abs() < 0.01,
                "table at pixel ({u}, {v}): depth {depth}, geometry {expected}"
            );
            assert!(
                (rgb[0] as i32 - rgb[2] as i32) > 10 && (rgb[0] as i32) < 2 * rgb[1] as i32,
                "table at pixel ({u}, {v}) is {rgb:?}"
            );
            checked += 1;
        }
    }
    assert!(checked > 100, "only {checked} table pixels checked");

    // The robot's base column stands at the origin: something at its depth, not the table.
    let base = Vector::new(0.0, 0.0, 0.2);
    let (uv, axis_depth) = camera.project(base).expect("robot base in view");
    let (_, depth) = pixel(&image.pixels, uv);
    assert!(
        depth > 0.0 && (depth - axis_depth).abs() < 0.08,
        "robot base at {uv:?}: depth {depth}, axis at {axis_depth}"
    );

    // Above the far edge of the table there is nothing: no depth, background colour.
    for corner in [[0.5, 0.5], [639.5, 0.5]] {
        let (rgb, depth) = pixel(&image.pixels, corner);
        assert_eq!(depth, 0.0, "pixel {corner:?} hit something");
        assert!(rgb[2] > rgb[0], "background at {corner:?} is {rgb:?}");
    }
}

#[test]
fn renders_come_back_in_order_without_waiting_and_track_the_scene() {
    let gpu = Gpu::headless().expect("a graphics adapter");
    let mut renderer = SceneRenderer::new(&gpu.device, &gpu.queue);
    let mut rig = CameraRig::new(false);
    let mut env = Env::new(EnvConfig::new(TaskKind::Lift, 1)).expect("lift builds");
    let specs = env.cameras();
    assert!(specs.iter().any(|c| c.name == "wrist"));
    let mut images = Vec::new();
    for step in 0..8u64 {
        let visuals = scene::visuals(&env);
        images.extend(
            rig.render(&gpu, &mut renderer, &env.cameras(), &visuals, step)
                .expect("render"),
        );
        images.extend(rig.collect(&gpu).expect("read back"));
        env.step(&Default::default());
    }
    images.extend(rig.finish(&gpu).expect("read back"));
    assert!(
        images.iter().all(|i| i.pixels.depth.is_none()),
        "colour only"
    );
    assert_eq!(
        images.len(),
        8 * specs.len(),
        "every render comes back once"
    );
    for spec in &specs {
        let steps: Vec<u64> = images
            .iter()
            .filter(|i| i.camera == spec.name)
            .map(|i| i.tag)
            .collect();
        assert_eq!(steps, (0..8).collect::<Vec<_>>(), "{}", spec.name);
    }
}
