//! Ask-for-help rules: what turns a monitor's per-step outputs into an alarm.
//!
//! - **BCVA** (seed 000 §IV-C): the value `V(s) < ε` for `ν` consecutive steps. The seed's
//!   `ε = −0.15`, `ν = 20` were at 10 Hz (2 s); counts are kept in seconds here and turned
//!   into steps at the control rate (40 steps at 20 Hz).
//! - **Sirius** (seed 001 Table I): a step is flagged when its failure probability exceeds
//!   `β` or its novelty exceeds `α`; the alarm is `K` flagged among the last `P` steps
//!   (`K = 5`, `P = 10`, `β = 0.6`; the seed's `α = 0.06` is in its latent units, so `α` here
//!   comes from the fitted novelty model).
//! - **ThriftyDAgger** (seed 002): ask when novelty `> δ_h` or risk `> β_h` (risk: the failure
//!   probability, or `(1 − V) / 2` for a value monitor); control returns when the human's and
//!   the policy's actions agree, `‖a_r − a_h‖² < δ_r`, and risk `< β_r` (decided by the
//!   robot-gated protocol, which sees both actions). Thresholds can be set from quantiles of
//!   a dataset's outputs for a target intervention budget α ([`thrifty_from_budget`]).

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

use crate::file::MonitorKind;

/// What a monitor says about one step.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Outputs {
    /// The estimated value V(s) in [-1, 1].
    pub value: Option<f64>,
    /// The probability of the `failure` class.
    pub failure_probability: Option<f64>,
    /// Distance to the nearest known-good state (standardised units).
    pub novelty: Option<f64>,
}

impl Outputs {
    /// The first output that is NaN or infinite, with its name ("value", "failure
    /// probability", "novelty"): a rule would never alarm on it.
    pub fn first_non_finite(&self) -> Option<(&'static str, f64)> {
        [
            ("value", self.value),
            ("failure probability", self.failure_probability),
            ("novelty", self.novelty),
        ]
        .into_iter()
        .find_map(|(name, v)| v.filter(|v| !v.is_finite()).map(|v| (name, v)))
    }

    /// ThriftyDAgger's risk: the failure probability, else `(1 − V) / 2`.
    pub fn risk(&self) -> Option<f64> {
        self.failure_probability
            .or(self.value.map(|v| (1.0 - v) / 2.0))
    }
}

/// An ask-for-help rule and its thresholds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Rule {
    /// `V < epsilon` for `nu_s` seconds.
    Bcva {
        /// The value threshold ε.
        epsilon: f64,
        /// How long V must stay below ε (s).
        nu_s: f64,
    },
    /// `k` of the last `p` steps flagged (failure probability > β or novelty > α).
    Sirius {
        /// The failure-probability threshold β.
        beta: f64,
        /// The novelty threshold α (`None`: novelty is not used).
        alpha: Option<f64>,
        /// Flagged steps needed.
        k: u32,
        /// The window (steps at 20 Hz; scaled to the control rate).
        p: u32,
    },
    /// ThriftyDAgger's switching rule.
    Thrifty {
        /// Novelty above which the robot asks for help (`None`: a monitor without novelty,
        /// which asks on risk alone).
        delta_h: Option<f64>,
        /// Risk above which it asks.
        beta_h: f64,
        /// Squared action disagreement below which control may return.
        delta_r: f64,
        /// Risk below which control may return.
        beta_r: f64,
    },
}

impl Rule {
    /// BCVA's rule with the seed's thresholds.
    pub fn bcva_default() -> Self {
        Self::Bcva {
            epsilon: -0.15,
            nu_s: 2.0,
        }
    }

    /// Sirius's rule with the seed's thresholds (`alpha` from the novelty model, if any).
    pub fn sirius_default(alpha: Option<f64>) -> Self {
        Self::Sirius {
            beta: 0.6,
            alpha,
            k: 5,
            p: 10,
        }
    }

    /// Refuses thresholds no rule can run on: a non-finite threshold, a duration that is not
    /// positive, a K-of-P window with K of 0 or above P; the problem in words.
    pub fn check(&self) -> Result<(), String> {
        let finite = |name: &str, v: f64| {
            if v.is_finite() {
                Ok(())
            } else {
                Err(format!(
                    "its rule's {name} is {v}, not a number it can compare to"
                ))
            }
        };
        match self {
            Self::Bcva { epsilon, nu_s } => {
                finite("epsilon", *epsilon)?;
                finite("nu_s", *nu_s)?;
                if *nu_s <= 0.0 {
                    return Err(format!("its rule's nu_s is {nu_s} s: it must be positive"));
                }
            }
            Self::Sirius { beta, alpha, k, p } => {
                finite("beta", *beta)?;
                if let Some(a) = alpha {
                    finite("alpha", *a)?;
                }
                if *k == 0 || k > p {
                    return Err(format!(
                        "its rule asks for k = {k} of the last p = {p} steps: k must be 1 to p"
                    ));
                }
            }
            Self::Thrifty {
                delta_h,
                beta_h,
                delta_r,
                beta_r,
            } => {
                if let Some(d) = delta_h {
                    finite("delta_h", *d)?;
                }
                finite("beta_h", *beta_h)?;
                finite("delta_r", *delta_r)?;
                finite("beta_r", *beta_r)?;
            }
        }
        Ok(())
    }

    /// The rule's name.
    pub fn name(&self) -> &'static str {
        match self {
            Self::Bcva { .. } => "bcva",
            Self::Sirius { .. } => "sirius",
            Self::Thrifty { .. } => "thrifty",
        }
    }

    /// The threshold a chart of a `kind` monitor's output draws, named as the rule names it
    /// (`ε`, `β`, `α`, `δ_h`, `β_h`; for a value monitor under ThriftyDAgger's rule, risk
    /// above β_h is V below 1 − 2β_h).
    pub fn chart_threshold(&self, kind: MonitorKind) -> (&'static str, f64) {
        match (self, kind) {
            (Self::Bcva { epsilon, .. }, _) => ("ε", *epsilon),
            (Self::Sirius { alpha: Some(a), .. }, MonitorKind::Novelty) => ("α", *a),
            (Self::Sirius { beta, .. }, _) => ("β", *beta),
            (
                Self::Thrifty {
                    delta_h: Some(d), ..
                },
                MonitorKind::Novelty,
            ) => ("δ_h", *d),
            (Self::Thrifty { beta_h, .. }, MonitorKind::Value) => ("1 − 2β_h", 1.0 - 2.0 * beta_h),
            (Self::Thrifty { beta_h, .. }, _) => ("β_h", *beta_h),
        }
    }

    /// What a verdict's counter means under this rule, for the operator.
    pub fn describe_count(&self, count: u32, needed: u32) -> String {
        match self {
            Self::Bcva { .. } => format!("below ε for {count}/{needed} steps"),
            Self::Sirius { .. } => format!("{count} of the last P flagged (K = {needed})"),
            Self::Thrifty { .. } => format!("{count}/{needed}"),
        }
    }
}

/// Steps at `hz` in `seconds` (at least 1).
fn steps_in(seconds: f64, hz: f64) -> u32 {
    (seconds * hz).round().max(1.0) as u32
}

/// A rule's state along an episode.
#[derive(Clone, Debug)]
pub struct RuleState {
    rule: Rule,
    /// Control rate (Hz) of the steps it sees.
    hz: f64,
    /// BCVA: consecutive steps below ε.
    below: u32,
    /// Sirius: the last P steps' flags.
    window: VecDeque<bool>,
}

/// The rule's verdict on a step.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Verdict {
    /// The rule fires: ask for help.
    pub alarm: bool,
    /// The rule's counter (BCVA: consecutive steps below ε; Sirius: flagged steps in the
    /// window) and what it must reach.
    pub count: u32,
    /// What the counter must reach for an alarm.
    pub needed: u32,
}

impl RuleState {
    /// `rule` for steps at `hz`.
    pub fn new(rule: Rule, hz: f64) -> Self {
        Self {
            rule,
            hz,
            below: 0,
            window: VecDeque::new(),
        }
    }

    /// The rule.
    pub fn rule(&self) -> &Rule {
        &self.rule
    }

    /// Starts a new episode.
    pub fn reset(&mut self) {
        self.below = 0;
        self.window.clear();
    }

    /// Takes in one step's outputs.
    pub fn update(&mut self, outputs: &Outputs) -> Verdict {
        match &self.rule {
            Rule::Bcva { epsilon, nu_s } => {
                let needed = steps_in(*nu_s, self.hz);
                let low = outputs.value.is_some_and(|v| v < *epsilon);
                self.below = if low { self.below + 1 } else { 0 };
                Verdict {
                    alarm: self.below >= needed,
                    count: self.below,
                    needed,
                }
            }
            Rule::Sirius { beta, alpha, k, p } => {
                let scale = self.hz / 20.0;
                let window = ((f64::from(*p) * scale).round() as usize).max(1);
                let needed = ((f64::from(*k) * scale).round() as u32).max(1);
                let flagged = outputs.failure_probability.is_some_and(|f| f > *beta)
                    || matches!((alpha, outputs.novelty), (Some(a), Some(n)) if n > *a);
                self.window.push_back(flagged);
                while self.window.len() > window {
                    self.window.pop_front();
                }
                let count = self.window.iter().filter(|&&f| f).count() as u32;
                Verdict {
                    alarm: count >= needed,
                    count,
                    needed,
                }
            }
            Rule::Thrifty {
                delta_h, beta_h, ..
            } => {
                let ask = delta_h.is_some_and(|d| outputs.novelty.is_some_and(|n| n > d))
                    || outputs.risk().is_some_and(|r| r > *beta_h);
                Verdict {
                    alarm: ask,
                    count: u32::from(ask),
                    needed: 1,
                }
            }
        }
    }

    /// ThriftyDAgger's return condition: the actions agree and the risk is low (other rules
    /// return control only by the human's hand-back).
    pub fn may_return(&self, outputs: &Outputs, policy: &[f32], human: &[f32]) -> bool {
        match &self.rule {
            Rule::Thrifty {
                delta_r, beta_r, ..
            } => {
                let disagreement: f64 = policy
                    .iter()
                    .zip(human)
                    .map(|(a, b)| f64::from(a - b).powi(2))
                    .sum();
                disagreement < *delta_r && outputs.risk().is_some_and(|r| r < *beta_r)
            }
            _ => false,
        }
    }
}

/// ThriftyDAgger's thresholds for an intervention budget: asking on the `(1 − budget)`
/// quantile of the dataset's novelty and risk, so about `budget` of the steps would ask;
/// returning below their medians (the slides' "medians of empirical data").
pub fn thrifty_from_budget(novelty: &[f64], risk: &[f64], budget: f64, delta_r: f64) -> Rule {
    let q = (1.0 - budget).clamp(0.0, 1.0);
    Rule::Thrifty {
        delta_h: quantile(novelty, q),
        beta_h: quantile(risk, q).unwrap_or(1.0),
        delta_r,
        beta_r: quantile(risk, 0.5).unwrap_or(0.5),
    }
}

/// The `q` quantile of `values` (nearest rank), `None` when empty.
pub fn quantile(values: &[f64], q: f64) -> Option<f64> {
    let mut sorted: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
    if sorted.is_empty() {
        return None;
    }
    sorted.sort_by(f64::total_cmp);
    let rank = ((q.clamp(0.0, 1.0) * (sorted.len() - 1) as f64).round()) as usize;
    Some(sorted[rank])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thresholds_no_rule_can_run_on_are_refused() {
        assert!(Rule::bcva_default().check().is_ok());
        let never = Rule::Bcva {
            epsilon: -0.15,
            nu_s: -1.0,
        };
        assert!(never.check().is_err_and(|e| e.contains("nu_s is -1")));
        let nan = Rule::Bcva {
            epsilon: f64::NAN,
            nu_s: 2.0,
        };
        assert!(nan.check().is_err_and(|e| e.contains("epsilon is NaN")));
        let none_needed = Rule::Sirius {
            beta: 0.6,
            alpha: None,
            k: 0,
            p: 10,
        };
        assert!(
            none_needed
                .check()
                .is_err_and(|e| e.contains("k must be 1 to p"))
        );
    }

    fn value(v: f64) -> Outputs {
        Outputs {
            value: Some(v),
            ..Outputs::default()
        }
    }

    #[test]
    fn bcva_fires_after_nu_seconds_below_epsilon_and_resets_above() {
        // 0.2 s at 20 Hz: 4 steps.
        let mut state = RuleState::new(
            Rule::Bcva {
                epsilon: -0.15,
                nu_s: 0.2,
            },
            20.0,
        );
        let alarms: Vec<bool> = [-0.2, -0.3, -0.5, -0.2, -0.4, 0.0, -0.9, -0.9]
            .iter()
            .map(|&v| state.update(&value(v)).alarm)
            .collect();
        assert_eq!(
            alarms,
            [false, false, false, true, true, false, false, false]
        );
        // The seed's 20 frames at 10 Hz are 40 steps at 20 Hz.
        let state = RuleState::new(Rule::bcva_default(), 20.0);
        let mut s = state.clone();
        let verdict = s.update(&value(-1.0));
        assert_eq!(verdict.needed, 40);
    }

    #[test]
    fn sirius_needs_k_of_the_last_p() {
        let mut state = RuleState::new(
            Rule::Sirius {
                beta: 0.6,
                alpha: Some(2.0),
                k: 3,
                p: 5,
            },
            20.0,
        );
        let step = |p: f64, n: f64| Outputs {
            failure_probability: Some(p),
            novelty: Some(n),
            ..Outputs::default()
        };
        let flags = [
            step(0.9, 0.0),
            step(0.1, 0.0),
            step(0.1, 3.0), // novel
            step(0.1, 0.0),
            step(0.7, 0.0), // third flag within 5
            step(0.1, 0.0),
            step(0.1, 0.0), // the first flag has left the window
        ];
        let verdicts: Vec<(bool, u32)> = flags
            .iter()
            .map(|o| {
                let v = state.update(o);
                (v.alarm, v.count)
            })
            .collect();
        assert_eq!(
            verdicts,
            [
                (false, 1),
                (false, 1),
                (false, 2),
                (false, 2),
                (true, 3),
                (false, 2),
                (false, 2)
            ]
        );
    }

    #[test]
    fn thrifty_asks_on_novelty_or_risk_and_returns_when_the_actions_agree() {
        let rule = Rule::Thrifty {
            delta_h: Some(1.0),
            beta_h: 0.5,
            delta_r: 0.01,
            beta_r: 0.2,
        };
        let mut state = RuleState::new(rule, 20.0);
        let ask = |n: f64, p: f64| Outputs {
            novelty: Some(n),
            failure_probability: Some(p),
            ..Outputs::default()
        };
        assert!(!state.update(&ask(0.5, 0.1)).alarm);
        assert!(state.update(&ask(1.5, 0.1)).alarm);
        assert!(state.update(&ask(0.5, 0.7)).alarm);
        assert!(state.may_return(&ask(0.5, 0.1), &[0.1, 0.0], &[0.15, 0.0]));
        assert!(!state.may_return(&ask(0.5, 0.1), &[0.1, 0.0], &[0.4, 0.0]));
        assert!(!state.may_return(&ask(0.5, 0.3), &[0.1, 0.0], &[0.1, 0.0]));
    }

    #[test]
    fn a_budget_sets_the_thresholds_from_quantiles() {
        let novelty: Vec<f64> = (0..100).map(f64::from).collect();
        let risk: Vec<f64> = (0..100).map(|i| f64::from(i) / 100.0).collect();
        let Rule::Thrifty {
            delta_h,
            beta_h,
            beta_r,
            ..
        } = thrifty_from_budget(&novelty, &risk, 0.1, 0.01)
        else {
            panic!("a thrifty rule")
        };
        assert_eq!(delta_h, Some(89.0));
        assert!((beta_h - 0.89).abs() < 1e-9);
        assert!((beta_r - 0.5).abs() < 0.011);
    }
}
