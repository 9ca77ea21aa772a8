//! The determinism check end to end: expert episodes of every protocol and both tasks replay
//! from their seed to the recorded poses; a file whose actions were altered does not; an
//! episode continued from one of its steps by a policy replays to it, then the policy drives.

use tandem_episode::{EpisodeFile, LabelEdit, Listing, WriteConfig, relabel};
use tandem_policy::PolicyChoice;
use tandem_policy::fit::{FitConfig, fit_folders};
use tandem_protocols::protocol::ProtocolKind;
use tandem_protocols::recorder::{EpisodeRecorder, suggested_label};
use tandem_session::SessionSpec;
use tandem_session::dataset::Dataset;
use tandem_session::unassisted::policy_alone_from;
use tandem_session::verify::{POSITION_TOLERANCE_M, check_and_record, replay_check};
use tandem_sim::rollout::Ending;
use tandem_sim::task::TaskKind;

#[test]
fn recorded_episodes_replay_to_their_poses_and_an_altered_one_does_not() {
    let dir = tempfile::tempdir().expect("tempdir");
    for (task, protocol, seed) in [
        (TaskKind::Lift, ProtocolKind::Demo, 0),
        (TaskKind::Lift, ProtocolKind::Vbt, 1),
        (TaskKind::Lift, ProtocolKind::HgDagger, 2),
        (TaskKind::Door, ProtocolKind::Demo, 3),
    ] {
        let recorded = tests::record(dir.path(), task, protocol, seed);
        let check = replay_check(&recorded.file.path).expect("replays");
        assert!(
            check.passed && check.steps == recorded.summary.steps,
            "{task:?} {protocol:?}: {check:?}"
        );
    }

    // The same demo, but step 20's recorded action is not the one that ran.
    let (dataset, _) = Dataset::open(dir.path(), "lift", "demo").expect("dataset");
    let mut engine = tests::engine(TaskKind::Lift, ProtocolKind::Demo, 0);
    let info = dataset.episode_info(&engine, Vec::new());
    let mut recorder = EpisodeRecorder::start(
        dir.path(),
        &info,
        engine.env(),
        &[],
        &WriteConfig::default(),
    )
    .expect("start");
    let ending = loop {
        let mut record = engine.step(None).record.expect("a step");
        if record.step == 20 {
            record.action.linear[2] += 0.1;
        }
        recorder.record(engine.env(), &record).expect("record");
        if let Some(ending) = record.ending {
            break ending;
        }
    };
    let file = recorder
        .finish(suggested_label(ending, "task"), engine.checks())
        .expect("finish");
    let check = check_and_record(&file.path).expect("replays");
    assert!(!check.passed, "{check:?}");
    assert!(check.worst_step >= 20 && check.max_position_error_m > POSITION_TOLERANCE_M);
    // The verdict is in the file and in the listing, and a relabel keeps it.
    relabel(
        &file.path,
        &LabelEdit {
            success: Some(false),
            labeler: "tester".into(),
            ..LabelEdit::default()
        },
    )
    .expect("relabel");
    let read = EpisodeFile::open(&file.path).expect("opens");
    assert_eq!(read.replay_check, Some(check));
    let listing = Listing::read(dir.path()).expect("list");
    let verdicts: Vec<Option<bool>> = listing.episodes().map(|r| r.replay_passed).collect();
    assert_eq!(
        verdicts.iter().filter(|v| **v == Some(false)).count(),
        1,
        "{verdicts:?}"
    );
}

#[test]
fn an_operator_s_robot_replays_from_its_urdf_and_the_profile_recorded_with_it() {
    use tandem_protocols::engine::Engine;
    use tandem_protocols::operator::{OperatorChoice, Operators, PolicyConfig};
    use tandem_session::headless::record_episode;
    use tandem_session::playback::Playback;
    use tandem_session::verify::ReplayError;
    use tandem_sim::env::{Env, RobotChoice};

    let dir = tempfile::tempdir().expect("tempdir");
    // The built-in arm's URDF as an operator's own robot (its profile inferred), with a mesh
    // visual beside it.
    let text = std::fs::read_to_string(tandem_sim::assets::BuiltinRobot::Arm7.urdf_path())
        .expect("the arm's URDF");
    let base = text
        .split("<link name=\"")
        .nth(1)
        .and_then(|rest| rest.split('"').next())
        .expect("a first link")
        .to_string();
    let marker = format!(
        r#"<link name="marker"><visual><geometry><mesh filename="marker.obj"/></geometry></visual></link>
<joint name="marker_joint" type="fixed"><parent link="{base}"/><child link="marker"/></joint></robot>"#
    );
    let urdf = dir.path().join("my_arm.urdf");
    std::fs::write(&urdf, text.replace("</robot>", &marker)).expect("write");
    let mesh = dir.path().join("marker.obj");
    std::fs::write(&mesh, "v 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nf 1 2 3\n").expect("write");

    let env = Env::for_choice(TaskKind::Lift, &RobotChoice::urdf(&urdf), 5).expect("drives lift");
    let policy = PolicyConfig {
        noise: None,
        inject: None,
    };
    let operators = Operators::for_protocol(
        ProtocolKind::Demo,
        OperatorChoice::Expert,
        &env,
        None,
        &policy,
    )
    .expect("the expert drives it");
    let mut engine = Engine::new(env, ProtocolKind::Demo.build(), operators);
    let data = dir.path().join("data");
    let (dataset, _) = Dataset::open(&data, "lift", "demo").expect("dataset");
    let recorded =
        record_episode(&mut engine, &dataset, &WriteConfig::default(), |_, _| {}).expect("records");
    let path = recorded.file.path.clone();

    let file = EpisodeFile::open(&path).expect("opens");
    let source = urdf.canonicalize().expect("canonical");
    assert_eq!(file.info.robot_source, Some(source.display().to_string()));
    let attached = file.robot_file().expect("reads").expect("attached");
    assert!(
        attached
            .profile
            .as_deref()
            .is_some_and(|p| p.contains("tcp_link")),
        "{:?}",
        attached.profile
    );
    let check = replay_check(&path).expect("replays");
    assert!(
        check.passed && check.steps == recorded.summary.steps,
        "{check:?}"
    );
    let playback = Playback::open(&path).expect("opens for replay");
    assert!(playback.frame_pose("marker", 0).is_some());

    // Its mesh moved away: the replay says which file it looked for.
    std::fs::remove_file(&mesh).expect("remove");
    match replay_check(&path) {
        Err(ReplayError::NotReplayable { why, .. }) => {
            assert!(why.contains("marker.obj"), "{why}")
        }
        other => panic!("{other:?}"),
    }
}

/// A recorded episode continued by other hands from one of its steps
/// (`unassisted::policy_alone_from`, how `tandem dagger` tells a needed help request from one
/// that was not): replayed through the step engine to its last step, it ends as recorded,
/// at the same step, whatever the policy; from its first step, a policy that has learnt
/// nothing drives it, and does not lift.
#[test]
fn a_recorded_episode_continued_from_a_step_replays_to_it_then_the_policy_drives() {
    let dir = tempfile::tempdir().expect("tempdir");
    let demos = dir.path().join("demos");
    let recorded = tests::record(&demos, TaskKind::Lift, ProtocolKind::Demo, 0);
    assert_eq!(recorded.summary.ending, Ending::Success);
    let untrained = dir.path().join("untrained.policy.json");
    let config = FitConfig {
        steps: 5,
        ..FitConfig::default()
    };
    fit_folders(&[demos], &untrained, &config, |_| {}).expect("fits");
    let spec = SessionSpec {
        policy: PolicyChoice::File(untrained),
        ..tests::spec(TaskKind::Lift, ProtocolKind::RobotGated, 0)
    };
    let path = &recorded.file.path;
    let replayed = policy_alone_from(&spec, path, recorded.summary.steps).expect("runs");
    assert_eq!(replayed.ending, Ending::Success);
    assert_eq!(replayed.steps, recorded.summary.steps);
    let alone = policy_alone_from(&spec, path, 0).expect("runs");
    assert_ne!(alone.ending, Ending::Success, "{alone:?}");
}
