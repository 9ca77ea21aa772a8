//! Every protocol end to end, headless: the scripted operators run an episode through the
//! step engine, it is recorded, and the file read back says what the protocol promises.

#![expect(
    clippy::expect_used,
    reason = "a test stops at the first thing that is not as it should be"
)]

use tandem_episode::{ActionSource, EpisodeFile, EventKind, StepClass};
use tandem_protocols::protocol::ProtocolKind;
use tandem_sim::task::TaskKind;

fn recorded(task: TaskKind, protocol: ProtocolKind, seed: u64) -> (tempfile::TempDir, EpisodeFile) {
    let dir = tempfile::tempdir().expect("tempdir");
    let episode = tests::record(dir.path(), task, protocol, seed);
    let file = EpisodeFile::open(&episode.file.path).expect("the episode opens");
    (dir, file)
}

/// The phases of the steps in order, each once.
fn phase_sequence(phases: impl Iterator<Item = String>) -> Vec<String> {
    let mut sequence: Vec<String> = Vec::new();
    for phase in phases {
        if sequence.last() != Some(&phase) {
            sequence.push(phase);
        }
    }
    sequence
}

fn vbt_episode_is_complete_and_in_order(task: TaskKind) {
    let (_dir, file) = recorded(task, ProtocolKind::Vbt, 0);
    let steps = file.steps().expect("steps");
    let checks = &file.outcome.checks;
    assert_eq!(checks["vbt_valid"], "true", "{task:?}: {checks:?}");
    assert!(file.outcome.success);
    assert_eq!(
        phase_sequence(steps.iter().map(|s| s.phase.clone())),
        ["fail", "recover", "succeed"]
    );
    // The near miss was measured, and it was near.
    let near: f32 = checks["near_miss_m"].parse().expect("a distance");
    let threshold: f32 = file.info.protocol_params["near_miss_threshold_m"]
        .parse()
        .expect("a threshold");
    assert!(
        near <= threshold,
        "{task:?}: the scripted miss is {near} m away"
    );
    assert_eq!(checks["near_miss_ok"], "true");
    // Rewards: -0.01 on every step, +1 on the last.
    let n = steps.len() as f64;
    let total: f64 = steps.iter().map(|s| f64::from(s.reward)).sum();
    assert!(
        (total - (1.0 - 0.01 * (n - 1.0))).abs() < 1e-3,
        "{task:?}: reward sum {total} over {n} steps"
    );
    assert_eq!(steps.last().map(|s| s.reward), Some(1.0));
    // Each boundary is an event, and the phases' step ranges are in the outcome.
    let events = file.events().expect("events");
    for phase in ["recover", "succeed"] {
        assert!(
            events
                .iter()
                .any(|e| e.kind == EventKind::PhaseChange && e.phase.as_deref() == Some(phase)),
            "{task:?}: no phase change to {phase}"
        );
        assert!(checks.contains_key(&format!("phase_{phase}_steps")));
    }
    // A person drove every step: all of them are interventions by the labelling rule.
    assert!(steps.iter().all(|s| s.action_source == ActionSource::Human));
    let labels = file.labels().expect("labels");
    assert_eq!(labels.len(), steps.len());
    assert!(labels.iter().all(|l| l.class == StepClass::Intervention));
    assert_eq!(file.info.protocol, "vbt");
    assert_eq!(file.info.protocol_params["max_steps"], "1200");
}

#[test]
fn a_scripted_vbt_episode_of_lift_fails_recovers_and_succeeds() {
    vbt_episode_is_complete_and_in_order(TaskKind::Lift);
}

#[test]
fn a_scripted_vbt_episode_of_door_fails_recovers_and_succeeds() {
    vbt_episode_is_complete_and_in_order(TaskKind::Door);
}

fn hg_dagger_episode_is_corrected(task: TaskKind, seed: u64) {
    let (_dir, file) = recorded(task, ProtocolKind::HgDagger, seed);
    let steps = file.steps().expect("steps");
    assert!(
        file.outcome.success,
        "{task:?}: the corrected policy succeeds: {:?}",
        file.outcome
    );
    assert!(file.outcome.num_interventions >= 1);
    for step in &steps {
        assert_eq!(
            step.intervention,
            step.action_source == ActionSource::Human,
            "{task:?} step {}",
            step.step
        );
        assert!(step.policy_action.is_some(), "the policy runs every step");
        if step.intervention {
            assert_eq!(step.human_action.as_ref(), Some(&step.action));
        } else {
            assert_eq!(step.policy_action.as_ref(), Some(&step.action));
        }
    }
    // The human handed back: the policy drove again after the correction.
    let first_takeover = steps
        .iter()
        .position(|s| s.intervention)
        .expect("a takeover");
    let handed_back = steps[first_takeover..]
        .iter()
        .any(|s| s.action_source == ActionSource::Policy);
    assert!(handed_back, "{task:?}: control came back to the policy");
    let events = file.events().expect("events");
    let count = |kind: EventKind| events.iter().filter(|e| e.kind == kind).count() as u32;
    assert_eq!(count(EventKind::Takeover), file.outcome.num_interventions);
    assert!(count(EventKind::HandBack) >= 1);
    // The steps before each takeover are labelled failure; the takeovers interventions.
    let labels = file.labels().expect("labels");
    assert_eq!(labels[first_takeover].class, StepClass::Intervention);
    assert_eq!(labels[first_takeover - 1].class, StepClass::Failure);
    assert!(
        labels.iter().any(|l| l.class == StepClass::Normal),
        "policy steps away from the takeover stay normal"
    );
    assert_eq!(file.info.protocol, "hg_dagger");
    assert_eq!(file.info.policy["name"], "expert");
    assert!(
        !file.info.policy["inject"].is_empty(),
        "{:?}",
        file.info.policy
    );
    assert_eq!(file.info.operator, "scripted_corrector");
    let ratio: f64 = file.outcome.checks["intervention_ratio"]
        .parse()
        .expect("a ratio");
    // α is the human's share of the driven steps (issue 27 found human ÷ policy).
    let human = steps
        .iter()
        .filter(|s| s.action_source == ActionSource::Human)
        .count();
    let policy = steps
        .iter()
        .filter(|s| s.action_source == ActionSource::Policy)
        .count();
    let share = human as f64 / (human + policy) as f64;
    assert!(ratio > 0.0 && ratio < 1.0, "{ratio}");
    assert!(
        (ratio - share).abs() < 1e-3,
        "α {ratio}, human share {share}"
    );
}

#[test]
fn a_scripted_human_corrects_the_failing_policy_on_lift() {
    hg_dagger_episode_is_corrected(TaskKind::Lift, 0);
}

#[test]
fn a_scripted_human_corrects_the_failing_policy_on_door() {
    hg_dagger_episode_is_corrected(TaskKind::Door, 0);
}

#[test]
fn labelling_records_the_humans_commands_without_executing_them() {
    let (_dir, file) = recorded(TaskKind::Lift, ProtocolKind::DaggerLabel, 1);
    let steps = file.steps().expect("steps");
    assert!(!steps.is_empty());
    for step in &steps {
        assert!(!step.intervention, "the human never takes control");
        assert_eq!(step.action_source, ActionSource::Policy);
        assert_eq!(step.policy_action.as_ref(), Some(&step.action));
        assert!(step.human_action.is_some(), "every step carries the label");
    }
    // The labels differ from what was executed somewhere: the policy fails, the human would
    // not have.
    assert!(
        steps
            .iter()
            .any(|s| s.human_action.as_ref() != Some(&s.action))
    );
    assert!(!file.outcome.success, "the uncorrected policy fails");
    assert_eq!(file.outcome.num_interventions, 0);
    let labels = file.labels().expect("labels");
    assert!(
        labels
            .iter()
            .rev()
            .take(15)
            .all(|l| l.class == StepClass::Failure),
        "the last steps of a failed episode are failure"
    );
}

#[test]
fn a_protocol_does_not_inherit_the_speed_limit_of_the_one_before() {
    let mut engine = tests::engine(TaskKind::Lift, ProtocolKind::Vbt, 0);
    let vbt = engine.env().arm().params.max_translation_per_step;
    let operators = tandem_protocols::operator::Operators::for_protocol(
        ProtocolKind::Demo,
        tandem_protocols::operator::OperatorChoice::Expert,
        engine.env(),
        None,
        &tandem_protocols::operator::PolicyConfig {
            noise: None,
            inject: None,
        },
    )
    .expect("operators");
    engine
        .set_protocol(ProtocolKind::Demo.build(), operators)
        .expect("switch");
    let demo = engine.env().arm().params.max_translation_per_step;
    assert!(
        vbt < demo,
        "VBT's {vbt} m per step stayed after the switch: {demo}"
    );
    assert_eq!(
        demo,
        tandem_sim::control::IkParams::default().max_translation_per_step
    );
}
