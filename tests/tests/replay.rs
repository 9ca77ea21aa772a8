//! The determinism check end to end: expert episodes of every protocol and both tasks replay
//! from their seed to the recorded poses; a file whose actions were altered does not.

use tandem_episode::{EpisodeFile, LabelEdit, Listing, WriteConfig, relabel};
use tandem_protocols::dataset::Dataset;
use tandem_protocols::protocol::ProtocolKind;
use tandem_protocols::recorder::{EpisodeRecorder, suggested_label};
use tandem_protocols::replay::{POSITION_TOLERANCE_M, check_and_record, replay_check};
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
            record.action[2] += 0.1;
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
