//! The session thread: once a practice episode has ended and nothing is stepped, the
//! operator's buttons still reach the session (a reset starts a new episode).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use tandem_episode::WriteConfig;
use tandem_protocols::camera_feed::TestPatternFeed;
use tandem_protocols::engine::Engine;
use tandem_protocols::operator::{
    ExpertOperator, Operator, OperatorAction, OperatorContext, OperatorRequest, Operators,
};
use tandem_protocols::protocol::ProtocolKind;
use tandem_session::dataset::Dataset;
use tandem_session::runner::{SessionRunner, SessionView};
use tandem_session::{Session, SessionState};
use tandem_sim::env::{Env, EnvConfig};
use tandem_sim::expert::ExpertConfig;
use tandem_sim::task::TaskKind;

/// The expert driving, with a reset button the test presses.
struct ExpertWithResetButton {
    expert: ExpertOperator,
    reset_pressed: Arc<AtomicBool>,
}

impl Operator for ExpertWithResetButton {
    fn name(&self) -> String {
        self.expert.name()
    }

    fn act(&mut self, context: &OperatorContext) -> OperatorAction {
        let mut action = self.expert.act(context);
        action.requests = self.requests();
        action
    }

    fn reset(&mut self, env: &Env) {
        self.expert.reset(env);
    }

    fn requests(&mut self) -> Vec<OperatorRequest> {
        if self.reset_pressed.swap(false, Ordering::Relaxed) {
            vec![OperatorRequest::Reset]
        } else {
            Vec::new()
        }
    }
}

/// Waits up to 60 s for the session thread's view to satisfy `done`.
fn wait_for(runner: &SessionRunner, what: &str, done: impl Fn(&SessionView) -> bool) {
    let started = Instant::now();
    while started.elapsed() < Duration::from_secs(60) {
        if done(&runner.view()) {
            return;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    panic!(
        "{what}: not reached; the session is {:?}",
        runner.view().state
    );
}

#[test]
fn a_reset_button_acts_after_the_practice_episode_has_ended() {
    let dir = tempfile::tempdir().expect("tempdir");
    let env = Env::new(EnvConfig::new(TaskKind::Lift, 3)).expect("lift builds");
    let reset_pressed = Arc::new(AtomicBool::new(false));
    let operator = ExpertWithResetButton {
        expert: ExpertOperator::new(&env, ExpertConfig::default()).expect("expert"),
        reset_pressed: reset_pressed.clone(),
    };
    let (dataset, _) = Dataset::open(&dir.path().join("data"), "lift", "demo").expect("dataset");
    let operators = Operators {
        policy: Some(Box::new(operator)),
        human: None,
    };
    let engine = Engine::new(env, ProtocolKind::Demo.build(), operators)
        .with_cameras(Some(Box::new(TestPatternFeed)));
    let session = Session::new(engine, dataset, WriteConfig::default());
    // Twenty times real time: the expert's episode ends within a few seconds.
    let runner = SessionRunner::spawn(session, 20.0).expect("the session thread starts");
    wait_for(&runner, "the expert's episode ends", |view| {
        matches!(view.state, SessionState::Ended(_))
    });
    let ended_at = runner.view().step;
    assert!(ended_at > 0);

    reset_pressed.store(true, Ordering::Relaxed);
    wait_for(&runner, "the reset button starts a new episode", |view| {
        view.seed == 4 && matches!(view.state, SessionState::Practice)
    });
    assert!(
        !reset_pressed.load(Ordering::Relaxed),
        "the press was read once"
    );
    runner.stop();
}
