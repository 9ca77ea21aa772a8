//! BCVA's discounted returns (seed 000 §IV-A): every step of a labelled episode gets
//! `G(s_j) = γ^Δ_j · r`, with `r = +1` for a success and `−1` for a failure, and `Δ_j` the
//! summed distance from step `j` to the end of its segment (the episode's last step; in a VBT
//! episode the deliberate failure is a segment of its own, ending in `r = −1` where the task
//! detected the failure, see [`EpisodeData::segments`]):
//!
//! - **time** (eq. 3): `δ(s_t, s_t+1) = 1`, so `Δ_j = n − 1 − j`;
//! - **kinematic** (eq. 5): `δ = (Σ_joints |Δq| − μ_q) / (2σ_q) + (Σ_xyz |Δv_base| − μ_v) /
//!   (2σ_v) + 0.5`, where `v_base` is the base's Cartesian velocity in the world (its forward
//!   speed along its heading); a fixed robot has no base term, and its joint term is scaled
//!   as eq. 4's single term is, `(x − μ) / σ + 0.5`;
//! - **pixel** (eq. 4): `δ = (Σ_pixels |Δ image| − μ) / σ + 0.5` over a recorded camera.
//!
//! The means and standard deviations are those of the consecutive-step distances over the
//! dataset, so one standard deviation spans about (0.5, 1.5). The seed does not clamp them; a
//! negative distance would give `|G| > 1`, so each `δ` is clamped at 0 here.

use serde::{Deserialize, Serialize};

use crate::data::EpisodeData;

/// How the distance from a step to the episode's end is measured.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Distance {
    /// Steps (eq. 3).
    Time,
    /// Joint and base movement (eq. 5).
    Kinematic,
    /// Pixel change of a recorded camera (eq. 4): the per-step distances come with the
    /// episodes (see [`pixel_distances`]).
    Pixel {
        /// The camera's name.
        camera: String,
    },
}

/// The parameters of the returns.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ReturnSpec {
    /// The discount per unit of distance.
    pub gamma: f64,
    /// The distance.
    pub distance: Distance,
}

impl Default for ReturnSpec {
    /// γ = 0.98 per step of time: about 0.67 one second (20 steps at 20 Hz) from the end and
    /// 0.30 three seconds from it, so BCVA's ε = −0.15 held for ν = 2 s can fire a second
    /// ahead of a failure (`bench monitor` measured 0.97 and 0.99 worse overall). The seed
    /// gives no γ.
    fn default() -> Self {
        Self {
            gamma: 0.98,
            distance: Distance::Time,
        }
    }
}

/// The raw consecutive-step quantities of an episode that a distance is built from: for each
/// step after the first, the summed absolute joint motion and the summed absolute base
/// velocity change (kinematic), or the summed absolute pixel change (pixel).
fn raw_terms(episode: &EpisodeData, distance: &Distance, pixels: Option<&[f64]>) -> Vec<[f64; 2]> {
    let steps = &episode.steps;
    match distance {
        Distance::Time => vec![[1.0, 0.0]; steps.len().saturating_sub(1)],
        Distance::Kinematic => {
            let width = steps.first().map(|s| s.obs_state.len()).unwrap_or(0);
            let names = crate::features::obs_names(width);
            let joints = names
                .iter()
                .filter(|n| n.starts_with("q") && !n.starts_with("qd"))
                .count();
            let base = names.iter().position(|n| n == "base_yaw");
            steps
                .windows(2)
                .map(|w| {
                    let (a, b) = (&w[0].obs_state, &w[1].obs_state);
                    let dq: f64 = (0..joints).map(|i| f64::from((b[i] - a[i]).abs())).sum();
                    let dv = base.map_or(0.0, |yaw| {
                        let velocity = |s: &[f32]| {
                            let (heading, v) = (f64::from(s[yaw]), f64::from(s[yaw + 1]));
                            [v * heading.cos(), v * heading.sin()]
                        };
                        let (va, vb) = (velocity(a), velocity(b));
                        (vb[0] - va[0]).abs() + (vb[1] - va[1]).abs()
                    });
                    [dq, dv]
                })
                .collect()
        }
        Distance::Pixel { .. } => pixels
            .map(|p| p.iter().map(|&d| [d, 0.0]).collect())
            .unwrap_or_default(),
    }
}

/// Mean and standard deviation of each term over the dataset.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TermStats {
    /// Means of the two terms.
    pub mean: [f64; 2],
    /// Standard deviations of the two terms (1 where a term is constant).
    pub std: [f64; 2],
}

fn stats(terms: &[Vec<[f64; 2]>]) -> TermStats {
    let all: Vec<[f64; 2]> = terms.iter().flatten().copied().collect();
    let n = all.len().max(1) as f64;
    let mut out = TermStats::default();
    for k in 0..2 {
        let mean = all.iter().map(|t| t[k]).sum::<f64>() / n;
        let var = all.iter().map(|t| (t[k] - mean).powi(2)).sum::<f64>() / n;
        out.mean[k] = mean;
        out.std[k] = if var.sqrt() > 1e-12 { var.sqrt() } else { 1.0 };
    }
    out
}

/// The returns of every step of every episode (an empty list for an episode without a
/// success or failure label: aborted or interrupted ones), with the statistics the distances
/// were normalised by. `pixels` gives each episode's [`pixel_distances`] for the pixel
/// distance.
pub fn returns(
    episodes: &[EpisodeData],
    spec: &ReturnSpec,
    pixels: Option<&[Vec<f64>]>,
) -> (Vec<Vec<f32>>, TermStats) {
    let terms: Vec<Vec<[f64; 2]>> = episodes
        .iter()
        .enumerate()
        .map(|(i, e)| {
            raw_terms(
                e,
                &spec.distance,
                pixels.and_then(|p| p.get(i)).map(Vec::as_slice),
            )
        })
        .collect();
    let term_stats = stats(&terms);
    let two_terms =
        matches!(spec.distance, Distance::Kinematic) && terms.iter().flatten().any(|t| t[1] != 0.0);
    let delta = |t: &[f64; 2]| -> f64 {
        let z = |k: usize| (t[k] - term_stats.mean[k]) / term_stats.std[k];
        let d = match spec.distance {
            Distance::Time => 1.0,
            _ if two_terms => z(0) / 2.0 + z(1) / 2.0 + 0.5,
            _ => z(0) + 0.5,
        };
        d.max(0.0)
    };
    let out = episodes
        .iter()
        .zip(&terms)
        .map(|(episode, terms)| {
            let segments = episode.segments();
            if segments.is_empty() {
                return Vec::new();
            }
            let mut g = vec![0.0f32; episode.steps.len()];
            for segment in segments {
                let r = if segment.success { 1.0 } else { -1.0 };
                let mut remaining = 0.0f64;
                for j in (segment.start..segment.end).rev() {
                    if j + 1 < segment.end {
                        remaining += delta(&terms[j]);
                    }
                    g[j] = (spec.gamma.powf(remaining) * r) as f32;
                }
            }
            g
        })
        .collect();
    (out, term_stats)
}

/// Eq. 4's raw distances of an episode: for each step after the first, the sum over every
/// pixel and channel of `camera`'s image of `|image_t − image_t−1|` (a step without an image
/// of its own keeps the previous one, so its distance is 0).
pub fn pixel_distances(
    episode: &EpisodeData,
    camera: &str,
) -> Result<Vec<f64>, tandem_episode::ReadError> {
    let file = tandem_episode::EpisodeFile::open(&episode.path)?;
    // Raw or H.264, each image as the step it belongs to saw it.
    let mut images = Vec::new();
    file.for_each_image(camera, tandem_episode::ImageKind::Color, |stored| {
        images.push((stored.step, stored.image.data));
        std::ops::ControlFlow::Continue(())
    })?;
    let mut images = images.into_iter().peekable();
    let mut current: Option<bytes::Bytes> = None;
    let mut previous: Option<bytes::Bytes> = None;
    let mut distances = Vec::with_capacity(episode.steps.len().saturating_sub(1));
    for (i, step) in episode.steps.iter().enumerate() {
        while let Some((at, _)) = images.peek() {
            if *at > step.step {
                break;
            }
            if let Some((_, image)) = images.next() {
                current = Some(image);
            }
        }
        if i > 0 {
            let sad = match (&previous, &current) {
                (Some(a), Some(b)) if a.len() == b.len() => a
                    .iter()
                    .zip(b.iter())
                    .map(|(&x, &y)| f64::from(x.abs_diff(y)))
                    .sum(),
                _ => 0.0,
            };
            distances.push(sad);
        }
        previous = current.clone();
    }
    Ok(distances)
}

#[cfg(test)]
mod tests {
    use super::*;
    use tandem_episode::{ActionSource, EpisodeInfo, Outcome, Step, StepClass, Termination};

    fn episode(n: usize, termination: Termination, motion: impl Fn(usize) -> f32) -> EpisodeData {
        let steps = (0..n)
            .map(|i| Step {
                step: i as u32,
                t: i as f64 * 0.05,
                obs_state: {
                    let mut s = vec![0.0; 2 * 9 + 8];
                    s[0] = motion(i);
                    s
                },
                action: vec![0.0; 9],
                action_source: ActionSource::Policy,
                command_frame: "base".into(),
                policy_action: None,
                human_action: None,
                policy_latency_ms: None,
                policy_late: false,
                reward: 0.0,
                phase: String::new(),
                intervention: false,
                done: i + 1 == n,
            })
            .collect();
        EpisodeData {
            path: "x.mcap".into(),
            info: EpisodeInfo::from_metadata(&test_info()).expect("info"),
            outcome: Outcome {
                success: termination == Termination::Success,
                termination,
                failure_reason: String::new(),
                num_steps: n as u32,
                num_interventions: 0,
                total_reward: 0.0,
                labeler: "task".into(),
                revision: 1,
                checks: Default::default(),
            },
            steps,
            classes: Vec::new(),
            first_failure: None,
            takeovers: Vec::new(),
            label_window: 2,
            objects: Vec::new(),
            yaw_symmetry: Vec::new(),
            poses: Vec::new(),
        }
    }

    fn test_info() -> std::collections::BTreeMap<String, String> {
        [
            ("schema_version", "2"),
            ("episode_id", "x"),
            ("dataset", "d"),
            ("task", "lift"),
            ("robot", "arm7"),
            ("protocol", "demo"),
            ("protocol_params", "{}"),
            ("round", "0"),
            ("policy", "{}"),
            ("operator", "expert"),
            ("seed", "0"),
            ("control_hz", "20"),
            ("cameras", "[]"),
            ("instruction", ""),
            ("start_time_ns", "0"),
            ("app_version", "0"),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect()
    }

    #[test]
    fn time_returns_are_gamma_to_the_steps_left_signed_by_the_outcome() {
        let episodes = [
            episode(4, Termination::Success, |_| 0.0),
            episode(3, Termination::Failure, |_| 0.0),
            episode(3, Termination::Abort, |_| 0.0),
        ];
        let spec = ReturnSpec {
            gamma: 0.5,
            distance: Distance::Time,
        };
        let (g, _) = returns(&episodes, &spec, None);
        assert_eq!(g[0], [0.125, 0.25, 0.5, 1.0]);
        assert_eq!(g[1], [-0.25, -0.5, -1.0]);
        assert!(
            g[2].is_empty(),
            "an aborted episode has no label to learn from"
        );
    }

    #[test]
    fn a_deliberate_failure_or_a_drive_up_to_a_takeover_is_a_failure_then_the_rest_is_the_label() {
        let mut vbt = episode(6, Termination::Success, |_| 0.0);
        vbt.info.protocol = "vbt".into();
        vbt.first_failure = Some(2);
        vbt.classes = vec![StepClass::Intervention; 6];
        let spec = ReturnSpec {
            gamma: 0.5,
            distance: Distance::Time,
        };
        let (g, _) = returns(std::slice::from_ref(&vbt), &spec, None);
        assert_eq!(g[0], [-0.25, -0.5, -1.0, 0.25, 0.5, 1.0]);
        // The classifier learns the last 2 s of the failure as `failure` (all of it at 20 Hz),
        // or the last `label_window` steps where that is longer (at 1 Hz).
        use StepClass::{Failure, Intervention};
        assert_eq!(
            vbt.training_classes(),
            [
                Failure,
                Failure,
                Failure,
                Intervention,
                Intervention,
                Intervention
            ]
        );
        vbt.info.control_hz = 1;
        assert_eq!(
            vbt.training_classes(),
            [
                Intervention,
                Failure,
                Failure,
                Intervention,
                Intervention,
                Intervention
            ]
        );
        // In a correction protocol the policy's drive up to a takeover is a failure.
        let mut corrected = episode(6, Termination::Success, |_| 0.0);
        corrected.info.protocol = "hg_dagger".into();
        corrected.takeovers = vec![3];
        let (g, _) = returns(std::slice::from_ref(&corrected), &spec, None);
        assert_eq!(g[0], [-0.25, -0.5, -1.0, 0.25, 0.5, 1.0]);
        // In a demo a detected failure is part of the episode's single outcome.
        vbt.info.protocol = "demo".into();
        let (g, _) = returns(std::slice::from_ref(&vbt), &spec, None);
        assert_eq!(g[0], [0.03125, 0.0625, 0.125, 0.25, 0.5, 1.0]);
        assert_eq!(vbt.training_classes(), vbt.classes);
    }

    #[test]
    fn kinematic_returns_count_movement_not_time() {
        // Episode A moves its first joint only in its first step, then holds still; B moves
        // steadily. Distances: A's steps after the first are below the mean (clamped at 0).
        let moving = episode(5, Termination::Success, |i| i as f32 * 0.1);
        let still_then = episode(5, Termination::Success, |i| if i == 0 { 0.0 } else { 0.4 });
        let spec = ReturnSpec {
            gamma: 0.5,
            distance: Distance::Kinematic,
        };
        let (g, stats) = returns(&[moving, still_then], &spec, None);
        // Terms: moving has 0.1 four times, still_then 0.4 then 0 three times.
        assert!((stats.mean[0] - 0.1).abs() < 1e-6);
        // The last step is always worth the full return.
        assert_eq!(g[0][4], 1.0);
        assert_eq!(g[1][4], 1.0);
        // Holding still costs nothing: the still episode keeps full value until its move.
        let sd = stats.std[0];
        let big = ((0.4 - 0.1) / sd + 0.5).max(0.0);
        let small = ((0.0 - 0.1) / sd + 0.5).max(0.0);
        assert!((g[1][1] - 0.5f64.powf(3.0 * small) as f32).abs() < 1e-5);
        assert!((g[1][0] - 0.5f64.powf(big + 3.0 * small) as f32).abs() < 1e-5);
        let steady = ((0.1 - 0.1) / sd + 0.5).max(0.0);
        assert!((g[0][0] - 0.5f64.powf(4.0 * steady) as f32).abs() < 1e-5);
    }
}
