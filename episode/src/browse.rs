//! Browsing a listing: which rows a filter keeps and in what order a column sorts them, for
//! the window's episode browser (and anything else that shows a dataset as a table).

use std::cmp::Ordering;

use super::listing::{EpisodeRow, Listing, ListingProblem};
use super::schema::Termination;

/// A column of the episode table.
#[derive(Clone, Copy, Debug, PartialEq, Eq, strum::EnumIter, strum::IntoStaticStr)]
#[strum(serialize_all = "snake_case")]
pub enum Column {
    /// The episode id (the file name).
    Id,
    /// The task.
    Task,
    /// The robot.
    Robot,
    /// The protocol.
    Protocol,
    /// The collection round.
    Round,
    /// Who drove.
    Operator,
    /// How it ended (termination).
    Outcome,
    /// The failure reason.
    Reason,
    /// Control steps.
    Steps,
    /// Takeovers.
    Interventions,
    /// Simulated duration.
    Duration,
    /// File size.
    Size,
    /// When recording started.
    Date,
    /// Label revisions.
    Revision,
    /// The determinism check's verdict.
    Replay,
}

/// What a filter keeps: every field that is set must match.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RowFilter {
    /// Only episodes that ended so.
    pub termination: Option<Termination>,
    /// Only this protocol.
    pub protocol: Option<String>,
    /// Only this collection round.
    pub round: Option<u32>,
    /// Only this failure reason.
    pub reason: Option<String>,
    /// Only this operator.
    pub operator: Option<String>,
    /// Text anywhere in the id, task, robot, protocol, operator or reason (case-insensitive).
    pub text: String,
}

impl RowFilter {
    /// Whether the filter keeps `row`.
    pub fn keeps(&self, row: &EpisodeRow) -> bool {
        let text = self.text.trim().to_lowercase();
        self.termination.is_none_or(|t| row.termination == t)
            && self.protocol.as_ref().is_none_or(|p| &row.protocol == p)
            && self.round.is_none_or(|r| row.round == r)
            && self
                .reason
                .as_ref()
                .is_none_or(|r| &row.failure_reason == r)
            && self.operator.as_ref().is_none_or(|o| &row.operator == o)
            && (text.is_empty()
                || [
                    &row.episode_id,
                    &row.task,
                    &row.robot,
                    &row.protocol,
                    &row.operator,
                    &row.failure_reason,
                ]
                .iter()
                .any(|f| f.to_lowercase().contains(&text)))
    }

    /// Whether the filter keeps a row that is not a readable episode: only while no field
    /// is set (problems and recordings in progress are shown unless the operator narrows).
    pub fn keeps_problems(&self) -> bool {
        *self == RowFilter::default()
    }
}

fn compare(a: &EpisodeRow, b: &EpisodeRow, column: Column) -> Ordering {
    match column {
        Column::Id => a.episode_id.cmp(&b.episode_id),
        Column::Task => a.task.cmp(&b.task),
        Column::Robot => a.robot.cmp(&b.robot),
        Column::Protocol => a.protocol.cmp(&b.protocol),
        Column::Round => a.round.cmp(&b.round),
        Column::Operator => a.operator.cmp(&b.operator),
        Column::Outcome => a.termination.name().cmp(b.termination.name()),
        Column::Reason => a.failure_reason.cmp(&b.failure_reason),
        Column::Steps => a.steps.cmp(&b.steps),
        Column::Interventions => a.interventions.cmp(&b.interventions),
        Column::Duration => a.duration_s.total_cmp(&b.duration_s),
        Column::Size => a.size_bytes.cmp(&b.size_bytes),
        Column::Date => a.start_time_ns.cmp(&b.start_time_ns),
        Column::Revision => a.relabels.cmp(&b.relabels),
        Column::Replay => a.replay_passed.cmp(&b.replay_passed),
    }
}

/// The indices into `listing.rows` that `filter` keeps, sorted by `column` (descending when
/// asked; ties by file name); rows that are not readable episodes come last, by name.
pub fn select(
    listing: &Listing,
    filter: &RowFilter,
    column: Column,
    descending: bool,
) -> Vec<usize> {
    let mut episodes: Vec<(usize, &EpisodeRow)> = listing
        .rows
        .iter()
        .enumerate()
        .filter_map(|(i, (_, row))| row.as_ref().ok().map(|r| (i, r)))
        .filter(|(_, r)| filter.keeps(r))
        .collect();
    episodes.sort_by(|(i, a), (j, b)| {
        let order = compare(a, b, column);
        let order = if descending { order.reverse() } else { order };
        order.then(i.cmp(j))
    });
    let problems = listing
        .rows
        .iter()
        .enumerate()
        .filter(|(_, (_, row))| row.is_err() && filter.keeps_problems())
        .map(|(i, _)| i);
    episodes
        .into_iter()
        .map(|(i, _)| i)
        .chain(problems)
        .collect()
}

/// A problem row in a few words, for a table cell.
pub fn problem_text(problem: &ListingProblem) -> String {
    match problem {
        ListingProblem::Unreadable(e) => format!("unreadable: {e}"),
        ListingProblem::Unfinished(_) => {
            "unfinished: recovered the next time the dataset opens".into()
        }
        ListingProblem::Recording { pid } => match pid {
            Some(pid) => format!("being recorded (process {pid})"),
            None => "being recorded".into(),
        },
        ListingProblem::NotAFile(why) => why.clone(),
    }
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeSet;
    use std::path::PathBuf;

    use super::*;

    fn row(id: &str, protocol: &str, termination: Termination, steps: u32) -> EpisodeRow {
        EpisodeRow {
            episode_id: id.into(),
            task: "lift".into(),
            robot: "arm7".into(),
            start_time_ns: 0,
            protocol: protocol.into(),
            // The VBT episode is of a later round.
            round: u32::from(protocol == "vbt"),
            operator: "ana".into(),
            success: termination == Termination::Success,
            termination,
            failure_reason: String::new(),
            steps,
            duration_s: steps as f64 / 20.0,
            interventions: 0,
            size_bytes: 1,
            labeler: "task".into(),
            relabels: 0,
            images: 0,
            replay_passed: None,
            branch: None,
        }
    }

    #[test]
    fn a_filter_keeps_matching_rows_sorted_and_problems_last_unless_narrowed() {
        let listing = Listing {
            rows: vec![
                (
                    PathBuf::from("a.mcap"),
                    Ok(row("a", "demo", Termination::Success, 30)),
                ),
                (
                    PathBuf::from("b.mcap.part"),
                    Err(ListingProblem::Recording { pid: Some(7) }),
                ),
                (
                    PathBuf::from("c.mcap"),
                    Ok(row("c", "vbt", Termination::Failure, 10)),
                ),
                (
                    PathBuf::from("d.mcap"),
                    Ok(row("d", "demo", Termination::Timeout, 20)),
                ),
            ],
            files: Vec::new(),
            description: Ok(None),
            duplicate_ids: BTreeSet::new(),
            verified: vec![None; 4],
        };
        let all = RowFilter::default();
        assert_eq!(
            select(&listing, &all, Column::Steps, false),
            vec![2, 3, 0, 1]
        );
        assert_eq!(
            select(&listing, &all, Column::Steps, true),
            vec![0, 3, 2, 1]
        );
        let demos = RowFilter {
            protocol: Some("demo".into()),
            ..RowFilter::default()
        };
        assert_eq!(select(&listing, &demos, Column::Id, false), vec![0, 3]);
        let round_1 = RowFilter {
            round: Some(1),
            ..RowFilter::default()
        };
        assert_eq!(select(&listing, &round_1, Column::Id, false), vec![2]);
        assert_eq!(
            select(&listing, &all, Column::Round, true)[0],
            2,
            "the later round first"
        );
        let text = RowFilter {
            text: "VB".into(),
            ..RowFilter::default()
        };
        assert_eq!(select(&listing, &text, Column::Id, false), vec![2]);
        assert_eq!(
            problem_text(&ListingProblem::Recording { pid: Some(7) }),
            "being recorded (process 7)"
        );
    }
}
