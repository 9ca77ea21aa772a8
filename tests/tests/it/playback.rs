//! Replaying a recorded episode from its file: the scene is posed by the recorded `/tf` at
//! every step, the timeline's spans and markers are the file's phases, interventions and
//! events, and the player moves through them.

use tandem_episode::EventKind;
use tandem_protocols::protocol::ProtocolKind;
use tandem_session::playback::Playback;
use tandem_sim::description::Shape;
use tandem_sim::task::TaskKind;

#[test]
fn a_replay_poses_the_scene_as_recorded_and_marks_the_episode_s_events() {
    let dir = tempfile::tempdir().expect("tempdir");
    let recorded = tests::record(dir.path(), TaskKind::Lift, ProtocolKind::Vbt, 1);
    let playback = Playback::open(&recorded.file.path).expect("opens");
    assert_eq!(playback.len() as u32, recorded.summary.steps);

    // The cube is drawn where /tf has it: on the table at the start, lifted at the end.
    let cube_at = |index: usize| {
        let pose = playback.frame_pose("cube", index).expect("cube frame");
        let visuals = playback.visuals(index);
        let cube = visuals
            .iter()
            .find(|v| matches!(v.shape, Shape::Box { half_extents } if half_extents == tandem_sim::Vector::splat(0.025)))
            .expect("a cube visual");
        let off = (cube.pose.translation - pose.translation).length();
        assert!(off < 1e-5, "{off} {:?} {:?}", cube.pose, pose);
        pose.translation
    };
    let last = playback.len() - 1;
    assert!(
        cube_at(last).z - cube_at(0).z > 0.03,
        "VBT ends with the cube lifted"
    );
    // The robot moves with its recorded links: the hand's visuals follow the tool.
    let moved = |index: usize| playback.tcp(index).expect("tcp").translation;
    assert!((moved(last) - moved(0)).length() > 0.05);
    let (start, middle) = (playback.visuals(0), playback.visuals(last / 2));
    let moving = start
        .iter()
        .zip(&middle)
        .filter(|(a, b)| (a.pose.translation - b.pose.translation).length() > 0.01)
        .count();
    assert!(moving >= 5, "{moving} visuals moved");

    // VBT's deliberate failure is a marker, and its phases are spans covering every step.
    let failure = playback
        .markers
        .iter()
        .find(|m| m.kind == EventKind::Failure)
        .expect("a failure marker");
    assert!(failure.index > 0 && failure.index < last);
    assert_eq!(
        playback.next_marker(0).map(|m| m.index),
        Some(playback.markers[0].index)
    );
    assert_eq!(
        playback.previous_marker(last).map(|m| m.index),
        playback.markers.last().map(|m| m.index)
    );
    let names: Vec<&str> = playback.phases.iter().map(|s| s.label.as_str()).collect();
    assert!(names.len() >= 3, "{names:?}");
    assert_eq!(playback.phases[0].start, 0);
    assert_eq!(
        playback.phases.last().map(|s| s.end as usize + 1),
        Some(playback.len())
    );
    for pair in playback.phases.windows(2) {
        assert_eq!(pair[0].end + 1, pair[1].start);
    }
    assert_eq!(playback.gripper_widths().len(), playback.len());
    assert!(!playback.joint_names.is_empty());
}

#[test]
fn a_correction_episode_s_interventions_are_spans_and_its_takeovers_markers() {
    let dir = tempfile::tempdir().expect("tempdir");
    let recorded = tests::record(dir.path(), TaskKind::Door, ProtocolKind::HgDagger, 2);
    let playback = Playback::open(&recorded.file.path).expect("opens");
    assert!(!playback.interventions.is_empty());
    for span in &playback.interventions {
        assert!(
            playback.steps[span.start as usize..=span.end as usize]
                .iter()
                .all(|s| s.intervention)
        );
    }
    let takeovers = playback
        .markers
        .iter()
        .filter(|m| m.kind == EventKind::Takeover)
        .count();
    assert_eq!(takeovers, playback.interventions.len());
    // The door and its lever are posed by their frames.
    assert!(playback.frame_pose("door", 0).is_some() && playback.frame_pose("lever", 0).is_some());
}

#[test]
fn a_file_that_is_not_an_episode_is_an_error_naming_it() {
    let dir = tempfile::tempdir().expect("tempdir");
    let path = dir.path().join("broken.mcap");
    std::fs::write(&path, b"not mcap").expect("write");
    let error = Playback::open(&path).err().expect("an error").to_string();
    assert!(error.contains("broken.mcap"), "{error}");
}

#[test]
fn the_image_reader_reads_every_camera_at_the_step_asked_for_on_its_thread() {
    use tandem_episode::WriteConfig;
    use tandem_protocols::camera_feed::TestPatternFeed;
    use tandem_session::dataset::Dataset;
    use tandem_session::headless::record_episode;

    let dir = tempfile::tempdir().expect("tempdir");
    let mut engine = tests::engine(TaskKind::Lift, ProtocolKind::Demo, 0)
        .with_cameras(Some(Box::new(TestPatternFeed)));
    let (dataset, _) = Dataset::open(dir.path(), "lift", "demo").expect("dataset");
    let recorded =
        record_episode(&mut engine, &dataset, &WriteConfig::default(), |_, _| {}).expect("records");
    let playback = Playback::open(&recorded.file.path).expect("opens");
    assert_eq!(playback.cameras().len(), 2);
    let reader = playback.image_reader().expect("starts");
    // Asked faster than it reads: the newest ask is answered.
    for index in [3, 10, 25] {
        reader.request(index);
    }
    let read = (0..2000)
        .find_map(|_| {
            std::thread::sleep(std::time::Duration::from_millis(2));
            reader.take().filter(|r| r.index == 25)
        })
        .expect("the images at step index 25");
    assert_eq!(read.images.len(), 2);
    for (camera, image) in &read.images {
        let image = image.as_ref().expect("reads").as_ref().expect("an image");
        assert_eq!(image.step, playback.steps[25].step, "{camera}");
    }
}
