//! The episode file round trip: every field of every topic, metadata record and attachment
//! comes back as written, through the summary and the indexes.

use crate::common;

use foxglove::messages::{CameraCalibration, FrameTransforms, JointStates, PoseInFrame, RawImage};
use strum::IntoEnumIterator;
use tandem_episode::{
    ChunkCompression, EpisodeFile, EpisodeMessage, ImageKind, SCHEMA_VERSION, Termination,
    VideoCodec, WriteConfig, schema::topic,
};

const N: u32 = 40;

#[test]
#[expect(
    clippy::too_many_lines,
    reason = "one file's every topic checked field by field, in the order the format lists them"
)]
fn every_field_of_every_topic_round_trips() {
    for compression in ChunkCompression::iter() {
        let dir = tempfile::tempdir().expect("tempdir");
        let config = WriteConfig {
            compression,
            chunk_size: 32 << 10,
            video: VideoCodec::Raw,
            ..WriteConfig::default()
        };
        let finished = common::write_episode(dir.path(), "ep", N, &config);
        assert_eq!(finished.path, dir.path().join("ep.mcap"));
        assert!(
            !dir.path().join("ep.mcap.part").exists(),
            "the part is renamed"
        );
        let file = EpisodeFile::open(&finished.path).expect("open");

        // Metadata records.
        assert_eq!(file.info, common::info("ep"));
        let o = &file.outcome;
        assert_eq!(o.termination, Termination::Success);
        assert!(o.success);
        assert_eq!(
            (o.num_steps, o.revision, o.labeler.as_str()),
            (N, 1, "task")
        );
        assert_eq!(o.num_interventions, 2, "two takeover segments");
        let reward: f64 = (0..N).map(|i| f64::from(common::step(i, N).reward)).sum();
        assert!((o.total_reward - reward).abs() < 1e-9);
        assert!(file.revisions.is_empty());

        // Attachment.
        let robot = file.robot_file().expect("attachment").expect("a URDF");
        assert_eq!(
            (robot.name.as_str(), robot.text.as_str()),
            ("r.urdf", common::URDF)
        );

        // JSON topics.
        let steps = file.steps().expect("steps");
        let expected: Vec<_> = (0..N).map(|i| common::step(i, N)).collect();
        assert_eq!(steps, expected);
        assert_eq!(
            file.events().expect("events"),
            vec![common::event(10), common::event(20)]
        );
        let monitor: Vec<_> = (0..N).map(common::monitor).collect();
        assert_eq!(file.monitor().expect("monitor"), monitor);
        let description: Vec<tandem_episode::RobotDescriptionMessage> = file
            .json_messages(topic::ROBOT_DESCRIPTION)
            .expect("description");
        assert_eq!(description.len(), 1);
        assert_eq!(description[0].data, common::URDF);

        // Protobuf topics, with the timestamps the writer sets.
        let stamp = |i: u32| common::START_NS + u64::from(i + 1) * 50_000_000;
        let joints: Vec<(u64, JointStates)> =
            file.protobuf_messages(topic::JOINT_STATES).expect("joints");
        let tfs: Vec<(u64, FrameTransforms)> = file.protobuf_messages(topic::TF).expect("tf");
        let poses: Vec<(u64, PoseInFrame)> = file.protobuf_messages(topic::EE_POSE).expect("pose");
        assert_eq!(
            (joints.len(), tfs.len(), poses.len()),
            (N as usize, N as usize, N as usize)
        );
        for i in 0..N {
            let frame = common::step_frame(i, N);
            let k = i as usize;
            assert_eq!(joints[k].0, stamp(i), "log time = start + sim time");
            let mut j = joints[k].1.clone();
            assert_eq!(j.timestamp.map(|t| t.total_nanos()), Some(stamp(i)));
            j.timestamp = None;
            assert_eq!(j, frame.joints);
            let mut tf = tfs[k].1.clone();
            for t in &mut tf.transforms {
                assert_eq!(t.timestamp.map(|t| t.total_nanos()), Some(stamp(i)));
                t.timestamp = None;
            }
            assert_eq!(tf, frame.transforms);
            let mut p = poses[k].1.clone();
            assert_eq!(p.timestamp.map(|t| t.total_nanos()), Some(stamp(i)));
            p.timestamp = None;
            assert_eq!(p, frame.ee_pose);
        }
        for (c, name) in common::CAMERAS.iter().enumerate() {
            let images: Vec<(u64, RawImage)> = file
                .protobuf_messages(&topic::camera_image(name))
                .expect("images");
            assert_eq!(images.len(), N as usize);
            for (i, (time, img)) in images.iter().enumerate() {
                assert_eq!(*time, stamp(i as u32));
                let mut img = img.clone();
                img.timestamp = None;
                assert_eq!(img, common::image(c, i as u32, ImageKind::Color));
            }
            let cal: Vec<(u64, CameraCalibration)> = file
                .protobuf_messages(&topic::camera_calibration(name))
                .expect("calibration");
            assert_eq!(cal.len(), 1);
            let mut cal = cal[0].1.clone();
            assert_eq!(
                cal.timestamp.map(|t| t.total_nanos()),
                Some(common::START_NS)
            );
            cal.timestamp = None;
            assert_eq!(cal, common::calibration(c));
        }
        let depth: Vec<(u64, RawImage)> = file
            .protobuf_messages(&topic::camera_depth("wrist"))
            .expect("depth");
        assert_eq!(depth.len(), N as usize);
        for (i, (_, img)) in depth.iter().enumerate() {
            let mut img = img.clone();
            img.timestamp = None;
            assert_eq!(img, common::image(0, i as u32, ImageKind::Depth));
        }

        // Summary: counts per topic and schemas from the foxglove crate.
        let topics = file.topics();
        let schema_of = |t: &str| {
            topics
                .iter()
                .find(|x| x.topic == t)
                .map(|x| x.schema.clone())
        };
        assert_eq!(
            schema_of(topic::JOINT_STATES).as_deref(),
            Some("foxglove.JointStates")
        );
        assert_eq!(
            schema_of(topic::TF).as_deref(),
            Some("foxglove.FrameTransforms")
        );
        assert_eq!(
            schema_of(topic::EE_POSE).as_deref(),
            Some("foxglove.PoseInFrame")
        );
        assert_eq!(
            schema_of("/camera/wrist/image").as_deref(),
            Some("foxglove.RawImage")
        );
        assert_eq!(
            schema_of("/camera/wrist/calibration").as_deref(),
            Some("foxglove.CameraCalibration")
        );
        assert_eq!(schema_of(topic::STEP).as_deref(), Some("tandem.Step"));
        assert_eq!(file.message_count(topic::STEP), u64::from(N));
        let (start, end) = file.time_range().expect("messages");
        assert_eq!((start, end), (common::START_NS, stamp(N - 1)));
        let total: u64 = topics.iter().map(|t| t.messages).sum();
        // One more: `/robot_description`; and a derived label per step.
        assert_eq!(
            total,
            common::messages(N).iter().map(count_messages).sum::<u64>() + 1 + u64::from(N)
        );
        let labels = file.labels().expect("labels");
        assert_eq!(labels.len(), N as usize);
        assert!(labels.iter().enumerate().all(|(i, l)| l.step == i as u32));
        assert_eq!(file.labels_rule.map(|(_, revision)| revision), Some(1));
    }
}

fn count_messages(m: &EpisodeMessage) -> u64 {
    match m {
        EpisodeMessage::Step(_) => 4,
        _ => 1,
    }
}

#[test]
fn json_topics_carry_a_json_schema_and_the_episode_its_version() {
    let dir = tempfile::tempdir().expect("tempdir");
    let finished = common::write_episode(dir.path(), "ep", 5, &WriteConfig::default());
    let file = EpisodeFile::open(&finished.path).expect("open");
    for channel in file.summary().channels.values() {
        let schema = channel.schema.as_ref().expect("every channel has a schema");
        match channel.message_encoding.as_str() {
            "json" => {
                assert_eq!(schema.encoding, "jsonschema", "{}", channel.topic);
                let parsed: serde_json::Value =
                    serde_json::from_slice(&schema.data).expect("schema is JSON");
                assert_eq!(parsed["type"], "object", "{}", channel.topic);
            }
            "protobuf" => {
                assert_eq!(schema.encoding, "protobuf");
                assert!(schema.name.starts_with("foxglove."), "{}", schema.name);
            }
            other => panic!("unexpected encoding {other}"),
        }
    }
    let steps_schema = file
        .summary()
        .channels
        .values()
        .find(|c| c.topic == topic::STEP)
        .and_then(|c| c.schema.clone())
        .expect("step schema");
    let schema: serde_json::Value = serde_json::from_slice(&steps_schema.data).expect("json");
    for field in [
        "step",
        "t",
        "obs_state",
        "action",
        "action_source",
        "policy_action",
        "human_action",
        "reward",
        "phase",
        "intervention",
        "done",
    ] {
        assert!(
            schema["properties"].get(field).is_some(),
            "schema lacks {field}"
        );
    }
    // The version as written in the file, not as the reader would write it.
    let bytes = std::fs::read(&finished.path).expect("read");
    let index = file
        .summary()
        .metadata_indexes
        .iter()
        .find(|m| m.name == "episode")
        .expect("episode record indexed");
    let raw = mcap::read::metadata(&bytes, index).expect("metadata");
    assert_eq!(raw.metadata["schema_version"], SCHEMA_VERSION);
}

/// Mean absolute difference of two images' bytes.
fn difference(a: &[u8], b: &[u8]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| f64::from(x.abs_diff(*y)))
        .sum::<f64>()
        / a.len() as f64
}

#[test]
fn an_h264_stream_is_sought_from_its_keyframes_and_read_in_order() {
    let dir = tempfile::tempdir().expect("tempdir");
    let config = WriteConfig {
        chunk_size: 4 << 10,
        video: VideoCodec::H264 {
            qp: 10,
            keyframe_interval: Some(7),
        },
        ..WriteConfig::default()
    };
    let finished = common::write_episode(dir.path(), "ep", N, &config);
    let file = EpisodeFile::open(&finished.path).expect("open");
    let topics: Vec<(String, String)> = file
        .topics()
        .into_iter()
        .map(|t| (t.topic, t.schema))
        .collect();
    assert!(topics.contains(&(
        topic::camera_video("overhead"),
        "foxglove.CompressedVideo".to_string()
    )));
    assert!(
        !topics
            .iter()
            .any(|(t, _)| *t == topic::camera_image("overhead"))
    );
    // Depth stays lossless.
    assert!(topics.contains(&(
        topic::camera_depth(common::CAMERAS[0]),
        "foxglove.RawImage".to_string()
    )));
    let depth = file
        .image_near(common::CAMERAS[0], ImageKind::Depth, 0.5)
        .expect("read")
        .expect("a depth image");
    assert_eq!(
        (depth.image.encoding.as_str(), depth.image.step),
        ("16UC1", 32 * 2)
    );
    // Every frame, sought alone (from the keyframe before it), is its own image.
    for want in [0, 1, 6, 7, 8, 13, 19, N - 1] {
        let t = f64::from(want + 1) * 0.05;
        let found = file
            .image_near("overhead", ImageKind::Color, t)
            .expect("read")
            .expect("an image");
        assert_eq!(found.step, want);
        assert_eq!(
            (
                found.image.width,
                found.image.height,
                found.image.encoding.as_str()
            ),
            (32, 18, "rgb8")
        );
        let own = difference(
            &found.image.data,
            &common::image(1, want, ImageKind::Color).data,
        );
        let other = difference(
            &found.image.data,
            &common::image(1, want + 1, ImageKind::Color).data,
        );
        assert!(
            own < other / 2.0,
            "step {want}: {own:.1} from its frame, {other:.1} from the next"
        );
    }
    // Read in order, through one decoder: every frame, in order.
    let mut steps = Vec::new();
    file.for_each_image("overhead", ImageKind::Color, |image| {
        steps.push(image.step);
        std::ops::ControlFlow::Continue(())
    })
    .expect("read");
    assert_eq!(steps, (0..N).collect::<Vec<_>>());
}

#[test]
fn the_image_nearest_a_time_is_found_through_the_index() {
    let dir = tempfile::tempdir().expect("tempdir");
    let config = WriteConfig {
        chunk_size: 4 << 10,
        video: VideoCodec::Raw,
        ..WriteConfig::default()
    };
    let finished = common::write_episode(dir.path(), "ep", N, &config);
    let file = EpisodeFile::open(&finished.path).expect("open");
    assert!(
        file.summary().chunk_indexes.len() > 10,
        "many chunks to seek among"
    );
    // Images are at t = (i + 1) * 0.05.
    for (t, want) in [
        (0.0, 0),
        (0.05, 0),
        (0.074, 0),
        (0.076, 1),
        (1.0, 19),
        (99.0, N - 1),
    ] {
        let found = file
            .image_near("overhead", ImageKind::Color, t)
            .expect("read")
            .expect("an image");
        assert_eq!(found.step, want, "nearest to t={t}");
        let mut image = found.image;
        image.timestamp = None;
        assert_eq!(image, common::image(1, want, ImageKind::Color));
        assert!((found.t - f64::from(want + 1) * 0.05).abs() < 1e-9);
    }
    assert!(
        file.image_near("nosuch", ImageKind::Color, 0.5)
            .expect("read")
            .is_none()
    );
}

#[test]
fn an_existing_episode_is_never_overwritten() {
    let dir = tempfile::tempdir().expect("tempdir");
    let first = common::write_episode(dir.path(), "ep", 3, &WriteConfig::default());
    let before = std::fs::read(&first.path).expect("read");
    let again = tandem_episode::EpisodeWriter::create(
        dir.path(),
        &common::info("ep"),
        None,
        &WriteConfig::default(),
    );
    let error = again.err().expect("refused").to_string();
    assert!(
        error.contains("ep.mcap") && error.contains("already exists"),
        "{error}"
    );
    assert_eq!(std::fs::read(&first.path).expect("read"), before);
}
