//! Seed ranges run by parallel jobs (`--jobs N` of `record` and `eval`): the seeds are split
//! into N contiguous ranges, each run on a thread of its own with its own engine (its own
//! world, policy connection and renderer), and the results come back in seed order. A
//! range is also the unit a batch scheduler runs when collection outgrows one machine: one
//! array job per range, `--seed FIRST --episodes COUNT` (README, "Many machines").

use std::ops::Range;

use anyhow::Context;

/// The seeds `first .. first + count`, refused when they run past the largest seed.
pub fn seeds(first: u64, count: u64) -> anyhow::Result<Range<u64>> {
    let end = first.checked_add(count).with_context(|| {
        format!(
            "--seed {first} with --episodes {count} runs past the largest seed ({})",
            u64::MAX
        )
    })?;
    Ok(first..end)
}

/// `seeds` split into at most `jobs` contiguous ranges of nearly equal length.
pub fn split(seeds: Range<u64>, jobs: usize) -> Vec<Range<u64>> {
    let count = seeds.end - seeds.start;
    let jobs = (jobs.max(1) as u64).min(count.max(1));
    let (base, extra) = (count / jobs, count % jobs);
    let mut start = seeds.start;
    (0..jobs)
        .map(|i| {
            let length = base + u64::from(i < extra);
            let range = start..start + length;
            start += length;
            range
        })
        .filter(|r| !r.is_empty())
        .collect()
}

/// Runs `job` on each of the ranges `seeds` splits into, in parallel; its results,
/// in seed order. The first job that fails stops the run with its error (the others finish
/// the episode they are in: what they recorded stays).
pub fn run<T: Send>(
    seeds: Range<u64>,
    jobs: usize,
    job: impl Fn(Range<u64>) -> anyhow::Result<Vec<T>> + Sync,
) -> anyhow::Result<Vec<T>> {
    let ranges = split(seeds, jobs);
    if ranges.len() <= 1 {
        return ranges
            .into_iter()
            .map(&job)
            .try_fold(Vec::new(), |mut all, part| {
                all.extend(part?);
                anyhow::Ok(all)
            });
    }
    let outcomes: Vec<anyhow::Result<Vec<T>>> = std::thread::scope(|scope| {
        let handles: Vec<_> = ranges
            .into_iter()
            .map(|range| {
                let job = &job;
                scope.spawn(move || job(range))
            })
            .collect();
        handles
            .into_iter()
            .map(|h| {
                h.join()
                    .unwrap_or_else(|_| Err(anyhow::anyhow!("a job panicked (see the log)")))
            })
            .collect()
    });
    let mut all = Vec::new();
    for outcome in outcomes {
        all.extend(outcome?);
    }
    Ok(all)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_split_into_contiguous_ranges_of_nearly_equal_length() {
        assert_eq!(split(10..17, 2), vec![10..14, 14..17]);
        assert_eq!(split(0..2, 4), vec![0..1, 1..2]);
        assert_eq!(split(5..6, 1), vec![5..6]);
        let results = run(0..9, 3, |r| Ok(r.collect::<Vec<_>>())).expect("runs");
        assert_eq!(results, (0..9).collect::<Vec<_>>());
        assert!(seeds(u64::MAX - 1, 3).is_err());
    }
}
