//! Frame times of the window, and the figures `--stats` writes.

use std::time::Instant;

use tandem_protocols::stats::Rolling;
use tandem_session::runner::LoopStats;

/// Frames shown in the HUD's plot.
const PLOT_FRAMES: usize = 240;
/// Frames per plotted point: the plot shows the slowest of each group, so spikes stay
/// visible with a quarter of the line segments (a software rasteriser pays per triangle).
const PLOT_GROUP: usize = 4;
/// Frames left out of the figures at start-up (pipelines compiled, first images uploaded).
pub const WARMUP_FRAMES: u64 = 30;

/// Time between successive frames.
pub struct FrameStats {
    last: Option<Instant>,
    times: Rolling,
    count: u64,
}

impl Default for FrameStats {
    fn default() -> Self {
        Self {
            last: None,
            times: Rolling::new(4096),
            count: 0,
        }
    }
}

impl FrameStats {
    /// Marks the end of a frame.
    pub fn tick(&mut self) {
        let now = Instant::now();
        if let Some(last) = self.last.filter(|_| self.count >= WARMUP_FRAMES) {
            self.times.push((now - last).as_secs_f64() * 1e3);
        }
        self.last = Some(now);
        self.count += 1;
    }

    /// Frames drawn so far.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// A frame-time percentile (ms) over the last 4096 frames after the warm-up.
    pub fn percentile(&self, q: f64) -> f64 {
        self.times.percentile(q)
    }

    /// The slowest frame time (ms) of each group of [`PLOT_GROUP`] among the most recent
    /// [`PLOT_FRAMES`] frames, oldest first, with the index of the group's first frame.
    pub fn recent_peaks(&self) -> Vec<[f64; 2]> {
        let recent: Vec<f64> = self
            .times
            .samples()
            .skip(self.times.len().saturating_sub(PLOT_FRAMES))
            .collect();
        recent
            .chunks(PLOT_GROUP)
            .enumerate()
            .map(|(i, group)| {
                let peak = group.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                [(i * PLOT_GROUP) as f64, peak]
            })
            .collect()
    }

    /// The figures of a run.
    pub fn report(
        &self,
        control: &LoopStats,
        size: egui::Vec2,
        adapter: &str,
    ) -> serde_json::Value {
        serde_json::json!({
            "frames": self.count,
            "warmup_frames_excluded": WARMUP_FRAMES,
            "window_px": [size.x.round(), size.y.round()],
            "adapter": adapter,
            "frame_ms_p50": self.percentile(0.5),
            "frame_ms_p99": self.percentile(0.99),
            "control_hz": 1.0 / control.period.max(1e-9),
            "control_steps": control.steps,
            "control_jitter_ms_p50": control.jitter_p50_ms,
            "control_jitter_ms_p99": control.jitter_p99_ms,
            "control_step_ms_p50": control.step_p50_ms,
            "control_step_ms_p99": control.step_p99_ms,
            "control_overruns": control.overruns,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_plot_keeps_each_groups_slowest_frame() {
        let mut stats = FrameStats::default();
        // 1 ms frames with a 30 ms spike every 10th; only the last PLOT_FRAMES are plotted.
        for i in 0..2 * PLOT_FRAMES {
            stats.times.push(if i % 10 == 0 { 30.0 } else { 1.0 });
        }
        let peaks = stats.recent_peaks();
        assert_eq!(peaks.len(), PLOT_FRAMES / PLOT_GROUP);
        assert_eq!(peaks[0][0], 0.0);
        assert_eq!(peaks[1][0], PLOT_GROUP as f64);
        let spikes = peaks.iter().filter(|p| p[1] == 30.0).count();
        // 24 spikes among the last 240 frames, at most one per group of 4.
        assert_eq!(spikes, PLOT_FRAMES / 10);
        assert!(peaks.iter().all(|p| p[1] == 30.0 || p[1] == 1.0));
    }
}
