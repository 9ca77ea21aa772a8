//! Rewinding while recording: the take before the rewind is closed as `abort` (reason
//! `rewound`) and goes to the trash; the rewound take goes on as an episode of its own whose
//! file holds the parent's steps before the rewind point, then its own, as one trajectory
//! from its reset that replays from its seed, and that Python reads as such.

use std::path::Path;

use tandem_episode::{Branch, EpisodeFile, EventKind, Termination, WriteConfig, trash};
use tandem_protocols::camera_feed::TestPatternFeed;
use tandem_protocols::protocol::ProtocolKind;
use tandem_protocols::recorder::suggested_label;
use tandem_session::dataset::Dataset;
use tandem_session::verify::replay_check;
use tandem_session::{REWOUND, Session, SessionRequest, SessionState};
use tandem_sim::rollout::Ending;
use tandem_sim::task::TaskKind;

#[test]
fn a_take_rewound_while_recording_becomes_a_branch_holding_its_parent_s_steps() {
    let dir = tempfile::tempdir().expect("tempdir");
    let data = dir.path().join("data");
    let engine = tests::engine(TaskKind::Lift, ProtocolKind::Demo, 0)
        .with_cameras(Some(Box::new(TestPatternFeed)));
    let (dataset, _) = Dataset::open(&data, "lift", "demo").expect("dataset");
    let mut session = Session::new(engine, dataset, WriteConfig::default());
    session.handle(SessionRequest::StartRecording);
    for _ in 0..60 {
        session.step();
    }
    // One second at 20 Hz: back to step 40, recording on.
    session.handle(SessionRequest::Rewind(1.0));
    assert!(
        matches!(session.state(), SessionState::Recording { steps: 40, .. }),
        "{:?}",
        session.state()
    );
    assert_eq!(session.env().step_index(), 40);
    // The take goes on while the parent's steps are copied; the parent goes to the trash
    // once they are.
    let mut notices = Vec::new();
    for _ in 0..200 {
        notices.extend(session.take_notices());
        if notices.iter().any(|n| n.text.contains("is in the trash")) {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
        session.step();
    }
    assert!(
        notices.iter().any(|n| n.text.contains("is in the trash")),
        "{notices:?}"
    );

    // The parent: closed as abort / rewound after its 60 steps, in the trash.
    let trashed = trash::trashed(&data);
    assert_eq!(trashed.len(), 1, "{trashed:?}");
    let parent = EpisodeFile::open(&trashed[0]).expect("the parent opens");
    assert_eq!(parent.outcome.termination, Termination::Abort);
    assert_eq!(parent.outcome.failure_reason, REWOUND);
    assert_eq!(parent.outcome.num_steps, 60);
    let last_event = parent.events().expect("events").pop().expect("an event");
    assert_eq!(last_event.kind, EventKind::Rewind);

    // The take goes on to the task's end and is kept.
    for _ in 0..3000 {
        if matches!(session.state(), SessionState::Review { .. }) {
            break;
        }
        session.step();
    }
    let part = match session.state() {
        SessionState::Review { part, .. } => part.clone(),
        other => panic!("not in review: {other:?}"),
    };
    session.handle(SessionRequest::Keep {
        part,
        label: suggested_label(Ending::Success, "tester"),
    });
    let branch_path = session.saved()[0].path.clone();
    // Its determinism check, run beside the session, passes.
    let mut notices = Vec::new();
    for _ in 0..2000 {
        notices.extend(session.take_notices());
        if notices.iter().any(|n| n.text.contains("replays exactly")) {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
        session.step();
    }
    assert!(
        notices.iter().any(|n| n.text.contains("replays exactly")),
        "{notices:?}"
    );
    let branch = EpisodeFile::open(&branch_path).expect("the branch opens");
    assert_eq!(
        branch.info.branch,
        Some(Branch {
            of: parent.info.episode_id.clone(),
            step: 40
        })
    );
    assert_eq!(branch.info.start_time_ns, parent.info.start_time_ns);
    assert_ne!(branch.info.episode_id, parent.info.episode_id);

    // One linear trajectory: the parent's first 40 steps, then its own, numbered on.
    let (own, theirs) = (
        branch.steps().expect("steps"),
        parent.steps().expect("steps"),
    );
    assert!(own.len() > 45, "{} steps", own.len());
    assert_eq!(own[..40], theirs[..40]);
    assert_ne!(own[40..45], theirs[40..45], "the branch's own steps");
    for (i, step) in own.iter().enumerate() {
        assert_eq!(step.step as usize, i);
    }
    assert_eq!(branch.outcome.num_steps as usize, own.len());
    for camera in &branch.info.cameras {
        frames_are_the_parents_then_its_own(&parent, &branch, camera, own.len());
    }
    let marks: Vec<u32> = branch
        .events()
        .expect("events")
        .iter()
        .filter(|e| e.kind == EventKind::Rewind)
        .map(|e| e.step)
        .collect();
    assert_eq!(marks, vec![40]);

    // It replays from its seed to its recorded poses: a faithful single trajectory.
    let check = replay_check(&branch_path).expect("replays");
    assert!(check.passed, "{check:?}");

    python_reads_it_as_a_branch(&branch_path, &parent.info.episode_id);
}

/// The Python example reads the branch and finds it linear (CI sets TANDEM_REQUIRE_PYTHON,
/// so a missing Python fails there; elsewhere it is said and skipped).
fn python_reads_it_as_a_branch(path: &Path, parent: &str) {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("../examples/python/read_episode.py");
    let run = std::process::Command::new("python3")
        .arg(&script)
        .arg(path)
        .output();
    let required = std::env::var_os("TANDEM_REQUIRE_PYTHON").is_some();
    let output = match run {
        Ok(output)
            if !required
                && String::from_utf8_lossy(&output.stderr).contains("ModuleNotFoundError") =>
        {
            eprintln!("skipping the Python check: the mcap packages are not installed");
            return;
        }
        Ok(output) => output,
        Err(e) if !required => {
            eprintln!("skipping the Python check: {e}");
            return;
        }
        Err(e) => panic!("python3: {e}"),
    };
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&output.stderr)
    );
    assert!(
        stdout.contains(&format!("branch of {parent} at step 40")),
        "{stdout}"
    );
}

#[test]
fn a_branch_whose_parent_lacks_the_steps_fails_and_can_still_be_discarded() {
    use tandem_protocols::recorder::EpisodeRecorder;
    let dir = tempfile::tempdir().expect("tempdir");
    let parent = tests::record(dir.path(), TaskKind::Lift, ProtocolKind::Demo, 0);
    let engine = tests::engine(TaskKind::Lift, ProtocolKind::Demo, 0);
    let (dataset, _) = Dataset::open(dir.path(), "lift", "demo").expect("dataset");
    let mut info = dataset.episode_info(&engine, Vec::new());
    info.episode_id.push_str("-branch");
    // Branched at a step the parent never reached.
    info.branch = Some(Branch {
        of: "parent".into(),
        step: parent.summary.steps + 100,
    });
    let mut recorder = EpisodeRecorder::branch(
        &parent.file.path,
        dir.path(),
        &info,
        engine.env(),
        &[],
        &WriteConfig::default(),
        String::new(),
    )
    .expect("starts");
    let part = recorder.part_path().to_path_buf();
    let error = recorder.wait_for_prefix().expect_err("the copy fails");
    assert!(error.to_string().contains("steps before step"), "{error}");
    assert!(recorder.prefix_copied().is_some_and(|r| r.is_err()));
    recorder.discard().expect("discarded");
    assert!(!part.exists(), "the branch's part file is removed");
    assert!(parent.file.path.exists(), "the parent is untouched");
}

/// A branch's H.264 frames of `camera` (the default storage): the parent's before step 40 as
/// they were encoded, then its own from a keyframe, one per step, all decoding.
#[expect(
    clippy::expect_used,
    reason = "a test helper stops at the first thing amiss"
)]
fn frames_are_the_parents_then_its_own(
    parent: &EpisodeFile,
    branch: &EpisodeFile,
    camera: &str,
    steps: usize,
) {
    let mine = branch
        .video_frames(camera)
        .expect("frames")
        .expect("an H.264 stream");
    let parents = parent
        .video_frames(camera)
        .expect("frames")
        .expect("an H.264 stream");
    assert_eq!(mine.len(), steps, "{camera}");
    assert_eq!(mine[..40], parents[..40], "{camera}");
    assert!(
        tandem_episode::h264::is_keyframe(&mine[40].annex_b),
        "{camera}: the branch's own frames start at a keyframe"
    );
    let mut decoded = 0;
    branch
        .for_each_image(camera, tandem_episode::ImageKind::Color, |_| {
            decoded += 1;
            std::ops::ControlFlow::Continue(())
        })
        .expect("the branch's stream decodes");
    assert_eq!(decoded, steps, "{camera}");
}
