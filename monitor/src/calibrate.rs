//! Calibrating the ask-for-help rule when a monitor is fitted, so that the rule a user gets
//! works at its defaults instead of the seeds' thresholds (which were set for other robots,
//! rates and returns).
//!
//! By default the episodes are cross-fitted (with rollouts held aside for it, as
//! `monitor fit --calibrate-on` gives, [`crate::fit::calibrate_on`] sweeps their stretches
//! instead): split into [`FOLDS`] parts by episode (the episodes with a
//! failed stretch and those with a successful one spread over every part), a model is fitted
//! on all parts but one and run on that one, so every episode's outputs come from a model
//! that never saw it. The outputs are cut into the episodes' stretches
//! ([`crate::eval::segment_traces`]: a VBT or correction episode holds a failure and a
//! success), the kind's rules are swept over them ([`candidates`]) and [`choose`] keeps the
//! rule that flags the most failed stretches at least a second ahead while alarming on at
//! most the false-alarm budget of the successful ones. The stored model is then fitted on
//! every episode. No episode is set aside for good, at the cost of `FOLDS` extra fits.

use serde::{Deserialize, Serialize};

use crate::data::EpisodeData;
use crate::eval::{RuleFigures, Trace, figures};
use crate::file::MonitorKind;
use crate::rules::Rule;

/// The share of successful validation stretches the stored rule may alarm on, by default.
pub const DEFAULT_FALSE_ALARMS: f64 = 0.1;

/// Parts the episodes are cross-fitted in (fewer when fewer episodes hold each outcome).
pub const FOLDS: usize = 4;

/// How much validation recall (a share of failed stretches) a rule that waits longer may
/// give up against the best: a longer ν or K ignores the short dips of a noisy rollout that
/// the cleaner validation stretches do not show. `bench monitor` on lift, VBT + HG-DAgger:
/// with no tolerance the stored value rule (ν = 1 s) alarmed on 100 % of held-out successes,
/// with 0.1 (ν = 1.5 s) on 0 %, flagging all the failures a second ahead.
const RECALL_TOLERANCE: f64 = 0.1;

/// Episodes of each outcome calibration needs (one per part at the fewest parts, two), or
/// stretches of each outcome among rollouts held aside for it.
pub const MIN_PER_OUTCOME: usize = 2;

/// What calibration found, recorded in the manifest.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "status", rename_all = "snake_case")]
pub enum Calibration {
    /// The stored rule was chosen on the cross-fitted validation stretches, or on the
    /// stretches of rollouts held aside for it (`rollouts`).
    Calibrated {
        /// The most false alarms asked for (a share of successful stretches).
        false_alarm_budget: f64,
        /// Parts the episodes were cross-fitted in (0 when calibrated on `rollouts`).
        folds: usize,
        /// Where the rollouts it was calibrated on are (a folder), not the training
        /// episodes cross-fitted: deployment-like rollouts, as the training set's corrected
        /// episodes are not (`monitor fit --calibrate-on`).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        rollouts: Option<String>,
        /// Failed validation stretches.
        failures: usize,
        /// Successful validation stretches.
        successes: usize,
        /// Rules swept.
        rules_tried: usize,
        /// Failed stretches the stored rule flags at least a second ahead.
        recall_1s_ahead: f64,
        /// Successful stretches it alarms on.
        false_alarm_rate: f64,
        /// Its median lead over the flagged failures (s).
        median_lead_s: Option<f64>,
    },
    /// The kind's default rule (the seed's thresholds) was kept.
    Uncalibrated {
        /// Why.
        reason: String,
    },
}

impl Calibration {
    /// What a user must know before deploying the monitor: it is uncalibrated, or no rule
    /// met the budget.
    pub fn warning(&self) -> Option<String> {
        match self {
            Self::Uncalibrated { reason } => Some(format!(
                "the rule is not calibrated ({reason}): the seed's default thresholds are kept, and may ask for help on every rollout or never"
            )),
            Self::Calibrated {
                false_alarm_budget,
                false_alarm_rate,
                ..
            } if false_alarm_rate > false_alarm_budget => Some(format!(
                "no rule kept false alarms within {:.0} % on the validation stretches: the stored one alarms on {:.0} %",
                100.0 * false_alarm_budget,
                100.0 * false_alarm_rate
            )),
            Self::Calibrated {
                recall_1s_ahead, ..
            } if *recall_1s_ahead == 0.0 => Some(
                "no rule within the false-alarm budget flags a failed validation stretch a second ahead: the monitor cannot tell these failures from successes".into(),
            ),
            Self::Calibrated { .. } => None,
        }
    }

    /// One line for `monitor show` and the window's chart.
    pub fn summary(&self) -> String {
        match self {
            Self::Calibrated {
                false_alarm_budget,
                folds,
                rollouts,
                failures,
                successes,
                recall_1s_ahead,
                false_alarm_rate,
                median_lead_s,
                ..
            } => format!(
                "calibrated for ≤ {:.0} % false alarms on {failures} failed + {successes} successful stretches ({}): {:.0} % flagged ≥ 1 s ahead, {:.0} % false alarms, median lead {}",
                100.0 * false_alarm_budget,
                rollouts.as_ref().map_or_else(
                    || format!("{folds}-fold"),
                    |dir| format!("rollouts in {dir}")
                ),
                100.0 * recall_1s_ahead,
                100.0 * false_alarm_rate,
                median_lead_s.map_or("-".into(), |s| format!("{s:.2} s"))
            ),
            Self::Uncalibrated { reason } => format!("uncalibrated: {reason}"),
        }
    }
}

/// Which part each episode is validated in, `None` (with the reason) when the episodes do not
/// hold [`MIN_PER_OUTCOME`] failed and successful stretches: the episodes are shuffled by
/// `seed`, those holding both outcomes dealt out first, then those with a failure only, then
/// those with a success only, round the parts in turn.
pub fn assign_folds(episodes: &[EpisodeData], seed: u64) -> Result<(usize, Vec<usize>), String> {
    use rand::SeedableRng;
    use rand::seq::SliceRandom;
    let outcomes: Vec<(bool, bool)> = episodes
        .iter()
        .map(|e| {
            let segments = e.segments();
            (
                segments.iter().any(|s| !s.success),
                segments.iter().any(|s| s.success),
            )
        })
        .collect();
    let failing = outcomes.iter().filter(|o| o.0).count();
    let succeeding = outcomes.iter().filter(|o| o.1).count();
    if failing < MIN_PER_OUTCOME || succeeding < MIN_PER_OUTCOME {
        return Err(format!(
            "{failing} episodes hold a failed stretch and {succeeding} a successful one; calibration needs {MIN_PER_OUTCOME} of each (record VBT, correction or failed episodes beside successful ones)"
        ));
    }
    let folds = FOLDS.min(failing).min(succeeding);
    let mut order: Vec<usize> = (0..episodes.len()).collect();
    order.shuffle(&mut rand_chacha::ChaCha8Rng::seed_from_u64(seed));
    // Both outcomes first, then failures only, then successes only, then neither.
    order.sort_by_key(|&i| match outcomes[i] {
        (true, true) => 0,
        (true, false) => 1,
        (false, true) => 2,
        (false, false) => 3,
    });
    let mut fold = vec![0; episodes.len()];
    for (turn, &i) in order.iter().enumerate() {
        fold[i] = turn % folds;
    }
    Ok((folds, fold))
}

/// The rules swept for a `kind` monitor, from the most reluctant to alarm to the readiest:
/// BCVA's ε × ν for a value monitor; Sirius's β × K (of P = 10) for a failure classifier;
/// α × K for novelty, α around the fitted one in `default`.
pub fn candidates(kind: MonitorKind, default: &Rule) -> Vec<Rule> {
    let ks = (1..=10u32).rev();
    match kind {
        MonitorKind::Value => (0..30)
            .map(|i| -0.95 + 0.05 * f64::from(i))
            .flat_map(|epsilon| {
                [3.0, 2.0, 1.5, 1.0, 0.5, 0.25, 0.1].map(|nu_s| Rule::Bcva { epsilon, nu_s })
            })
            .collect(),
        MonitorKind::Failure => (0..18)
            .map(|i| 0.95 - 0.05 * f64::from(i))
            .flat_map(|beta| {
                ks.clone().map(move |k| Rule::Sirius {
                    beta,
                    alpha: None,
                    k,
                    p: 10,
                })
            })
            .collect(),
        MonitorKind::Novelty => {
            let fitted = match default {
                Rule::Sirius { alpha: Some(a), .. } => *a,
                _ => 1.0,
            };
            [4.0, 3.0, 2.5, 2.0, 1.5, 1.25, 1.0, 0.75, 0.5]
                .iter()
                .flat_map(|m| {
                    ks.clone().map(move |k| Rule::Sirius {
                        beta: 1.0,
                        alpha: Some(m * fitted),
                        k,
                        p: 10,
                    })
                })
                .collect()
        }
    }
}

/// The rule of `candidates` (ordered from the most reluctant to the readiest) that flags the
/// most failed `traces` in time with false alarms on at most `budget` of the successful ones,
/// preferring a rule that waits longer ([`persistence`]) when it flags at most
/// [`RECALL_TOLERANCE`] fewer; of the rules that wait longest, one that flags the most, and
/// of these the most reluctant threshold. The validation stretches are cleaner than a policy's
/// rollouts (`bench monitor`: noisy successful rollouts dip lower than any validation
/// success), so the margin is kept on the side of false alarms: on held-out lift rollouts
/// the most reluctant tie gave 15–20 % false alarms where the middle one gave 45–100 %.
/// When none meets the budget: the one with the fewest false alarms. `None` without
/// candidates.
pub fn choose(candidates: &[Rule], traces: &[Trace], budget: f64) -> Option<RuleFigures> {
    let all: Vec<RuleFigures> = candidates.iter().map(|r| figures(r, traces)).collect();
    let within: Vec<&RuleFigures> = all
        .iter()
        .filter(|f| f.false_alarm_rate <= budget + 1e-9)
        .collect();
    if within.is_empty() {
        return all
            .iter()
            .min_by(|a, b| {
                a.false_alarm_rate
                    .total_cmp(&b.false_alarm_rate)
                    .then(b.recall_1s_ahead.total_cmp(&a.recall_1s_ahead))
            })
            .cloned();
    }
    let best = within
        .iter()
        .map(|f| f.recall_1s_ahead)
        .fold(f64::NEG_INFINITY, f64::max);
    // The rules close enough to the best; of them, those that wait longest.
    let close: Vec<&&RuleFigures> = within
        .iter()
        .filter(|f| f.recall_1s_ahead >= best - RECALL_TOLERANCE - 1e-9)
        .collect();
    let longest = close
        .iter()
        .map(|f| persistence(&f.rule))
        .fold(f64::NEG_INFINITY, f64::max);
    let waiting: Vec<&&RuleFigures> = close
        .into_iter()
        .filter(|f| persistence(&f.rule) >= longest)
        .collect();
    // Of these, the ones that flag the most; of those, the most reluctant (the first).
    let most = waiting
        .iter()
        .map(|f| f.recall_1s_ahead)
        .fold(f64::NEG_INFINITY, f64::max);
    waiting
        .into_iter()
        .find(|f| f.recall_1s_ahead >= most - 1e-9)
        .map(|f| (*f).clone())
}

/// How long a rule's condition must persist before it alarms (BCVA's ν, Sirius's K): a
/// longer one ignores the short dips a noisy rollout makes, so among rules that do equally
/// well the longest is kept.
fn persistence(rule: &Rule) -> f64 {
    match rule {
        Rule::Bcva { nu_s, .. } => *nu_s,
        Rule::Sirius { k, .. } => f64::from(*k),
        Rule::Thrifty { .. } => 0.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trace(success: bool, values: &[f64]) -> Trace {
        let end = (!success).then(|| values.len() as u32 - 1);
        crate::eval::tests::value_trace(success, values, end, 20.0)
    }

    #[test]
    fn the_chosen_rule_flags_failures_early_within_the_false_alarm_budget() {
        // Failures sink to −0.8 four seconds before their end; successes dip to −0.4 for
        // 2.5 s. The seed's ε = −0.15 for 2 s alarms on every success; a calibrated rule must
        // set ε at or below −0.4, or ν above 2.5 s, and ε above −0.8.
        let failing = |i: usize| {
            let mut v = vec![0.2; 40 + i];
            v.extend(vec![-0.8; 80]);
            v
        };
        let succeeding = |i: usize| {
            let mut v = vec![0.3; 30 + i];
            v.extend(vec![-0.4; 50]);
            v.extend(vec![0.6; 30]);
            v
        };
        let traces: Vec<Trace> = (0..5)
            .map(|i| trace(false, &failing(i)))
            .chain((0..5).map(|i| trace(true, &succeeding(i))))
            .collect();
        let default = figures(&Rule::bcva_default(), &traces);
        assert_eq!(default.false_alarm_rate, 1.0);
        let rules = candidates(MonitorKind::Value, &Rule::bcva_default());
        let chosen = choose(&rules, &traces, 0.1).expect("a rule");
        assert_eq!(chosen.false_alarm_rate, 0.0);
        assert_eq!(chosen.recall_1s_ahead, 1.0);
        let Rule::Bcva { epsilon, nu_s } = chosen.rule else {
            panic!("a value monitor's rule is BCVA's: {:?}", chosen.rule)
        };
        assert!(
            epsilon > -0.8 && (epsilon <= -0.4 || nu_s > 2.5),
            "{epsilon} {nu_s}"
        );
    }

    #[test]
    fn with_no_rule_within_budget_the_fewest_false_alarms_win_and_the_user_is_warned() {
        // Successes that look exactly like failures, below every ε swept.
        let traces: Vec<Trace> = (0..4).map(|i| trace(i % 2 == 0, &[-1.0; 80])).collect();
        let rules = candidates(MonitorKind::Value, &Rule::bcva_default());
        let chosen = choose(&rules, &traces, 0.1).expect("a rule");
        assert_eq!(chosen.false_alarm_rate, 1.0);
        assert_eq!(chosen.recall_1s_ahead, 1.0);
        let calibration = Calibration::Calibrated {
            false_alarm_budget: 0.1,
            folds: 2,
            rollouts: None,
            failures: 2,
            successes: 2,
            rules_tried: rules.len(),
            recall_1s_ahead: chosen.recall_1s_ahead,
            false_alarm_rate: chosen.false_alarm_rate,
            median_lead_s: chosen.median_lead_s,
        };
        assert!(
            calibration
                .warning()
                .is_some_and(|w| w.contains("within 10 %"))
        );
    }
}
