//! Rolling percentiles of timings (control-loop jitter, step and frame times).

use std::collections::VecDeque;

/// The last `capacity` samples of a timing, with percentiles over them.
#[derive(Clone, Debug)]
pub struct Rolling {
    samples: VecDeque<f64>,
    capacity: usize,
}

impl Rolling {
    /// An empty window of `capacity` samples.
    pub fn new(capacity: usize) -> Self {
        Self {
            samples: VecDeque::with_capacity(capacity),
            capacity: capacity.max(1),
        }
    }

    /// Adds a sample, dropping the oldest once the window is full.
    pub fn push(&mut self, value: f64) {
        if self.samples.len() == self.capacity {
            self.samples.pop_front();
        }
        self.samples.push_back(value);
    }

    /// The `q` quantile (0-1, nearest rank) of the samples held; 0 when there are none.
    pub fn percentile(&self, q: f64) -> f64 {
        if self.samples.is_empty() {
            return 0.0;
        }
        let mut sorted: Vec<f64> = self.samples.iter().copied().collect();
        sorted.sort_by(f64::total_cmp);
        let rank = ((q.clamp(0.0, 1.0) * sorted.len() as f64).ceil() as usize).max(1);
        sorted[rank - 1]
    }

    /// Samples held.
    pub fn len(&self) -> usize {
        self.samples.len()
    }

    /// Whether no sample is held.
    pub fn is_empty(&self) -> bool {
        self.samples.is_empty()
    }

    /// The samples held, oldest first.
    pub fn samples(&self) -> impl Iterator<Item = f64> + '_ {
        self.samples.iter().copied()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_are_nearest_rank_over_the_window() {
        let mut r = Rolling::new(100);
        assert_eq!(r.percentile(0.5), 0.0);
        for i in 1..=200 {
            r.push(i as f64);
        }
        // Only 101..=200 are held.
        assert_eq!(r.len(), 100);
        assert_eq!(r.percentile(0.5), 150.0);
        assert_eq!(r.percentile(0.99), 199.0);
        assert_eq!(r.percentile(1.0), 200.0);
    }
}
