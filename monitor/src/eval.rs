//! Evaluating a monitor over recorded episodes, as BCVA and Sirius do:
//!
//! - an episode-level confusion matrix (an episode is predicted positive when the rule fires
//!   at any step; it is a positive when its label is a failure), with precision, recall, F1
//!   and accuracy, at the monitor's own rule and over a grid of its thresholds (BCVA Fig. 3:
//!   ε × ν; K-of-P rules: threshold × K);
//! - the alarm's lead time before the failure (the task's first detected failure, or the
//!   human's first takeover, or the episode's end), its distribution, and the share of
//!   failures flagged at least a second ahead; the false-alarm rate on successes;
//! - IOU and DCI of the alarms against the human's failure labels (Sirius Table III: the
//!   steps labelled `failure`, and the takeovers);
//! - normalised ROHE: the mean return per episode over `1 + H / T` (interventions over
//!   steps).

use serde::{Deserialize, Serialize};

use crate::MonitorError;
use crate::data::EpisodeData;
use crate::file::{MonitorFile, MonitorKind};
use crate::rules::{Outputs, Rule, RuleState, quantile, thrifty_from_budget};

/// What a monitor said about every step of one episode.
#[derive(Clone, Debug)]
pub struct Trace {
    /// Whether the episode is labelled a success.
    pub success: bool,
    /// The step by which it had gone wrong (failures only).
    pub failure_step: Option<u32>,
    /// How far ahead of `failure_step` an alarm must come to count as a timely warning (s):
    /// a second before a failure; before a human's takeover that ends a stretch, since the
    /// human took over as the failure began.
    pub warn_ahead_s: f64,
    /// The monitor's outputs, per step.
    pub outputs: Vec<Outputs>,
    /// Steps labelled `failure` by the human's derived labels.
    pub human_failure: Vec<bool>,
    /// Steps at which the human took over.
    pub takeovers: Vec<u32>,
    /// Sum of the episode's rewards.
    pub total_reward: f64,
    /// Control rate (Hz).
    pub hz: f64,
}

/// The monitor's outputs over an episode.
pub fn trace(monitor: &MonitorFile, episode: &EpisodeData) -> Result<Trace, MonitorError> {
    let features = &monitor.manifest.features;
    let states = episode.states_for(&features.objects, &features.yaw_symmetry)?;
    let width = states.first().map(|s| s.len()).unwrap_or(0);
    monitor.check(&episode.info.robot, &episode.info.task, width)?;
    let outputs = states
        .iter()
        .map(|s| monitor.outputs(&features.normalise(s)))
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Trace {
        success: episode.outcome.success,
        failure_step: episode.failure_step(),
        warn_ahead_s: WARN_AHEAD_S,
        outputs,
        human_failure: episode
            .classes
            .iter()
            .map(|c| *c == tandem_episode::StepClass::Failure)
            .collect(),
        takeovers: episode.takeovers.clone(),
        total_reward: episode.outcome.total_reward,
        hz: f64::from(episode.info.control_hz.max(1)),
    })
}

/// How long before a failure an alarm must come to count as a timely warning (s).
pub const WARN_AHEAD_S: f64 = 1.0;

/// The monitor's traces of an episode's stretches ([`EpisodeData::segments`]), the rule
/// starting afresh on each: a failed stretch is a failing trace that had gone wrong by the
/// task's first detected failure inside it, else by its last step; a successful stretch is a
/// successful trace. Calibration judges rules on these, since a VBT or correction episode
/// holds a failure and a success in one file.
pub fn segment_traces(
    monitor: &MonitorFile,
    episode: &EpisodeData,
) -> Result<Vec<Trace>, MonitorError> {
    let whole = trace(monitor, episode)?;
    let detected = episode
        .first_failure
        .and_then(|step| episode.steps.iter().position(|s| s.step == step));
    let segments = episode.segments();
    let last = segments.len().saturating_sub(1);
    Ok(segments
        .iter()
        .enumerate()
        .map(|(i, segment)| {
            let range = segment.start..segment.end;
            let detected_here = detected.filter(|at| range.contains(at));
            let failure_step = (!segment.success)
                .then(|| (detected_here.unwrap_or(segment.end - 1) - segment.start) as u32);
            // A failed stretch that a takeover ends, before any detected failure.
            let taken_over = !segment.success
                && detected_here.is_none()
                && episode
                    .steps
                    .get(segment.end)
                    .is_some_and(|s| s.intervention);
            let start = segment.start as u32;
            Trace {
                success: segment.success,
                failure_step,
                warn_ahead_s: if taken_over { 0.0 } else { WARN_AHEAD_S },
                outputs: whole.outputs[range.clone()].to_vec(),
                human_failure: whole.human_failure[range.clone()].to_vec(),
                takeovers: whole
                    .takeovers
                    .iter()
                    .filter(|&&t| range.contains(&(t as usize)))
                    .map(|t| t - start)
                    .collect(),
                total_reward: if i == last { whole.total_reward } else { 0.0 },
                hz: whole.hz,
            }
        })
        .collect())
}

/// The rule's alarms along a trace.
pub fn alarms(rule: &Rule, trace: &Trace) -> Vec<bool> {
    let mut state = RuleState::new(rule.clone(), trace.hz);
    trace
        .outputs
        .iter()
        .map(|o| state.update(o).alarm)
        .collect()
}

/// An episode-level confusion matrix.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Confusion {
    /// Failures with an alarm.
    pub true_positives: u32,
    /// Successes with an alarm.
    pub false_positives: u32,
    /// Successes without one.
    pub true_negatives: u32,
    /// Failures without one.
    pub false_negatives: u32,
}

impl Confusion {
    fn ratio(a: u32, b: u32) -> f64 {
        if a + b == 0 {
            0.0
        } else {
            f64::from(a) / f64::from(a + b)
        }
    }

    /// TP / (TP + FP).
    pub fn precision(&self) -> f64 {
        Self::ratio(self.true_positives, self.false_positives)
    }

    /// TP / (TP + FN).
    pub fn recall(&self) -> f64 {
        Self::ratio(self.true_positives, self.false_negatives)
    }

    /// The harmonic mean of precision and recall.
    pub fn f1(&self) -> f64 {
        let (p, r) = (self.precision(), self.recall());
        if p + r == 0.0 {
            0.0
        } else {
            2.0 * p * r / (p + r)
        }
    }

    /// (TP + TN) / all.
    pub fn accuracy(&self) -> f64 {
        Self::ratio(
            self.true_positives + self.true_negatives,
            self.false_positives + self.false_negatives,
        )
    }

    /// FP / (FP + TN): successes that would have asked for help.
    pub fn false_alarm_rate(&self) -> f64 {
        Self::ratio(self.false_positives, self.true_negatives)
    }
}

/// The figures of one rule over a dataset.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RuleFigures {
    /// The rule.
    pub rule: Rule,
    /// The episode-level confusion matrix.
    pub confusion: Confusion,
    /// Precision.
    pub precision: f64,
    /// Recall.
    pub recall: f64,
    /// F1.
    pub f1: f64,
    /// Accuracy.
    pub accuracy: f64,
    /// False alarms over successes.
    pub false_alarm_rate: f64,
    /// Each alarmed failure's lead time (s): its failure step minus its first alarm
    /// (negative: the alarm came after).
    pub lead_times_s: Vec<f64>,
    /// The median lead time (s), over alarmed failures.
    pub median_lead_s: Option<f64>,
    /// Failures whose first alarm came in time, over all failures: at least a second
    /// before the failure (a stretch a takeover ends: before the takeover; see
    /// [`Trace::warn_ahead_s`]).
    pub recall_1s_ahead: f64,
}

impl std::fmt::Display for RuleFigures {
    /// One line of the figures an operator compares, as the CLI prints and the window shows.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "precision {:.2} · recall {:.2} · F1 {:.2} · accuracy {:.2} · false alarms {:.2} · flagged ≥ 1 s ahead {:.2} · median lead ",
            self.precision,
            self.recall,
            self.f1,
            self.accuracy,
            self.false_alarm_rate,
            self.recall_1s_ahead,
        )?;
        match self.median_lead_s {
            Some(s) => write!(f, "{s:.2} s"),
            None => write!(f, "-"),
        }
    }
}

/// Figures of `rule` over `traces`.
pub fn figures(rule: &Rule, traces: &[Trace]) -> RuleFigures {
    let mut confusion = Confusion::default();
    let mut lead_times_s = Vec::new();
    let mut early = 0u32;
    let mut failures = 0u32;
    for trace in traces {
        let alarms = alarms(rule, trace);
        let first = alarms.iter().position(|&a| a);
        match (trace.success, first) {
            (true, Some(_)) => confusion.false_positives += 1,
            (true, None) => confusion.true_negatives += 1,
            (false, None) => {
                confusion.false_negatives += 1;
                failures += 1;
            }
            (false, Some(at)) => {
                confusion.true_positives += 1;
                failures += 1;
                let end = trace.failure_step.map_or(alarms.len(), |s| s as usize);
                let lead = (end as f64 - at as f64) / trace.hz;
                early += u32::from(lead >= trace.warn_ahead_s);
                lead_times_s.push(lead);
            }
        }
    }
    RuleFigures {
        rule: rule.clone(),
        precision: confusion.precision(),
        recall: confusion.recall(),
        f1: confusion.f1(),
        accuracy: confusion.accuracy(),
        false_alarm_rate: confusion.false_alarm_rate(),
        median_lead_s: quantile(&lead_times_s, 0.5),
        recall_1s_ahead: if failures == 0 {
            0.0
        } else {
            f64::from(early) / f64::from(failures)
        },
        confusion,
        lead_times_s,
    }
}

/// A grid of one rule's two thresholds (rows × columns), with each cell's figures.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Grid {
    /// What the rows vary (`epsilon`, `beta`, `alpha`).
    pub row_name: String,
    /// The rows' values.
    pub rows: Vec<f64>,
    /// What the columns vary (`nu_s`, `k`).
    pub column_name: String,
    /// The columns' values.
    pub columns: Vec<f64>,
    /// Each cell's figures, rows outermost.
    pub cells: Vec<Vec<RuleFigures>>,
}

impl Grid {
    /// The cell with the highest F1 (ties: the earlier row and column).
    pub fn best(&self) -> Option<&RuleFigures> {
        self.cells
            .iter()
            .flatten()
            .fold(None, |best: Option<&RuleFigures>, cell| match best {
                Some(b) if b.f1 >= cell.f1 => Some(b),
                _ => Some(cell),
            })
    }
}

/// A grid's two thresholds and the rule a cell of them makes.
struct GridAxes {
    row_name: &'static str,
    rows: Vec<f64>,
    column_name: &'static str,
    columns: Vec<f64>,
    rule: fn(f64, f64) -> Rule,
}

/// The grid of the monitor's kind: BCVA's ε × ν for a value monitor, β × K (of 10) for a
/// failure classifier, α × K for novelty (α around the fitted one).
pub fn grid(kind: MonitorKind, rule: &Rule, traces: &[Trace]) -> Grid {
    let ks = [1.0, 2.0, 3.0, 5.0, 8.0];
    let axes = match kind {
        MonitorKind::Value => GridAxes {
            row_name: "epsilon",
            rows: (0..10).map(|i| -0.9 + 0.1 * f64::from(i)).collect(),
            column_name: "nu_s",
            columns: vec![0.05, 0.25, 0.5, 1.0, 2.0],
            rule: |epsilon, nu_s| Rule::Bcva { epsilon, nu_s },
        },
        MonitorKind::Failure => GridAxes {
            row_name: "beta",
            rows: (3..10).map(|i| f64::from(i) / 10.0).collect(),
            column_name: "k",
            columns: ks.to_vec(),
            rule: |beta, k| Rule::Sirius {
                beta,
                alpha: None,
                k: k as u32,
                p: 10,
            },
        },
        MonitorKind::Novelty => {
            let alpha = match rule {
                Rule::Sirius { alpha: Some(a), .. } => *a,
                _ => 1.0,
            };
            GridAxes {
                row_name: "alpha",
                rows: [0.5, 0.75, 1.0, 1.5, 2.0, 3.0]
                    .iter()
                    .map(|m| m * alpha)
                    .collect(),
                column_name: "k",
                columns: ks.to_vec(),
                rule: |alpha, k| Rule::Sirius {
                    beta: 1.0,
                    alpha: Some(alpha),
                    k: k as u32,
                    p: 10,
                },
            }
        }
    };
    let cells = axes
        .rows
        .iter()
        .map(|&r| {
            axes.columns
                .iter()
                .map(|&c| figures(&(axes.rule)(r, c), traces))
                .collect()
        })
        .collect();
    Grid {
        row_name: axes.row_name.into(),
        rows: axes.rows,
        column_name: axes.column_name.into(),
        columns: axes.columns,
        cells,
    }
}

/// ThriftyDAgger's rule for `monitor` at an intervention budget (the share of steps that
/// should ask): its thresholds from the quantiles of the monitor's novelty and risk over
/// `episodes` ([`thrifty_from_budget`]); `delta_r` is the agreement that may return control.
/// An output the monitor does not give never asks.
pub fn thrifty_for_budget(
    monitor: &MonitorFile,
    episodes: &[EpisodeData],
    budget: f64,
    delta_r: f64,
) -> Result<Rule, MonitorError> {
    let (mut novelty, mut risk) = (Vec::new(), Vec::new());
    for episode in episodes {
        for outputs in trace(monitor, episode)?.outputs {
            novelty.extend(outputs.novelty);
            risk.extend(outputs.risk());
        }
    }
    if novelty.is_empty() && risk.is_empty() {
        return Err(MonitorError::NoData(
            "no step to take the budget's quantiles from".into(),
        ));
    }
    Ok(thrifty_from_budget(&novelty, &risk, budget, delta_r))
}

/// A whole evaluation.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Evaluation {
    /// The monitor file.
    pub monitor: String,
    /// Episodes evaluated.
    pub episodes: usize,
    /// Of which failures.
    pub failures: usize,
    /// The figures at the monitor's own rule.
    pub at_rule: RuleFigures,
    /// The grid of thresholds.
    pub grid: Grid,
    /// IOU of the alarm steps against the steps the human's labels call `failure`.
    pub iou: Option<f64>,
    /// DCI: the mean distance (steps) from each takeover to the nearest alarm onset and
    /// from each alarm onset to the nearest takeover.
    pub dci: Option<f64>,
    /// Normalised ROHE: mean return per episode / (1 + interventions / steps).
    pub rohe: f64,
}

/// Evaluates the monitor file at `monitor` over every episode of the dataset folder
/// `dataset` (`progress`: episodes read of all): `tandem monitor eval` and the window's
/// Evaluate… alike.
pub fn evaluate_folder(
    monitor: &std::path::Path,
    dataset: &std::path::Path,
    progress: impl Fn(usize, usize) + Sync,
) -> Result<Evaluation, MonitorError> {
    let file = MonitorFile::load(monitor)?;
    let episodes = crate::data::load_folder(dataset, progress)?;
    evaluate(&file, &episodes)
}

/// Evaluates `monitor` over `episodes`.
pub fn evaluate(
    monitor: &MonitorFile,
    episodes: &[EpisodeData],
) -> Result<Evaluation, MonitorError> {
    let traces = episodes
        .iter()
        .map(|e| trace(monitor, e))
        .collect::<Result<Vec<_>, _>>()?;
    let rule = &monitor.manifest.rule;
    let (mut intersection, mut union) = (0u64, 0u64);
    let mut distances: Vec<f64> = Vec::new();
    for t in &traces {
        let alarm = alarms(rule, t);
        for (a, h) in alarm.iter().zip(&t.human_failure) {
            intersection += u64::from(*a && *h);
            union += u64::from(*a || *h);
        }
        let onsets: Vec<u32> = (0..alarm.len())
            .filter(|&i| alarm[i] && (i == 0 || !alarm[i - 1]))
            .map(|i| i as u32)
            .collect();
        if !onsets.is_empty() && !t.takeovers.is_empty() {
            let nearest = |x: u32, ys: &[u32]| {
                ys.iter()
                    .map(|&y| f64::from(x.abs_diff(y)))
                    .fold(f64::INFINITY, f64::min)
            };
            distances.extend(t.takeovers.iter().map(|&x| nearest(x, &onsets)));
            distances.extend(onsets.iter().map(|&x| nearest(x, &t.takeovers)));
        }
    }
    let steps: usize = episodes.iter().map(|e| e.steps.len()).sum();
    let interventions: u32 = episodes.iter().map(|e| e.outcome.num_interventions).sum();
    let mean_return =
        traces.iter().map(|t| t.total_reward).sum::<f64>() / traces.len().max(1) as f64;
    Ok(Evaluation {
        monitor: monitor.path.display().to_string(),
        episodes: traces.len(),
        failures: traces.iter().filter(|t| !t.success).count(),
        at_rule: figures(rule, &traces),
        grid: grid(monitor.manifest.kind, rule, &traces),
        iou: (union > 0).then(|| intersection as f64 / union as f64),
        dci: (!distances.is_empty())
            .then(|| distances.iter().sum::<f64>() / distances.len() as f64),
        rohe: mean_return / (1.0 + f64::from(interventions) / steps.max(1) as f64),
    })
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A value monitor's trace of `values` at `hz` (the calibration tests' too).
    pub(crate) fn value_trace(
        success: bool,
        values: &[f64],
        failure_step: Option<u32>,
        hz: f64,
    ) -> Trace {
        Trace {
            success,
            failure_step,
            warn_ahead_s: WARN_AHEAD_S,
            outputs: values
                .iter()
                .map(|&v| Outputs {
                    value: Some(v),
                    ..Outputs::default()
                })
                .collect(),
            human_failure: vec![false; values.len()],
            takeovers: Vec::new(),
            total_reward: if success { 1.0 } else { 0.0 },
            hz,
        }
    }

    fn trace(success: bool, values: &[f64], failure_step: Option<u32>) -> Trace {
        value_trace(success, values, failure_step, 2.0)
    }

    #[test]
    fn the_confusion_matrix_counts_episodes_and_lead_times_come_from_the_first_alarm() {
        let rule = Rule::Bcva {
            epsilon: -0.5,
            nu_s: 1.0, // two steps at 2 Hz
        };
        let traces = [
            // A failure flagged at step 2 (second low step), failing at step 6: 2 s ahead.
            trace(false, &[0.0, -0.6, -0.7, -0.8, -0.9, -0.9, -1.0], Some(6)),
            // A failure never flagged (one low step only).
            trace(false, &[0.0, -0.6, 0.0, 0.0], Some(3)),
            // A success with a false alarm.
            trace(true, &[-0.6, -0.6, 0.5], None),
            // A clean success.
            trace(true, &[0.2, 0.5, 0.9], None),
        ];
        let f = figures(&rule, &traces);
        assert_eq!(
            f.confusion,
            Confusion {
                true_positives: 1,
                false_positives: 1,
                true_negatives: 1,
                false_negatives: 1
            }
        );
        assert_eq!(f.lead_times_s, [2.0]);
        assert_eq!(f.recall_1s_ahead, 0.5);
        assert_eq!(f.false_alarm_rate, 0.5);
        assert_eq!(f.precision, 0.5);
        assert_eq!(f.accuracy, 0.5);
        let g = grid(MonitorKind::Value, &rule, &traces);
        assert_eq!(g.cells.len(), 10);
        assert!(g.best().is_some());
    }
}
