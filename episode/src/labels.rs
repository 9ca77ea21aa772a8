//! Derived step labels: Sirius's three classes (seed 001 §III-B), computed from what the file
//! already holds (who drove every step, the takeovers, the outcome), so they are written when
//! an episode is finished and can be derived again with another window length.
//!
//! The rule, for an episode of `n` steps and a window of `N` steps:
//! 1. a step the human drove (`action_source = human`) is `intervention`;
//! 2. in the correction protocols (anything but `demo` and `vbt`), the `N` steps before each
//!    takeover (a step whose `intervention` is true after one where it was false, or the
//!    first step) that are not `intervention` are `failure` (the pre-intervention window),
//!    and so are the last `N` non-`intervention` steps of an episode whose label is not a
//!    success;
//! 3. every other step is `normal`.
//!
//! Plain demos and VBT episodes have no policy to blame, so their steps are `normal` or
//! `intervention` by who drove.

use std::collections::BTreeMap;

use super::schema::{ActionSource, MetadataError, Step, StepClass, StepLabel};

/// The protocols whose steps are labelled by who drove alone.
const PLAIN_PROTOCOLS: [&str; 2] = ["demo", "vbt"];

/// The parameters of the labelling rule.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct LabelRule {
    /// Policy steps before a takeover (and at the end of a failed episode) labelled
    /// `failure`.
    pub pre_intervention_steps: u32,
}

impl Default for LabelRule {
    /// A pre-intervention window of 15 steps (seed 001 gives no length; see
    /// `docs/episode-format.md`).
    fn default() -> Self {
        Self {
            pre_intervention_steps: 15,
        }
    }
}

impl LabelRule {
    /// The rule's name in the `labels` record.
    pub const NAME: &'static str = "sirius";

    /// The `labels` record: the rule, its parameters, the class counts and the revision.
    pub fn to_metadata(&self, classes: &[StepClass], revision: u32) -> BTreeMap<String, String> {
        let count = |c: StepClass| classes.iter().filter(|&&k| k == c).count().to_string();
        BTreeMap::from([
            ("rule".to_string(), Self::NAME.to_string()),
            (
                "pre_intervention_steps".to_string(),
                self.pre_intervention_steps.to_string(),
            ),
            ("normal".to_string(), count(StepClass::Normal)),
            ("intervention".to_string(), count(StepClass::Intervention)),
            ("failure".to_string(), count(StepClass::Failure)),
            ("revision".to_string(), revision.to_string()),
        ])
    }

    /// Reads the rule and the revision back from a `labels` record.
    pub fn from_metadata(map: &BTreeMap<String, String>) -> Result<(Self, u32), MetadataError> {
        let number = |key: &'static str| -> Result<u32, MetadataError> {
            let value = map.get(key).ok_or(MetadataError::Missing {
                record: super::schema::record::LABELS,
                key,
            })?;
            value.parse().map_err(|_| MetadataError::Invalid {
                record: super::schema::record::LABELS,
                key,
                value: value.clone(),
                expected: "an unsigned integer",
            })
        };
        Ok((
            Self {
                pre_intervention_steps: number("pre_intervention_steps")?,
            },
            number("revision")?,
        ))
    }
}

/// What the rule needs to know of one step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepDriver {
    /// The step index.
    pub step: u32,
    /// Its simulation time (s).
    pub t: f64,
    /// Who produced the executed action.
    pub source: ActionSource,
    /// h_t: the human drove in the correction protocol's sense.
    pub intervention: bool,
}

impl StepDriver {
    /// The driver facts of a recorded step.
    pub fn of(step: &Step) -> Self {
        Self {
            step: step.step,
            t: step.t,
            source: step.action_source,
            intervention: step.intervention,
        }
    }
}

/// The class of every step of an episode of `protocol` with these steps, labelled a success
/// or not, under `rule` (see the module documentation for the rule).
pub fn derive(
    protocol: &str,
    steps: &[StepDriver],
    success: bool,
    rule: LabelRule,
) -> Vec<StepClass> {
    let mut classes: Vec<StepClass> = steps
        .iter()
        .map(|s| match s.source {
            ActionSource::Human => StepClass::Intervention,
            ActionSource::Policy | ActionSource::Idle => StepClass::Normal,
        })
        .collect();
    if PLAIN_PROTOCOLS.contains(&protocol) {
        return classes;
    }
    let window = rule.pre_intervention_steps as usize;
    let blame = |classes: &mut Vec<StepClass>, end: usize| {
        for class in &mut classes[end.saturating_sub(window)..end] {
            if *class == StepClass::Normal {
                *class = StepClass::Failure;
            }
        }
    };
    let mut previous = false;
    for (i, step) in steps.iter().enumerate() {
        if step.intervention && !previous {
            blame(&mut classes, i);
        }
        previous = step.intervention;
    }
    if !success {
        let n = classes.len();
        blame(&mut classes, n);
    }
    classes
}

/// The `/episode/labels` messages of `steps` with their `classes`.
pub fn step_labels(steps: &[StepDriver], classes: &[StepClass]) -> Vec<StepLabel> {
    steps
        .iter()
        .zip(classes)
        .map(|(s, &class)| StepLabel {
            step: s.step,
            t: s.t,
            class,
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn drivers(pattern: &str) -> Vec<StepDriver> {
        pattern
            .chars()
            .enumerate()
            .map(|(i, c)| StepDriver {
                step: i as u32,
                t: i as f64 * 0.05,
                source: if c == 'h' {
                    ActionSource::Human
                } else {
                    ActionSource::Policy
                },
                intervention: c == 'h',
            })
            .collect()
    }

    fn letters(classes: &[StepClass]) -> String {
        classes
            .iter()
            .map(|c| match c {
                StepClass::Normal => 'n',
                StepClass::Intervention => 'i',
                StepClass::Failure => 'f',
            })
            .collect()
    }

    #[test]
    fn the_window_before_each_takeover_is_failure() {
        let rule = LabelRule {
            pre_intervention_steps: 3,
        };
        let steps = drivers("pppppphhhpppphhpp");
        let classes = derive("hg_dagger", &steps, true, rule);
        assert_eq!(letters(&classes), "nnnfffiiinfffiinn");
    }

    #[test]
    fn a_failed_episode_ends_in_failure_and_windows_stop_at_the_start() {
        let rule = LabelRule {
            pre_intervention_steps: 4,
        };
        let classes = derive("hg_dagger", &drivers("pphhpppppp"), false, rule);
        assert_eq!(letters(&classes), "ffiinnffff");
    }

    #[test]
    fn plain_demos_are_labelled_by_who_drove() {
        let rule = LabelRule::default();
        assert_eq!(
            letters(&derive("demo", &drivers("pppp"), false, rule)),
            "nnnn"
        );
        assert_eq!(
            letters(&derive("vbt", &drivers("hhhh"), true, rule)),
            "iiii"
        );
    }

    #[test]
    fn the_record_round_trips() {
        let rule = LabelRule {
            pre_intervention_steps: 7,
        };
        let classes = [StepClass::Normal, StepClass::Failure];
        let map = rule.to_metadata(&classes, 3);
        assert_eq!(map["failure"], "1");
        assert_eq!(LabelRule::from_metadata(&map), Ok((rule, 3)));
    }
}
