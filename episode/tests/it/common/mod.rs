//! A synthetic episode with every topic, for the format tests.

#![expect(
    clippy::expect_used,
    reason = "test helpers stop the test at the first thing that is not as it should be"
)]
#![allow(dead_code)]

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use foxglove::messages::{
    CameraCalibration, FrameTransform, FrameTransforms, JointState, JointStates, Pose, PoseInFrame,
    Quaternion, RawImage, Vector3,
};
use tandem_episode::{
    ActionSource, CalibrationFrame, CameraFrame, EpisodeInfo, EpisodeMessage, EpisodeWriter, Event,
    EventKind, FinishedEpisode, ImageKind, Label, MonitorSample, RobotFile, Step, StepFrame,
    Termination, WriteConfig,
};

pub const URDF: &str = "<robot name=\"r\"><link name=\"base\"/></robot>";
pub const START_NS: u64 = 1_700_000_000_123_456_789;
pub const CAMERAS: [&str; 2] = ["wrist", "overhead"];

pub fn info(id: &str) -> EpisodeInfo {
    let mut params = BTreeMap::new();
    params.insert("step_limit".to_string(), "400".to_string());
    EpisodeInfo {
        episode_id: id.into(),
        dataset: "unit".into(),
        task: "lift".into(),
        robot: "arm7".into(),
        protocol: "hg_dagger".into(),
        protocol_params: params,
        round: 2,
        policy: BTreeMap::from([("name".to_string(), "expert".to_string())]),
        operator: "tester".into(),
        seed: 42,
        control_hz: 20,
        cameras: CAMERAS.iter().map(|c| c.to_string()).collect(),
        instruction: "pick up the cube".into(),
        start_time_ns: START_NS,
        app_version: "0.1.0".into(),
        branch: None,
        robot_source: None,
    }
}

pub fn robot() -> RobotFile {
    RobotFile {
        name: "r.urdf".into(),
        text: URDF.into(),
        profile: None,
    }
}

pub fn step(i: u32, n: u32) -> Step {
    let intervention = (10..20).contains(&i) || (30..35).contains(&i);
    Step {
        step: i,
        t: f64::from(i + 1) * 0.05,
        obs_state: (0..26).map(|k| (i * 26 + k) as f32 * 0.001 - 0.3).collect(),
        action: (0..9).map(|k| k as f32 * 0.1 - (i as f32) * 0.01).collect(),
        action_source: if intervention {
            ActionSource::Human
        } else {
            ActionSource::Policy
        },
        command_frame: "world".into(),
        policy_action: Some(vec![0.5; 9]),
        human_action: intervention.then(|| vec![-0.25; 9]),
        policy_latency_ms: None,
        policy_late: false,
        reward: if i + 1 == n { 1.0 } else { -0.01 },
        phase: if i < n / 2 {
            "fail".into()
        } else {
            "succeed".into()
        },
        intervention,
        done: i + 1 == n,
    }
}

pub fn step_frame(i: u32, n: u32) -> StepFrame {
    let q = f64::from(i) * 0.01;
    StepFrame {
        step: step(i, n),
        joints: JointStates {
            timestamp: None,
            joints: (0..3)
                .map(|j| JointState {
                    name: format!("joint{j}"),
                    position: Some(q + j as f64),
                    velocity: Some(-q),
                    acceleration: None,
                    effort: Some(2.5),
                })
                .collect(),
        },
        transforms: FrameTransforms {
            transforms: vec![FrameTransform {
                timestamp: None,
                parent_frame_id: "world".into(),
                child_frame_id: "link1".into(),
                translation: Some(Vector3 {
                    x: q,
                    y: 0.5,
                    z: 1.0,
                }),
                rotation: Some(Quaternion {
                    x: 0.0,
                    y: 0.0,
                    z: 0.6,
                    w: 0.8,
                }),
            }],
        },
        ee_pose: PoseInFrame {
            timestamp: None,
            frame_id: "world".into(),
            pose: Some(Pose {
                position: Some(Vector3 {
                    x: 0.4,
                    y: q,
                    z: 0.2,
                }),
                orientation: Some(Quaternion {
                    x: 1.0,
                    y: 0.0,
                    z: 0.0,
                    w: 0.0,
                }),
            }),
        },
    }
}

/// A full-size 640×360 rgb8 camera image of pseudo-random noise (slow to compress, as real
/// sensor noise is).
pub fn noisy_image(i: u32) -> RawImage {
    let (w, h) = (640u32, 360u32);
    let mut state = i.wrapping_mul(0x9e37_79b9) | 1;
    let data: Vec<u8> = (0..w * h * 3)
        .map(|_| {
            state ^= state << 13;
            state ^= state >> 17;
            state ^= state << 5;
            state as u8
        })
        .collect();
    RawImage {
        timestamp: None,
        frame_id: CAMERAS[1].into(),
        width: w,
        height: h,
        encoding: "rgb8".into(),
        step: w * 3,
        data: data.into(),
    }
}

/// A small image whose pixels encode the camera and the step.
pub fn image(camera: usize, i: u32, kind: ImageKind) -> RawImage {
    let (w, h) = (32u32, 18u32);
    let (encoding, bpp) = match kind {
        ImageKind::Color => ("rgb8", 3),
        ImageKind::Depth => ("32FC1", 4),
    };
    let data: Vec<u8> = (0..w * h * bpp)
        .map(|k| (k as usize * 7 + camera * 31 + i as usize * 13) as u8)
        .collect();
    RawImage {
        timestamp: None,
        frame_id: CAMERAS[camera].into(),
        width: w,
        height: h,
        encoding: encoding.into(),
        step: w * bpp,
        data: data.into(),
    }
}

pub fn calibration(camera: usize) -> CameraCalibration {
    CameraCalibration {
        timestamp: None,
        frame_id: CAMERAS[camera].into(),
        width: 32,
        height: 18,
        distortion_model: "plumb_bob".into(),
        d: vec![0.0; 5],
        k: vec![20.0, 0.0, 16.0, 0.0, 20.0, 9.0, 0.0, 0.0, 1.0],
        r: vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: vec![
            20.0, 0.0, 16.0, 0.0, 0.0, 20.0, 9.0, 0.0, 0.0, 0.0, 1.0, 0.0,
        ],
    }
}

pub fn event(i: u32) -> Event {
    Event {
        step: i,
        t: f64::from(i + 1) * 0.05,
        kind: if i == 10 {
            EventKind::Takeover
        } else {
            EventKind::HandBack
        },
        phase: Some("recover".into()),
        message: format!("event at {i}"),
    }
}

pub fn monitor(i: u32) -> MonitorSample {
    MonitorSample {
        step: i,
        t: f64::from(i + 1) * 0.05,
        value: Some(0.5 - f64::from(i) * 0.01),
        failure_probability: Some(0.1),
        novelty: None,
        alarm: i == 12,
        count: Some(i % 5),
        needed: Some(5),
        may_return: None,
    }
}

/// Every message of a synthetic episode of `n` steps, in recording order.
pub fn messages(n: u32) -> Vec<EpisodeMessage> {
    let mut out = Vec::new();
    for (c, name) in CAMERAS.iter().enumerate() {
        out.push(EpisodeMessage::Calibration(Box::new(CalibrationFrame {
            camera: name.to_string(),
            step: 0,
            t: 0.0,
            calibration: calibration(c),
        })));
    }
    for i in 0..n {
        let t = f64::from(i + 1) * 0.05;
        if i == 10 || i == 20 {
            out.push(EpisodeMessage::Event(event(i)));
        }
        out.push(EpisodeMessage::Step(Box::new(step_frame(i, n))));
        out.push(EpisodeMessage::Monitor(monitor(i)));
        for (c, name) in CAMERAS.iter().enumerate() {
            out.push(EpisodeMessage::Image(Box::new(CameraFrame {
                camera: name.to_string(),
                kind: ImageKind::Color,
                step: i,
                t,
                image: image(c, i, ImageKind::Color),
            })));
        }
        out.push(EpisodeMessage::Image(Box::new(CameraFrame {
            camera: CAMERAS[0].to_string(),
            kind: ImageKind::Depth,
            step: i,
            t,
            image: image(0, i, ImageKind::Depth),
        })));
    }
    out
}

pub fn label() -> Label {
    Label {
        success: true,
        termination: Termination::Success,
        failure_reason: String::new(),
        labeler: "task".into(),
    }
}

/// Writes a finished synthetic episode.
pub fn write_episode(dir: &Path, id: &str, n: u32, config: &WriteConfig) -> FinishedEpisode {
    let mut writer = EpisodeWriter::create(dir, &info(id), Some(&robot()), config).expect("create");
    for m in messages(n) {
        writer.write(m).expect("write");
    }
    writer.finish(&label(), &BTreeMap::new()).expect("finish")
}

/// Writes a synthetic episode and leaves it unfinished (as a crash would), returning the
/// part path. `sync_every` steps, the chunk is closed and synced.
pub fn write_part(dir: &Path, id: &str, n: u32, sync_every: u32) -> PathBuf {
    let config = WriteConfig {
        chunk_size: 64 << 10,
        ..WriteConfig::default()
    };
    let mut writer =
        EpisodeWriter::create(dir, &info(id), Some(&robot()), &config).expect("create");
    for m in messages(n) {
        let is_step_boundary = matches!(&m, EpisodeMessage::Monitor(s) if s.step % sync_every == 0);
        writer.write(m).expect("write");
        if is_step_boundary {
            writer.sync().expect("sync");
        }
    }
    let path = writer.part_path().to_path_buf();
    writer.abandon();
    path
}
