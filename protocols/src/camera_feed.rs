//! Where a recording's camera images come from: the renderer (in the app, with or without a
//! window) or synthetic test patterns. Feeds may be asynchronous: an image can come out a
//! step or two after the step it shows, tagged with that step.

use tandem_sim::env::Env;
use tandem_sim::task::CameraSpec;

use crate::test_pattern;
use tandem_episode::{CameraFrame, ImageKind};

/// A camera feed that failed (the renderer lost its device, say).
#[derive(Debug, thiserror::Error)]
#[error("camera feed ({source_name}): {problem}")]
pub struct CameraError {
    /// The feed's name (`rendered`, `test-pattern`).
    pub source_name: String,
    /// What went wrong.
    pub problem: String,
}

/// A source of camera images for the steps of an episode.
pub trait CameraFeed: Send {
    /// What the images are (`rendered`, `test-pattern`), recorded with the episode.
    fn name(&self) -> &str;

    /// The cameras it produces images for, with their current poses.
    fn cameras(&self, env: &Env) -> Vec<CameraSpec> {
        env.cameras()
    }

    /// Starts the images of control step `step` at simulation time `t`, as `env` is now.
    /// Returns the frames that are ready, of this or earlier steps.
    fn capture(&mut self, env: &Env, step: u32, t: f64) -> Result<Vec<CameraFrame>, CameraError>;

    /// Waits for every image started and returns those not yet returned.
    fn flush(&mut self) -> Result<Vec<CameraFrame>, CameraError>;
}

/// Synthetic [`test_pattern`] colour frames for every task camera, produced at once.
#[derive(Clone, Copy, Debug, Default)]
pub struct TestPatternFeed;

impl CameraFeed for TestPatternFeed {
    fn name(&self) -> &str {
        "test-pattern"
    }

    fn capture(&mut self, env: &Env, step: u32, t: f64) -> Result<Vec<CameraFrame>, CameraError> {
        let tcp = env.tcp_pose().translation.to_array();
        Ok(self
            .cameras(env)
            .iter()
            .map(|camera| CameraFrame {
                camera: camera.name.clone(),
                kind: ImageKind::Color,
                step,
                t,
                image: test_pattern::image(camera, tcp, step, test_pattern::RENDER_NOISE),
            })
            .collect())
    }

    fn flush(&mut self) -> Result<Vec<CameraFrame>, CameraError> {
        Ok(Vec::new())
    }
}
