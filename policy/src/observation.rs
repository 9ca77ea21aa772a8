//! What a policy is shown each time it is asked: the step's `obs_state` exactly as the
//! episode records it, the task's objects from the tool (the monitors' `obs_state+objects`
//! features), the task cameras' images at the size the policy wants, the task's instruction,
//! and the last `history` steps of all of it (`docs/policy-format.md`).

use std::collections::{BTreeMap, VecDeque};

use tandem_episode::{CameraFrame, ImageKind};
use tandem_monitor::features::{object_poses, task_state};
use tandem_sim::env::Env;

/// What a policy asks to be shown (from its manifest, or its server's metadata).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ObservationSpec {
    /// The task's objects whose offsets from the tool it reads, in order.
    pub objects: Vec<String>,
    /// Each object's yaw symmetry, where it reads which way the object faces from the tool
    /// (`FeatureSpec::yaw_symmetry`; empty: offsets only).
    pub yaw_symmetry: Vec<u32>,
    /// The cameras whose images it reads, in order.
    pub cameras: Vec<String>,
    /// The images' size (width, height) it reads them at.
    pub image_size: (usize, usize),
    /// How many steps it sees at once (1: the current one).
    pub history: usize,
}

/// One camera image, RGB, row-major.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    /// Width (pixels).
    pub width: usize,
    /// Height (pixels).
    pub height: usize,
    /// `height × width × 3` bytes.
    pub pixels: Vec<u8>,
}

/// One step as a policy sees it.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    /// The step's `obs_state`.
    pub state: Vec<f32>,
    /// Each object's position minus the tool's (m, world), then the sine and cosine of its
    /// heading from the tool's where the policy reads it (`ObservationSpec::yaw_symmetry`).
    pub objects: Vec<f32>,
    /// The cameras' images, in the spec's order.
    pub images: Vec<Image>,
}

/// What a policy is given to propose the next actions from.
#[derive(Clone, Debug, PartialEq)]
pub struct Observation {
    /// The control step the newest frame is of: the policy's first action is for it.
    pub step: u32,
    /// The last `history` frames, oldest first (the first frame of an episode repeated
    /// until there are enough).
    pub frames: Vec<Frame>,
    /// How many frames the policy asked for.
    pub history: usize,
    /// The cameras of each frame's images.
    pub cameras: Vec<String>,
    /// The task's instruction.
    pub prompt: String,
}

impl Observation {
    /// The newest frame's state and objects, concatenated (a state-based model's input, one
    /// step).
    pub fn features(&self) -> Vec<f32> {
        self.frames
            .iter()
            .flat_map(|f| f.state.iter().chain(&f.objects).copied())
            .collect()
    }
}

/// Builds the observations of an episode, keeping its history.
#[derive(Clone, Debug)]
pub struct Observer {
    spec: ObservationSpec,
    frames: VecDeque<Frame>,
    /// The step of the newest frame (a second look at the same step replaces it).
    newest: Option<u32>,
}

impl Observer {
    /// An observer of what `spec` asks for.
    pub fn new(spec: ObservationSpec) -> Self {
        Self {
            spec,
            frames: VecDeque::new(),
            newest: None,
        }
    }

    /// What it shows.
    pub fn spec(&self) -> &ObservationSpec {
        &self.spec
    }

    /// A new episode starts: the history is forgotten.
    pub fn reset(&mut self) {
        self.frames.clear();
        self.newest = None;
    }

    /// Whether `env` has what the policy reads (its objects); `Err` names what is missing.
    pub fn check(&self, env: &Env) -> Result<(), String> {
        if object_poses(env, &self.spec.objects).is_none() {
            return Err(format!(
                "it reads the objects {:?}, which the {} task does not have",
                self.spec.objects,
                env.task().kind().name()
            ));
        }
        Ok(())
    }

    /// The observation of `env` as it is now (before step `step`), with the cameras' newest
    /// `images`.
    pub fn observe(
        &mut self,
        env: &Env,
        step: u32,
        images: &BTreeMap<String, CameraFrame>,
    ) -> Observation {
        let state = env.observation().to_vector();
        let poses = object_poses(env, &self.spec.objects).unwrap_or_default();
        let objects = task_state(&state, &poses, &self.spec.yaw_symmetry)[state.len()..].to_vec();
        let (width, height) = self.spec.image_size;
        let images = self
            .spec
            .cameras
            .iter()
            .map(|camera| match images.get(camera) {
                Some(frame) if frame.kind == ImageKind::Color => resized(frame, width, height),
                // Not rendered yet (the first step): black until the camera's first image.
                _ => Image {
                    width,
                    height,
                    pixels: vec![0; width * height * 3],
                },
            })
            .collect();
        let frame = Frame {
            state,
            objects,
            images,
        };
        let history = self.spec.history.max(1);
        if self.frames.is_empty() {
            self.frames.extend(std::iter::repeat_n(frame, history));
        } else {
            if self.newest == Some(step) {
                self.frames.pop_back();
            }
            self.frames.push_back(frame);
            while self.frames.len() > history {
                self.frames.pop_front();
            }
        }
        self.newest = Some(step);
        Observation {
            step,
            frames: self.frames.iter().cloned().collect(),
            history,
            cameras: self.spec.cameras.clone(),
            prompt: env.task().instruction().to_string(),
        }
    }
}

/// `frame`'s RGB image resampled (nearest pixel) to `width × height`.
fn resized(frame: &CameraFrame, width: usize, height: usize) -> Image {
    let source = &frame.image;
    let (sw, sh) = (source.width as usize, source.height as usize);
    let step = source.step as usize;
    let mut pixels = vec![0; width * height * 3];
    if sw == 0 || sh == 0 || source.data.len() < step * sh || step < sw * 3 {
        return Image {
            width,
            height,
            pixels,
        };
    }
    for y in 0..height {
        let sy = (y * sh) / height.max(1);
        for x in 0..width {
            let sx = (x * sw) / width.max(1);
            let from = sy * step + sx * 3;
            let to = (y * width + x) * 3;
            pixels[to..to + 3].copy_from_slice(&source.data[from..from + 3]);
        }
    }
    Image {
        width,
        height,
        pixels,
    }
}
