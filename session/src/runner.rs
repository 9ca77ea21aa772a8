//! The session thread: steps a [`Session`] at its control rate, on absolute deadlines so the
//! rate holds whatever the UI does, takes requests from a channel and publishes a
//! [`SessionView`] after every step for the UI to draw.

use std::collections::BTreeMap;
use std::sync::mpsc::{self, Receiver, Sender};
use std::sync::{Arc, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use tandem_episode::{CameraFrame, FinishedEpisode, MonitorSample};
use tandem_sim::env::Target;
use tandem_sim::rollout::Ending;
use tandem_sim::scene::{self, Visual};
use tandem_sim::task::{FailureReason, TaskKind};
use tandem_sim::{Pose, Vector};

use crate::session::{Notice, Session, SessionRequest, SessionState};
use crate::spec::{ConfigureError, MonitorInfo, SessionSpec};
use tandem_job::{Completer, Job};
use tandem_protocols::engine::LastStep;
use tandem_protocols::protocol::ProtocolStatus;
use tandem_protocols::stats::Rolling;

/// Control steps between refreshes of the loop's percentiles.
const STATS_EVERY: u64 = 20;

/// What the session thread is asked to do.
pub enum RunnerRequest {
    /// A request of the operator's.
    Session(SessionRequest),
    /// Change the session to this spec ([`Session::configure`], built on the session
    /// thread); the outcome goes to the completer.
    Configure(Box<SessionSpec>, Completer<Result<(), ConfigureError>>),
}

/// Timing of the control loop.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct LoopStats {
    /// Target period (s).
    pub period: f64,
    /// How late steps started against their deadline (ms): the median.
    pub jitter_p50_ms: f64,
    /// How late steps started against their deadline (ms): the 99th percentile.
    pub jitter_p99_ms: f64,
    /// Time a step took (operator, physics, cameras, recording; ms): the median.
    pub step_p50_ms: f64,
    /// Time a step took (ms): the 99th percentile.
    pub step_p99_ms: f64,
    /// Steps that started more than a period late.
    pub overruns: u64,
    /// Control steps taken (the loop idles while an episode is over or in review).
    pub steps: u64,
}

/// Everything the UI shows of the session, as of the last control step.
#[derive(Clone, Debug)]
pub struct SessionView {
    /// The task.
    pub task: TaskKind,
    /// The robot's name.
    pub robot: String,
    /// The task's instruction.
    pub instruction: String,
    /// The seed of the current episode.
    pub seed: u64,
    /// Control steps taken in this episode.
    pub step: u32,
    /// The step at which the episode times out (the task's limit plus the steps held waiting
    /// for help).
    pub max_steps: u32,
    /// Simulated time of this episode (s).
    pub time: f64,
    /// Who is recorded as the operator.
    pub operator: String,
    /// Whether a policy runs (so a human may take over or label).
    pub has_policy: bool,
    /// What the session is doing.
    pub state: SessionState,
    /// The last step's proposals and task status.
    pub last: LastStep,
    /// The protocol's state: phase, instruction, next action, who drives, checks.
    pub protocol: ProtocolStatus,
    /// The running monitor's name (`None` without one).
    pub monitor: Option<String>,
    /// The running monitor's file, kind and rule, when it runs from a file.
    pub monitor_file: Option<MonitorInfo>,
    /// What the session was built from (`None` for an engine assembled by hand).
    pub spec: Option<SessionSpec>,
    /// Its samples of this episode, the newest last.
    pub monitor_samples: Arc<Vec<MonitorSample>>,
    /// Failures the task detected in this episode, with their step.
    pub failures: Vec<(u32, FailureReason)>,
    /// The tool centre point's pose.
    pub tcp: Pose,
    /// The last command's linear and angular velocity in the world frame (for the gizmo).
    pub command_world: (Vector, Vector),
    /// The measured gripper opening (m).
    pub gripper_width: f32,
    /// Height of the floor (m).
    pub floor_z: f32,
    /// Height of the surface the work is done over (m), where the tool's shadow falls.
    pub surface_z: f32,
    /// Where the tool is relative to the task's target.
    pub target: Option<Target>,
    /// What there is to draw, posed in the world.
    pub visuals: Arc<Vec<Visual>>,
    /// The newest image of every camera.
    pub images: BTreeMap<String, CameraFrame>,
    /// The control loop's timing.
    pub stats: LoopStats,
    /// Notices not yet shown.
    pub notices: Vec<Notice>,
    /// Episodes kept in this session.
    pub saved: Arc<Vec<FinishedEpisode>>,
    /// The dataset folder episodes go to.
    pub dataset: std::path::PathBuf,
    /// The collection round the episodes recorded now are (the dataset's `round`).
    pub round: u32,
    /// A rewound take's file is still being given the steps before the rewind.
    pub copying_prefix: bool,
}

impl SessionView {
    fn of(session: &Session, stats: LoopStats, notices: Vec<Notice>) -> Self {
        let env = session.env();
        Self {
            task: env.task().kind(),
            robot: env.description().name.clone(),
            instruction: env.task().instruction().to_string(),
            seed: env.config().seed,
            step: env.step_index(),
            max_steps: session.engine().step_limit(),
            time: env.time(),
            operator: session.engine().operator_name(),
            has_policy: session.engine().has_policy(),
            state: session.state(),
            last: session.engine().last_step().clone(),
            protocol: session.engine().protocol_status(),
            monitor: Some(session.engine().monitor_name()).filter(|n| n != "none"),
            monitor_file: session.monitor().cloned(),
            spec: session.spec().cloned(),
            monitor_samples: Arc::new(session.engine().monitor_history().cloned().collect()),
            failures: session.engine().failures().to_vec(),
            tcp: env.tcp_pose(),
            command_world: env.command_in_world(&session.engine().last_step().driver.command),
            gripper_width: env.gripper_width(),
            floor_z: env.task().floor_height(),
            surface_z: env.task().work_surface_height(),
            target: env.target(),
            visuals: Arc::new(scene::visuals(env)),
            images: session.engine().latest_images().clone(),
            stats,
            notices,
            saved: session.saved.clone(),
            dataset: session.dataset().dir.clone(),
            round: session.dataset().round,
            copying_prefix: session.copying_prefix(),
        }
    }

    /// Whether an episode is being recorded or reviewed (task and robot cannot change then).
    pub fn has_episode_open(&self) -> bool {
        matches!(
            self.state,
            SessionState::Recording { .. } | SessionState::Review { .. }
        )
    }

    /// Why the robot is held still, if it is (a released deadman, no device, nobody driving).
    pub fn held(&self) -> Option<&str> {
        let human_drives = self.protocol.driver == tandem_protocols::protocol::Driver::Human;
        self.last
            .human
            .as_ref()
            .filter(|_| human_drives)
            .unwrap_or(&self.last.driver)
            .held
            .as_deref()
    }

    /// How the practice episode ended, if it did.
    pub fn ending(&self) -> Option<Ending> {
        match &self.state {
            SessionState::Ended(ending) => Some(*ending),
            _ => None,
        }
    }
}

/// A session stepped on its own thread.
pub struct SessionRunner {
    requests: Sender<RunnerRequest>,
    view: Arc<Mutex<SessionView>>,
    thread: Option<JoinHandle<Session>>,
}

impl SessionRunner {
    /// Starts stepping `session` at its control rate times `speed` (1 = real time); fails
    /// only if the system cannot start a thread.
    pub fn spawn(session: Session, speed: f64) -> std::io::Result<Self> {
        let (requests, receiver) = mpsc::channel();
        let view = Arc::new(Mutex::new(SessionView::of(
            &session,
            LoopStats::default(),
            Vec::new(),
        )));
        let shared = view.clone();
        let thread = std::thread::Builder::new()
            .name("session".into())
            .spawn(move || run(session, speed, receiver, shared))?;
        Ok(Self {
            requests,
            view,
            thread: Some(thread),
        })
    }

    /// Sends a request; it is acted on before the next control step.
    pub fn send(&self, request: RunnerRequest) {
        // A send fails only once the thread has ended, and then there is nothing to act.
        let _ = self.requests.send(request);
    }

    /// Sends a session request.
    pub fn request(&self, request: SessionRequest) {
        self.send(RunnerRequest::Session(request));
    }

    /// Asks the session thread to change the session to `spec`; the job gives the outcome
    /// (its notices come with the view).
    pub fn configure(&self, spec: SessionSpec) -> Job<Result<(), ConfigureError>> {
        let (completer, job) = Job::pending("reconfiguring the session");
        self.send(RunnerRequest::Configure(Box::new(spec), completer));
        job
    }

    /// The view of the last step (locked while held: keep it short).
    pub fn view(&self) -> MutexGuard<'_, SessionView> {
        self.view
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    /// Takes the notices published since the last call.
    pub fn take_notices(&self) -> Vec<Notice> {
        std::mem::take(&mut self.view().notices)
    }

    /// Whether the session thread is still running (it ends only by panicking or stopping).
    pub fn is_running(&self) -> bool {
        self.thread.as_ref().is_some_and(|t| !t.is_finished())
    }

    /// Stops the thread and returns the session, closed ([`Session::close`]: an open take
    /// is finished in the dataset, the determinism checks are waited for).
    pub fn stop(mut self) -> Option<Session> {
        self.shutdown()
    }

    fn shutdown(&mut self) -> Option<Session> {
        let thread = self.thread.take()?;
        // Closing the channel ends the loop.
        let (closed, _) = mpsc::channel();
        self.requests = closed;
        let mut session = thread.join().ok()?;
        session.close();
        Some(session)
    }
}

impl Drop for SessionRunner {
    fn drop(&mut self) {
        self.shutdown();
    }
}

fn run(
    mut session: Session,
    speed: f64,
    requests: Receiver<RunnerRequest>,
    view: Arc<Mutex<SessionView>>,
) -> Session {
    let period =
        Duration::from_secs_f64(f64::from(session.env().control_period()) / speed.max(1e-3));
    let mut jitter = Rolling::new(4096);
    let mut step_time = Rolling::new(4096);
    let mut overruns = 0u64;
    let mut steps = 0u64;
    let mut stats = LoopStats::default();
    let mut deadline = Instant::now();
    loop {
        // Requests first, then the step, so a key press acts within one period.
        loop {
            match requests.try_recv() {
                Ok(request) => apply(&mut session, request),
                Err(mpsc::TryRecvError::Empty) => break,
                Err(mpsc::TryRecvError::Disconnected) => return session,
            }
        }
        let started = Instant::now();
        let late = started.saturating_duration_since(deadline);
        if session.is_running() {
            jitter.push(late.as_secs_f64() * 1e3);
        }
        if late > period {
            overruns += 1;
            // Do not try to catch up on missed steps: start the schedule again from now.
            deadline = started;
        }
        // Stepped every period: while nothing runs (an episode over, or in review) the
        // step only reads the operator's buttons, so reset and record keys still act.
        let running = session.is_running();
        session.step();
        if running {
            steps += 1;
            step_time.push(started.elapsed().as_secs_f64() * 1e3);
        }
        // Percentiles sort their window: once a second is enough for the HUD.
        if steps.is_multiple_of(STATS_EVERY) || stats.steps == 0 {
            stats = LoopStats {
                period: period.as_secs_f64(),
                jitter_p50_ms: jitter.percentile(0.5),
                jitter_p99_ms: jitter.percentile(0.99),
                step_p50_ms: step_time.percentile(0.5),
                step_p99_ms: step_time.percentile(0.99),
                overruns,
                steps,
            };
        }
        stats.steps = steps;
        stats.overruns = overruns;
        {
            let mut shared = view.lock().unwrap_or_else(|p| p.into_inner());
            let mut notices = std::mem::take(&mut shared.notices);
            notices.extend(session.take_notices());
            *shared = SessionView::of(&session, stats.clone(), notices);
        }
        deadline += period;
        // Sleep to the deadline, but wake for requests.
        let wait = deadline.saturating_duration_since(Instant::now());
        match requests.recv_timeout(wait) {
            Ok(request) => {
                apply(&mut session, request);
                // Acted on now; keep the deadline.
                let rest = deadline.saturating_duration_since(Instant::now());
                std::thread::sleep(rest);
            }
            Err(mpsc::RecvTimeoutError::Timeout) => {}
            Err(mpsc::RecvTimeoutError::Disconnected) => return session,
        }
    }
}

fn apply(session: &mut Session, request: RunnerRequest) {
    match request {
        RunnerRequest::Session(request) => session.handle(request),
        RunnerRequest::Configure(spec, reply) => {
            let outcome = session.configure(*spec).map(|notices| {
                session.notices.extend(notices);
            });
            reply.complete(outcome);
        }
    }
}
