//! The protocols' state machines under random operator events and task statuses (proptest):
//! VBT's phases never go out of order and a valid episode's rewards sum to 1 − 0.01·(n − 1);
//! `intervention` is true exactly while the human drives in HG-DAgger and never in
//! labelling; the derived labels' pre-intervention windows end at takeovers.

#![expect(
    clippy::expect_used,
    reason = "a test stops at the first thing that is not as it should be"
)]

use std::sync::OnceLock;

use proptest::prelude::*;
use tandem_command::TeleopCommand;
use tandem_episode::labels::{LabelRule, StepDriver, derive};
use tandem_episode::{ActionSource, EventKind, StepClass};
use tandem_protocols::operator::{OperatorAction, OperatorRequest};
use tandem_protocols::protocol::dagger_label::{DaggerLabel, DaggerLabelParams};
use tandem_protocols::protocol::hg_dagger::HgDagger;
use tandem_protocols::protocol::takeover::{TakeoverButton, TakeoverParams};
use tandem_protocols::protocol::vbt::{Vbt, VbtParams};
use tandem_protocols::protocol::{Proposals, Protocol, StepFacts};
use tandem_sim::env::{Env, EnvConfig};
use tandem_sim::rollout::EpisodeTracker;
use tandem_sim::task::{FailureReason, TaskKind, TaskStatus};

/// One environment for every case: the protocols only read it (the gripper is open).
fn env() -> &'static Env {
    static ENV: OnceLock<Env> = OnceLock::new();
    ENV.get_or_init(|| Env::new(EnvConfig::new(TaskKind::Lift, 0)).expect("lift builds"))
}

/// What the operators and the task do at one step.
#[derive(Clone, Debug)]
struct Moment {
    next_phase: bool,
    takeover_press: bool,
    takeover_held: bool,
    moving: bool,
    failure: Option<FailureReason>,
    success: bool,
}

fn moment() -> impl Strategy<Value = Moment> {
    (
        prop::bool::weighted(0.15),
        prop::bool::weighted(0.08),
        prop::bool::weighted(0.4),
        prop::bool::weighted(0.3),
        prop::option::weighted(
            0.06,
            prop::sample::select(vec![
                FailureReason::MissedGrasp,
                FailureReason::Dropped,
                FailureReason::KnockedOffTable,
            ]),
        ),
        prop::bool::weighted(0.03),
    )
        .prop_map(
            |(next_phase, takeover_press, takeover_held, moving, failure, success)| Moment {
                next_phase,
                takeover_press,
                takeover_held,
                moving,
                failure,
                success,
            },
        )
}

fn proposal(m: &Moment) -> OperatorAction {
    let mut requests = Vec::new();
    if m.next_phase {
        requests.push(OperatorRequest::NextPhase);
    }
    if m.takeover_press {
        requests.push(OperatorRequest::Takeover);
    }
    OperatorAction {
        command: TeleopCommand {
            linear: if m.moving { [0.1, 0.0, 0.0] } else { [0.0; 3] },
            ..TeleopCommand::default()
        },
        requests,
        takeover_held: m.takeover_held,
        hands_on: true,
        ..OperatorAction::default()
    }
}

/// One step as the engine sees it.
struct Stepped {
    source: ActionSource,
    intervention: bool,
    reward: f32,
    phase: String,
    events: Vec<EventKind>,
}

/// Runs `protocol` over `moments` the way the engine does: arbitrate, the task tracker,
/// judge; stops when the episode ends.
fn run(protocol: &mut dyn Protocol, moments: &[Moment], with_policy: bool) -> Vec<Stepped> {
    let env = env();
    protocol.reset(env);
    let policy = OperatorAction::default();
    let mut tracker = EpisodeTracker::default();
    let mut out = Vec::new();
    for (i, m) in moments.iter().enumerate() {
        let human = proposal(m);
        let arbitration = protocol.arbitrate(
            &Proposals {
                policy: with_policy.then_some(&policy),
                human: Some(&human),
            },
            env,
        );
        let status = TaskStatus {
            success: m.success,
            failure: m.failure,
        };
        let ending = tracker.observe(i as u32 + 1, status, false, moments.len() as u32);
        let judgement = protocol.judge(&StepFacts {
            env,
            step: i as u32,
            status,
            ending,
            source: arbitration.source,
            driver_phase: "",
        });
        let done = judgement.ending.is_some();
        out.push(Stepped {
            source: arbitration.source,
            intervention: arbitration.intervention,
            reward: judgement.reward,
            phase: judgement.phase,
            events: arbitration
                .events
                .iter()
                .chain(&judgement.events)
                .map(|(k, _)| *k)
                .collect(),
        });
        if done {
            break;
        }
    }
    out
}

fn phase_rank(phase: &str) -> u8 {
    match phase {
        "fail" => 0,
        "recover" => 1,
        "succeed" => 2,
        other => panic!("unknown VBT phase {other}"),
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]

    #[test]
    fn vbt_phases_never_go_out_of_order(moments in prop::collection::vec(moment(), 1..250)) {
        let mut vbt = Vbt::new(VbtParams::default());
        let steps = run(&mut vbt, &moments, false);
        let ranks: Vec<u8> = steps.iter().map(|s| phase_rank(&s.phase)).collect();
        prop_assert!(ranks.windows(2).all(|w| w[1] == w[0] || w[1] == w[0] + 1), "{ranks:?}");
        // Recover starts only after a recoverable failure was reported in the fail phase.
        if let Some(first_recover) = ranks.iter().position(|&r| r == 1) {
            let failed_before = moments[..first_recover]
                .iter()
                .any(|m| m.failure.is_some_and(|f| !f.is_terminal()));
            prop_assert!(failed_before);
        }
        prop_assert!(steps.iter().all(|s| s.source == ActionSource::Human && !s.intervention));
        let checks = vbt.checks();
        let n = steps.len() as f64;
        let total: f64 = steps.iter().map(|s| f64::from(s.reward)).sum();
        if checks["vbt_valid"] == "true" {
            prop_assert_eq!(ranks.last().copied(), Some(2));
            prop_assert!((total - (1.0 - 0.01 * (n - 1.0))).abs() < 1e-3, "sum {} over {}", total, n);
        } else {
            prop_assert!(!checks["vbt_problem"].is_empty());
            prop_assert!(steps.iter().all(|s| s.reward < 0.0), "no success reward on an invalid episode");
        }
    }

    #[test]
    fn hg_dagger_intervention_is_exactly_the_human_driving(
        moments in prop::collection::vec(moment(), 1..250),
        hold in any::<bool>(),
        motion in any::<bool>(),
    ) {
        let mut hg = HgDagger::new(TakeoverParams {
            button: if hold { TakeoverButton::Hold } else { TakeoverButton::Toggle },
            motion_threshold: if motion { 0.05 } else { 0.0 },
            release_steps: 5,
        });
        let steps = run(&mut hg, &moments, true);
        let mut previous = false;
        let mut takeovers = 0;
        for step in &steps {
            prop_assert_eq!(step.intervention, step.source == ActionSource::Human);
            let rising = step.intervention && !previous;
            let falling = !step.intervention && previous;
            prop_assert_eq!(rising, step.events.contains(&EventKind::Takeover));
            prop_assert_eq!(falling, step.events.contains(&EventKind::HandBack));
            takeovers += u32::from(rising);
            previous = step.intervention;
        }
        prop_assert_eq!(hg.status().interventions, takeovers);
        if !hold && !motion {
            // Toggle alone: the human drives exactly between odd and even presses.
            let presses = moments[..steps.len()].iter().filter(|m| m.takeover_press).count();
            prop_assert_eq!(previous, presses % 2 == 1);
        }
    }

    #[test]
    fn labelling_never_intervenes(moments in prop::collection::vec(moment(), 1..250)) {
        let mut label = DaggerLabel::new(DaggerLabelParams { beta: 0.0 });
        let steps = run(&mut label, &moments, true);
        prop_assert!(steps.iter().all(|s| !s.intervention && s.source == ActionSource::Policy));
        let mut mixed = DaggerLabel::new(DaggerLabelParams { beta: 0.5 });
        let steps = run(&mut mixed, &moments, true);
        prop_assert!(steps.iter().all(|s| !s.intervention));
    }

    #[test]
    fn pre_intervention_windows_end_at_takeovers(
        drivers in prop::collection::vec(prop::bool::weighted(0.3), 1..300),
        window in 1u32..30,
        success in any::<bool>(),
    ) {
        let steps: Vec<StepDriver> = drivers
            .iter()
            .enumerate()
            .map(|(i, &human)| StepDriver {
                step: i as u32,
                t: i as f64 * 0.05,
                source: if human { ActionSource::Human } else { ActionSource::Policy },
                intervention: human,
            })
            .collect();
        let rule = LabelRule { pre_intervention_steps: window };
        let classes = derive("hg_dagger", &steps, success, rule);
        let n = steps.len();
        let w = window as usize;
        let takeovers: Vec<usize> = (0..n)
            .filter(|&i| drivers[i] && (i == 0 || !drivers[i - 1]))
            .collect();
        for (i, class) in classes.iter().enumerate() {
            let in_window = takeovers.iter().any(|&k| i < k && i + w >= k)
                || (!success && i + w >= n);
            let expected = match (drivers[i], in_window) {
                (true, _) => StepClass::Intervention,
                (false, true) => StepClass::Failure,
                (false, false) => StepClass::Normal,
            };
            prop_assert_eq!(*class, expected, "step {}", i);
        }
    }
}

/// A moment where the human only presses (or not) next phase, and the task reports `failure`.
fn press(next_phase: bool, failure: Option<FailureReason>) -> Moment {
    Moment {
        next_phase,
        takeover_press: false,
        takeover_held: false,
        moving: false,
        failure,
        success: false,
    }
}

#[test]
fn vbt_shows_the_near_miss_band_while_failing_and_forgets_a_refusal_once_it_no_longer_applies() {
    let mut vbt = Vbt::new(VbtParams::default());
    // Next phase before any failure: refused, with the near-miss band on.
    run(&mut vbt, &[press(true, None)], false);
    let status = vbt.status();
    assert!(status.refused.is_some());
    assert_eq!(status.near_miss_band, Some(0.05));
    // The failure is detected: the refusal no longer applies and goes; so does the band.
    let mut vbt = Vbt::new(VbtParams::default());
    run(
        &mut vbt,
        &[
            press(true, None),
            press(false, None),
            press(false, Some(FailureReason::MissedGrasp)),
        ],
        false,
    );
    let status = vbt.status();
    assert_eq!(status.refused, None, "{status:?}");
    assert_eq!(status.near_miss_band, None);
    assert!(status.failure_detected);
}
