//! A learned policy as an operator of the step engine, so every protocol runs it: its
//! source runs on a thread of its own and the control loop never waits on it for longer
//! than a step's budget ([`PolicyTiming::wait`]: half the control period live, until the
//! policy counts as lost in a headless run, [`PolicyPace`]).
//! Each step it is shown the observation; it executes the row of the
//! newest chunk (or the temporal ensemble) covering the step, or holds the robot still
//! (zero twist, gripper held) and marks the step late. A request unanswered for longer than
//! [`PolicyTiming::lost_after`] is a `policy_lost` event (the robot holds until the source
//! answers again: a server is reconnected with back-off); a malformed answer is a
//! `policy_error` event with the reason. Nothing panics, nothing recorded is lost.

use std::collections::BTreeMap;
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, Sender};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use tandem_command::TeleopCommand;
use tandem_episode::EventKind;
use tandem_protocols::operator::{
    Operator, OperatorAction, OperatorContext, PolicyReport, PolicyState,
};
use tandem_protocols::stats::Rolling;
use tandem_sim::env::Env;

use crate::PolicyError;
use crate::action::{Chunk, Chunks};
use crate::observation::{Observation, Observer};
use crate::source::{Plan, PolicySource};

/// How long the control loop gives the policy.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PolicyTiming {
    /// The longest a step waits for the answer it needs (its budget within the control
    /// period); later, the robot holds for the step and the step is marked late.
    pub wait: Duration,
    /// A request unanswered for this long counts the policy as lost.
    pub lost_after: Duration,
}

impl PolicyTiming {
    /// Half the control period to wait, 2 s before a policy counts as lost.
    pub fn for_period(period: Duration) -> Self {
        Self {
            wait: period / 2,
            lost_after: LOST_AFTER,
        }
    }

    /// Every step waits for its answer until the policy counts as lost: a run faster than
    /// real time, whose simulated clock stands still while it waits.
    pub fn unpaced() -> Self {
        Self {
            wait: LOST_AFTER,
            lost_after: LOST_AFTER,
        }
    }

    /// The timing of a run at `pace` with control `period`.
    pub fn at(pace: PolicyPace, period: Duration) -> Self {
        match pace {
            PolicyPace::RealTime => Self::for_period(period),
            PolicyPace::Unpaced => Self::unpaced(),
        }
    }
}

/// How long a request may go unanswered before the policy counts as lost.
const LOST_AFTER: Duration = Duration::from_secs(2);

/// Whether a run keeps to real time while it waits for the policy.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum PolicyPace {
    /// A live session (the window, a paced `record`): a step waits for the policy at most
    /// half the control period, then the robot holds and the step is marked late, as a
    /// deployed robot would.
    #[default]
    RealTime,
    /// A headless run as fast as the machine goes (`eval`, `dagger`, the benches): every
    /// step waits for its answer, so the episodes are the same on a loaded machine. (Waiting
    /// half a period of wall time meant nothing there, and one late step in thousands, under
    /// load, changed the rest of a DAgger loop.)
    Unpaced,
}

/// An observation sent to the policy's thread.
struct Request {
    /// The episode it is of (answers of an earlier episode are dropped).
    episode: u64,
    observation: Observation,
    sent: Instant,
}

/// What the policy's thread answered.
struct Answer {
    episode: u64,
    step: u32,
    sent: Instant,
    rows: Result<Vec<Vec<f32>>, PolicyError>,
}

/// The policy's thread.
struct Worker {
    requests: Option<Sender<Request>>,
    answers: Receiver<Answer>,
    thread: Option<JoinHandle<()>>,
}

impl Worker {
    fn start(mut source: Box<dyn PolicySource>) -> std::io::Result<Self> {
        let (requests, inbox) = mpsc::channel::<Request>();
        let (outbox, answers) = mpsc::channel();
        let thread = std::thread::Builder::new()
            .name("policy".into())
            .spawn(move || {
                loop {
                    match inbox.recv_timeout(Duration::from_secs(1)) {
                        Ok(Request {
                            episode,
                            observation,
                            sent,
                        }) => {
                            let step = observation.step;
                            let rows = source.infer(&observation);
                            let answer = Answer {
                                episode,
                                step,
                                sent,
                                rows,
                            };
                            if outbox.send(answer).is_err() {
                                return;
                            }
                        }
                        Err(RecvTimeoutError::Timeout) => source.idle(),
                        Err(RecvTimeoutError::Disconnected) => return,
                    }
                }
            })?;
        Ok(Self {
            requests: Some(requests),
            answers,
            thread: Some(thread),
        })
    }
}

impl Drop for Worker {
    fn drop(&mut self) {
        // Closing the request channel ends the thread after the request it is serving (at
        // most a server's timeout).
        self.requests = None;
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
    }
}

/// A learned policy driving (or proposing) through the step engine.
pub struct LearnedPolicy {
    description: BTreeMap<String, String>,
    plan: Plan,
    observer: Observer,
    worker: Worker,
    timing: PolicyTiming,
    /// Counts the episodes (a reset starts the next).
    episode: u64,
    chunks: Chunks,
    /// The request being answered: the step it is for, when it was sent.
    pending: Option<(u32, Instant)>,
    /// The step of the last request sent.
    asked_at: Option<u32>,
    round_trips: Rolling,
    /// The last round trip (ms).
    last_round_trip: Option<f64>,
    /// Why the policy counts as lost, since when.
    lost: Option<(String, Instant)>,
    /// The last malformed answer's reason.
    last_error: Option<String>,
    /// Events to hand to the engine with the next proposal.
    events: Vec<(EventKind, String)>,
}

impl LearnedPolicy {
    /// Runs `source` on a thread of its own, on `env`'s task, with `timing`.
    pub fn start(
        source: Box<dyn PolicySource>,
        env: &Env,
        timing: PolicyTiming,
    ) -> Result<Self, PolicyError> {
        let plan = source.plan().clone();
        let observer = Observer::new(plan.observation.clone());
        observer.check(env).map_err(PolicyError::Unsuitable)?;
        let description = source.describe();
        let worker = Worker::start(source)
            .map_err(|e| PolicyError::Unsuitable(format!("its thread cannot start: {e}")))?;
        Ok(Self {
            description,
            plan,
            observer,
            worker,
            timing,
            episode: 0,
            chunks: Chunks::default(),
            pending: None,
            asked_at: None,
            round_trips: Rolling::new(512),
            last_round_trip: None,
            lost: None,
            last_error: None,
            events: Vec::new(),
        })
    }

    /// Takes in one answer of the policy's thread.
    fn take(&mut self, answer: Answer) {
        if answer.episode != self.episode {
            return;
        }
        if self.pending.is_some_and(|(step, _)| step == answer.step) {
            self.pending = None;
        }
        let round_trip = answer.sent.elapsed().as_secs_f64() * 1e3;
        match answer.rows {
            Ok(rows) => {
                self.round_trips.push(round_trip);
                self.last_round_trip = Some(round_trip);
                if let Some((_, since)) = self.lost.take() {
                    self.events.push((
                        EventKind::PolicyBack,
                        format!(
                            "the policy answers again, after {:.1} s",
                            since.elapsed().as_secs_f64()
                        ),
                    ));
                }
                self.last_error = None;
                self.chunks.push(Chunk {
                    step: answer.step,
                    rows,
                });
            }
            Err(error @ (PolicyError::Lost(_) | PolicyError::Timeout(_))) => {
                self.mark_lost(error.to_string());
            }
            Err(error) => {
                let text = error.to_string();
                if self.last_error.as_ref() != Some(&text) {
                    self.events.push((EventKind::PolicyError, text.clone()));
                }
                self.last_error = Some(text);
            }
        }
    }

    fn mark_lost(&mut self, why: String) {
        if self.lost.is_none() {
            self.events.push((EventKind::PolicyLost, why.clone()));
            self.lost = Some((why, Instant::now()));
        }
    }

    /// Takes in every answer that has arrived.
    fn take_arrived(&mut self) {
        while let Ok(answer) = self.worker.answers.try_recv() {
            self.take(answer);
        }
    }

    /// Waits until `deadline` for the answer to the pending request.
    fn wait_for_answer(&mut self, deadline: Instant) {
        let left = deadline.saturating_duration_since(Instant::now());
        if let Ok(answer) = self.worker.answers.recv_timeout(left) {
            self.take(answer);
        }
    }

    /// Whether a new request is due at `step`: none pending, and the newest chunk's
    /// replanning horizon reached (or no chunk).
    fn due(&self, step: u32) -> bool {
        self.pending.is_none()
            && self
                .asked_at
                .is_none_or(|at| step >= at + self.plan.schedule.replan_steps)
    }

    fn send(&mut self, observation: Observation) {
        let step = observation.step;
        let request = Request {
            episode: self.episode,
            observation,
            sent: Instant::now(),
        };
        let sent = request.sent;
        if let Some(requests) = &self.worker.requests
            && requests.send(request).is_ok()
        {
            self.pending = Some((step, sent));
            self.asked_at = Some(step);
        } else {
            self.mark_lost("the policy's thread has stopped".into());
        }
    }

    /// The report of a step on the policy, for the record and the HUD.
    fn report(&self, executed: Option<(usize, usize)>) -> PolicyReport {
        let latency_ms = match (executed, self.pending) {
            (Some(_), _) => self.last_round_trip,
            (None, Some((_, sent))) => Some(sent.elapsed().as_secs_f64() * 1e3),
            (None, None) => None,
        };
        PolicyReport {
            latency_ms: latency_ms.map(|ms| ms as f32),
            late: executed.is_none(),
            chunk: executed,
            round_trip_ms: (
                self.round_trips.percentile(0.5),
                self.round_trips.percentile(0.99),
            ),
            state: match (&self.lost, &self.last_error) {
                (Some((why, _)), _) => PolicyState::Lost(why.clone()),
                (None, Some(error)) => PolicyState::Refused(error.clone()),
                (None, None) => PolicyState::Answering,
            },
            source: self
                .description
                .get("url")
                .or_else(|| self.description.get("file"))
                .cloned()
                .unwrap_or_default(),
        }
    }
}

impl Operator for LearnedPolicy {
    fn name(&self) -> String {
        "policy".into()
    }

    fn act(&mut self, context: &OperatorContext) -> OperatorAction {
        let env = context.env;
        let step = env.step_index();
        self.take_arrived();
        // The history sees every step, whether or not the policy is asked at it.
        let observation = self.observer.observe(env, step, context.images);
        if self.due(step) {
            self.send(observation);
        }
        let mut row = self.chunks.row(step, &self.plan.schedule);
        if row.is_none() && self.pending.is_some_and(|(at, _)| at == step) {
            // The answer this step needs is on its way: wait for it within the step's
            // budget, never longer.
            self.wait_for_answer(Instant::now() + self.timing.wait);
            row = self.chunks.row(step, &self.plan.schedule);
        }
        if let Some((_, sent)) = self.pending
            && sent.elapsed() > self.timing.lost_after
        {
            self.mark_lost(format!(
                "no answer for {:.1} s",
                sent.elapsed().as_secs_f64()
            ));
        }
        let (command, give_up, executed, held) = match row {
            Some((row, position)) => {
                let (command, give_up) = self.plan.layout.command(&row, self.plan.frame, env);
                (command, give_up, Some(position), None)
            }
            None => (
                TeleopCommand::idle(),
                false,
                None,
                Some(match &self.lost {
                    Some(_) => "the policy is lost: holding still until it answers".to_string(),
                    None => "waiting for the policy's answer".to_string(),
                }),
            ),
        };
        OperatorAction {
            command,
            give_up,
            held,
            device: "learned policy".into(),
            policy: Some(self.report(executed)),
            events: std::mem::take(&mut self.events),
            ..OperatorAction::default()
        }
    }

    fn reset(&mut self, _env: &Env) {
        // An answer still on its way is of the last episode: it is dropped when it comes.
        self.episode += 1;
        self.observer.reset();
        self.chunks.clear();
        self.asked_at = None;
        self.pending = None;
    }

    fn control_changed(&mut self, _env: &Env, in_control: bool) {
        if in_control {
            // Given control back: plan again from the state it is handed.
            self.chunks.clear();
            self.asked_at = None;
        }
    }

    fn describe(&self) -> BTreeMap<String, String> {
        self.description.clone()
    }
}
