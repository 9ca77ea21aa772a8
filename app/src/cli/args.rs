//! Arguments shared by the window and the subcommands, validated when they are parsed: a bad
//! value is refused with the reason before anything runs.

use clap::Args;
use strum::IntoEnumIterator;
use tandem_episode::ChunkCompression;
use tandem_policy::PolicyChoice;
use tandem_protocols::operator::{OperatorChoice, PolicyConfig};
use tandem_protocols::protocol::ProtocolKind;
use tandem_session::{Notice, SessionSpec};
use tandem_sim::env::RobotChoice;
use tandem_sim::task::{FailureReason, TaskKind};

/// The policy of the protocols where a policy drives: a learned one (a policy file or a
/// policy server), or the task's scripted expert with noise and an injected failure it does
/// not recover from (in plain demos, the expert's noise and failure).
#[derive(Args, Clone, Debug, Default)]
pub struct PolicyArgs {
    /// A learned policy: a policy file (`NAME.policy.json`, or `NAME.onnx` with its manifest
    /// beside it) or a policy server (`ws://HOST:PORT`, openpi's protocol). It drives under
    /// hg-dagger, dagger-label and robot-gated, and alone in demo (an evaluation to watch).
    /// Without it, the task's scripted expert is the policy.
    #[arg(long, value_name = "FILE|ws://HOST:PORT")]
    pub policy: Option<String>,
    /// Noise on the scripted policy's linear command (m/s, standard deviation; default 0.02
    /// in the DAgger protocols, 0 in demos).
    #[arg(long = "policy-noise", alias = "noise", value_parser = parse_noise, conflicts_with = "policy")]
    pub noise: Option<f32>,
    /// Failure the scripted policy produces (default in the DAgger protocols: missed_grasp
    /// for lift, missed_handle for door; in demos the expert then recovers).
    #[arg(long = "policy-inject", alias = "inject", value_parser = parse_failure, conflicts_with = "policy")]
    pub inject: Option<FailureReason>,
}

impl PolicyArgs {
    /// The policy chosen.
    pub fn choice(&self) -> PolicyChoice {
        match &self.policy {
            Some(named) => PolicyChoice::named(named),
            None => PolicyChoice::Scripted(PolicyConfig {
                noise: self.noise,
                inject: self.inject,
            }),
        }
    }
}

/// What a headless run drives: the task, the protocol and its policy, with the scripted
/// operators (there is no one at the devices headless).
#[derive(Args, Clone, Debug)]
pub struct Headless {
    /// Task: lift or door.
    #[arg(long, default_value = "lift", value_parser = parse_task)]
    pub task: TaskKind,
    /// Who drives: only `expert` (the scripted operators) headless.
    #[arg(long, default_value = "expert", value_parser = ["expert"])]
    pub operator: String,
    /// Collection protocol: demo, vbt, hg-dagger, dagger-label or robot-gated.
    #[arg(long, default_value = "demo", value_parser = parse_protocol)]
    pub protocol: ProtocolKind,
    /// The expert's (or the DAgger policy's) noise and injected failure.
    #[command(flatten)]
    pub policy: PolicyArgs,
    /// A runtime monitor to run at every step (`NAME.monitor.json`): its samples go to
    /// `/monitor`, and under `robot-gated` its alarms ask for help.
    #[arg(long)]
    pub monitor: Option<std::path::PathBuf>,
    /// Drive this URDF instead of the task's built-in robot, with `NAME.tandem.toml` beside
    /// it or what is inferred (`tandem robot inspect URDF` shows which).
    #[arg(long)]
    pub urdf: Option<std::path::PathBuf>,
    /// The URDF's profile, when it is not `NAME.tandem.toml` beside it.
    #[arg(long, requires = "urdf")]
    pub robot_profile: Option<std::path::PathBuf>,
}

impl Headless {
    /// The session this scenario runs, from `seed` (recording, if it records, into the
    /// default dataset folder until told another).
    pub fn spec(&self, seed: u64) -> SessionSpec {
        SessionSpec {
            task: self.task,
            robot: RobotChoice::from_options(self.urdf.as_deref(), self.robot_profile.as_deref()),
            seed,
            protocol: self.protocol,
            operator: OperatorChoice::Expert,
            policy: self.policy.choice(),
            monitor: self.monitor.clone(),
            ..SessionSpec::default()
        }
    }
}

/// Says the assembly's notices on stderr: errors as warnings (they do not stop a headless
/// run), the rest as notes.
pub fn say(notices: &[Notice]) {
    for notice in notices {
        let kind = if notice.error { "warning" } else { "note" };
        eprintln!("{kind}: {}", notice.text);
    }
}

/// A task by name.
pub fn parse_task(name: &str) -> Result<TaskKind, String> {
    name.parse()
        .map_err(|_| format!("unknown task `{name}` (known: lift, door)"))
}

/// A failure by name.
pub fn parse_failure(name: &str) -> Result<FailureReason, String> {
    name.parse().map_err(|_| {
        let known: Vec<&str> = FailureReason::iter().map(|f| f.name()).collect();
        format!("unknown failure `{name}` (known: {})", known.join(", "))
    })
}

/// How many networks a fitted policy or monitor averages (`--members`): 1 to the most an
/// ensemble file holds ([`tandem_monitor::mlp::MAX_MEMBERS`]).
pub fn parse_members(text: &str) -> Result<usize, String> {
    let most = tandem_monitor::mlp::MAX_MEMBERS;
    match text.parse::<usize>() {
        Ok(n) if (1..=most).contains(&n) => Ok(n),
        _ => Err(format!("members must be from 1 to {most}, got `{text}`")),
    }
}

/// The largest noise a scripted policy takes (m/s, standard deviation): above the arm's
/// fastest commanded motion, far below numbers that only make nonsense actions.
const MAX_NOISE: f32 = 1.0;

/// A noise level: a speed from 0 to [`MAX_NOISE`].
pub fn parse_noise(text: &str) -> Result<f32, String> {
    match text.parse::<f32>() {
        Ok(v) if (0.0..=MAX_NOISE).contains(&v) => Ok(v),
        _ => Err(format!(
            "noise must be from 0 to {MAX_NOISE} m/s, got `{text}`"
        )),
    }
}

/// A pace: 0 (as fast as possible) or a multiple of real time between 0.001 and 1000.
pub fn parse_speed(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(v) if v == 0.0 || (1e-3..=1e3).contains(&v) => Ok(v),
        _ => Err(format!(
            "speed must be 0 (as fast as possible) or a multiple of real time from 0.001 to 1000, got `{text}`"
        )),
    }
}

/// How the camera images of recorded episodes are stored (the window's and `record`'s
/// `--video`, `--qp`, `--keyframe-interval`).
#[derive(clap::Args, Clone, Debug, PartialEq)]
pub struct VideoArgs {
    /// RGB camera images as H.264 video (`foxglove.CompressedVideo`: a tenth of the size,
    /// decoded by every reader) or raw (lossless `foxglove.RawImage`).
    #[arg(long, value_enum, default_value_t = VideoChoice::H264)]
    pub video: VideoChoice,
    /// H.264 quantiser of every frame, 0-51 (lower: closer to the rendered frames, larger).
    #[arg(long, default_value_t = tandem_episode::h264::DEFAULT_QP, value_parser = clap::value_parser!(u8).range(0..=51))]
    pub qp: u8,
    /// Frames between H.264 keyframes (a seek decodes from the previous one); default one a
    /// second at the control rate.
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    pub keyframe_interval: Option<u32>,
}

/// `--video`: how RGB camera images are stored.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum VideoChoice {
    /// H.264 video.
    H264,
    /// Lossless raw images.
    Raw,
}

impl Default for VideoArgs {
    fn default() -> Self {
        VideoArgs {
            video: VideoChoice::H264,
            qp: tandem_episode::h264::DEFAULT_QP,
            keyframe_interval: None,
        }
    }
}

impl VideoArgs {
    /// The episode writer's setting.
    pub fn codec(&self) -> tandem_episode::VideoCodec {
        match self.video {
            VideoChoice::Raw => tandem_episode::VideoCodec::Raw,
            VideoChoice::H264 => tandem_episode::VideoCodec::H264 {
                qp: self.qp,
                keyframe_interval: self.keyframe_interval,
            },
        }
    }
}

/// A chunk compression by name.
pub fn parse_compression(text: &str) -> Result<ChunkCompression, String> {
    text.parse()
        .map_err(|_| format!("unknown compression `{text}` (known: lz4, zstd, none)"))
}

/// An operator choice: `human` or `expert`.
pub fn parse_operator(text: &str) -> Result<OperatorChoice, String> {
    text.parse()
        .map_err(|_| format!("unknown operator `{text}` (known: human, expert)"))
}

/// A protocol by name, with dashes or underscores (`hg-dagger`, `hg_dagger`).
pub fn parse_protocol(text: &str) -> Result<ProtocolKind, String> {
    text.replace('-', "_").parse().map_err(|_| {
        let known: Vec<String> = ProtocolKind::iter()
            .map(|k| k.name().replace('_', "-"))
            .collect();
        format!("unknown protocol `{text}` (known: {})", known.join(", "))
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_numbers_are_refused_when_parsed() {
        for bad in ["nan", "inf", "-1", "x", "1.8e19", "1.01"] {
            assert!(parse_noise(bad).is_err(), "{bad}");
        }
        assert_eq!(parse_noise("0.02"), Ok(0.02));
        for bad in ["1e-25", "1e-300", "nan", "-1", "1e9"] {
            assert!(parse_speed(bad).is_err(), "{bad}");
        }
        assert_eq!(parse_speed("0"), Ok(0.0));
        assert_eq!(parse_speed("2"), Ok(2.0));
    }

    #[test]
    fn protocols_parse_with_dashes_or_underscores() {
        assert_eq!(parse_protocol("hg-dagger"), Ok(ProtocolKind::HgDagger));
        assert_eq!(
            parse_protocol("dagger_label"),
            Ok(ProtocolKind::DaggerLabel)
        );
        let error = parse_protocol("dagger").expect_err("unknown");
        assert!(
            error.contains("hg-dagger") && error.contains("vbt"),
            "{error}"
        );
    }
}
