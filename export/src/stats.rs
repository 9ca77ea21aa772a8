//! LeRobot's per-feature statistics: `min`, `max`, `mean`, `std` (population), `count` and the
//! quantiles `q01`, `q10`, `q50`, `q90`, `q99`, per dimension of a vector feature and per
//! channel of an image (its values scaled to 0-1).
//!
//! Vector quantiles are exact (numpy's linear interpolation over the sorted values, where
//! LeRobot estimates them from a 5000-bin histogram); image quantiles come from the exact
//! 256-bin histogram of 8-bit values. NaN marks an absent value (the policy's action on a
//! step no policy ran) and is left out.

use serde_json::{Map, Value, json};

/// The quantiles LeRobot computes, with their names.
pub const QUANTILES: [(f64, &str); 5] = [
    (0.01, "q01"),
    (0.10, "q10"),
    (0.50, "q50"),
    (0.90, "q90"),
    (0.99, "q99"),
];

/// Statistics of one feature: each entry has one value per dimension (channel).
#[derive(Clone, Debug, PartialEq)]
pub struct FeatureStats {
    /// Smallest value.
    pub min: Vec<f64>,
    /// Largest value.
    pub max: Vec<f64>,
    /// Mean.
    pub mean: Vec<f64>,
    /// Population standard deviation.
    pub std: Vec<f64>,
    /// Rows (frames) the statistics are over.
    pub count: i64,
    /// The [`QUANTILES`], in order, each per dimension.
    pub quantiles: Vec<Vec<f64>>,
    /// Whether this is an image's (shape `[3, 1, 1]` in LeRobot's files).
    pub image: bool,
}

impl FeatureStats {
    /// The statistics of `rows` rows of `width` values each (`values.len() == rows × width`);
    /// NaN values are left out (a dimension with none is NaN throughout).
    pub fn of_vectors(values: &[f32], width: usize) -> Self {
        let rows = values.len().checked_div(width).unwrap_or(0);
        let mut stats = FeatureStats {
            min: Vec::with_capacity(width),
            max: Vec::with_capacity(width),
            mean: Vec::with_capacity(width),
            std: Vec::with_capacity(width),
            count: 0,
            quantiles: vec![Vec::with_capacity(width); QUANTILES.len()],
            image: false,
        };
        let mut counted = 0;
        for d in 0..width {
            let mut column: Vec<f64> = (0..rows)
                .map(|r| f64::from(values[r * width + d]))
                .filter(|v| !v.is_nan())
                .collect();
            column.sort_by(f64::total_cmp);
            counted = counted.max(column.len());
            let n = column.len() as f64;
            let mean = column.iter().sum::<f64>() / n;
            let var = column.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
            stats.min.push(column.first().copied().unwrap_or(f64::NAN));
            stats.max.push(column.last().copied().unwrap_or(f64::NAN));
            stats.mean.push(mean);
            stats.std.push(var.sqrt());
            for (q, (p, _)) in QUANTILES.iter().enumerate() {
                stats.quantiles[q].push(quantile_sorted(&column, *p));
            }
        }
        stats.count = counted as i64;
        stats
    }

    /// The statistics of an image feature from its per-channel histograms of 8-bit values
    /// over `frames` frames, scaled to 0-1 as LeRobot's are.
    pub fn of_histograms(histograms: &[[u64; 256]; 3], frames: i64) -> Self {
        let mut stats = FeatureStats {
            min: Vec::new(),
            max: Vec::new(),
            mean: Vec::new(),
            std: Vec::new(),
            count: frames,
            quantiles: vec![Vec::new(); QUANTILES.len()],
            image: true,
        };
        for h in histograms {
            let n: u64 = h.iter().sum();
            let first = h.iter().position(|&c| c > 0);
            let last = h.iter().rposition(|&c| c > 0);
            let scale = |v: usize| v as f64 / 255.0;
            let nf = n as f64;
            let mean = h
                .iter()
                .enumerate()
                .map(|(v, &c)| scale(v) * c as f64)
                .sum::<f64>()
                / nf;
            let var = h
                .iter()
                .enumerate()
                .map(|(v, &c)| (scale(v) - mean).powi(2) * c as f64)
                .sum::<f64>()
                / nf;
            stats.min.push(first.map_or(f64::NAN, scale));
            stats.max.push(last.map_or(f64::NAN, scale));
            stats.mean.push(mean);
            stats.std.push(var.sqrt());
            for (q, (p, _)) in QUANTILES.iter().enumerate() {
                stats.quantiles[q].push(quantile_histogram(h, *p) / 255.0);
            }
        }
        stats
    }

    /// The statistics as LeRobot's `stats.json` holds them (`[3, 1, 1]` per entry for an
    /// image), or `None` if any is NaN (a feature with no value at all; JSON has no NaN).
    pub fn to_json(&self) -> Option<Value> {
        let mut entries: Vec<(&str, &Vec<f64>)> = vec![
            ("min", &self.min),
            ("max", &self.max),
            ("mean", &self.mean),
            ("std", &self.std),
        ];
        for (q, (_, name)) in QUANTILES.iter().enumerate() {
            entries.push((name, &self.quantiles[q]));
        }
        if entries
            .iter()
            .any(|(_, v)| v.iter().any(|x| !x.is_finite()))
        {
            return None;
        }
        let mut map = Map::new();
        for (name, values) in entries {
            let value = if self.image {
                json!(values.iter().map(|v| [[*v]]).collect::<Vec<_>>())
            } else {
                json!(values)
            };
            map.insert(name.to_string(), value);
        }
        map.insert("count".to_string(), json!([self.count]));
        Some(Value::Object(map))
    }

    /// The statistics as named entries with their values, in `stats.json`'s order (`count`
    /// as a float): the episodes table's `stats/<feature>/<stat>` columns.
    pub fn entries(&self) -> Vec<(&'static str, Vec<f64>)> {
        let mut entries = vec![
            ("min", self.min.clone()),
            ("max", self.max.clone()),
            ("mean", self.mean.clone()),
            ("std", self.std.clone()),
        ];
        for (q, (_, name)) in QUANTILES.iter().enumerate() {
            entries.push((name, self.quantiles[q].clone()));
        }
        entries
    }
}

/// numpy's default (linear) quantile of sorted values; NaN for none.
fn quantile_sorted(sorted: &[f64], p: f64) -> f64 {
    match sorted.len() {
        0 => f64::NAN,
        1 => sorted[0],
        n => {
            let h = p * (n - 1) as f64;
            let lo = h.floor() as usize;
            let hi = (lo + 1).min(n - 1);
            sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
        }
    }
}

/// The same quantile of the values a histogram of 0-255 counts, without expanding it.
fn quantile_histogram(h: &[u64; 256], p: f64) -> f64 {
    let n: u64 = h.iter().sum();
    if n == 0 {
        return f64::NAN;
    }
    let position = p * (n - 1) as f64;
    let at = |rank: u64| -> f64 {
        let mut seen = 0;
        for (v, &c) in h.iter().enumerate() {
            seen += c;
            if rank < seen {
                return v as f64;
            }
        }
        255.0
    };
    let lo = position.floor() as u64;
    let (a, b) = (at(lo), at((lo + 1).min(n - 1)));
    a + (position - lo as f64) * (b - a)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn vector_statistics_match_numpys() {
        // numpy: np.quantile([0, 1, 2, 3, 10], [.01, .1, .5, .9, .99]) = [.04, .4, 2, 7.2, 9.72]
        let s = FeatureStats::of_vectors(&[0.0, 1.0, 2.0, 3.0, 10.0], 1);
        assert_eq!(s.count, 5);
        assert_eq!((s.min[0], s.max[0], s.mean[0]), (0.0, 10.0, 3.2));
        let q: Vec<f64> = s.quantiles.iter().map(|q| q[0]).collect();
        for (got, want) in q.iter().zip([0.04, 0.4, 2.0, 7.2, 9.72]) {
            assert!((got - want).abs() < 1e-9, "{q:?}");
        }
        assert!((s.std[0] - 3.54400902933387).abs() < 1e-9, "{}", s.std[0]);
    }

    #[test]
    fn absent_values_are_left_out_and_a_feature_with_none_has_no_json() {
        let s = FeatureStats::of_vectors(&[1.0, f32::NAN, 3.0, f32::NAN], 2);
        assert_eq!((s.mean[0], s.count), (2.0, 2));
        assert!(s.mean[1].is_nan());
        assert!(s.to_json().is_none());
    }

    #[test]
    fn histogram_quantiles_equal_those_of_the_expanded_values() {
        let values: Vec<u8> = (0..1000u32).map(|i| ((i * 37) % 256) as u8).collect();
        let mut h = [[0u64; 256]; 3];
        for &v in &values {
            for c in &mut h {
                c[v as usize] += 1;
            }
        }
        let from_histogram = FeatureStats::of_histograms(&h, 1);
        let scaled: Vec<f32> = values.iter().map(|&v| f32::from(v) / 255.0).collect();
        let exact = FeatureStats::of_vectors(&scaled, 1);
        for q in 0..QUANTILES.len() {
            assert!((from_histogram.quantiles[q][0] - exact.quantiles[q][0]).abs() < 1e-6);
        }
        assert!((from_histogram.mean[2] - exact.mean[0]).abs() < 1e-6);
        let json = from_histogram.to_json().unwrap();
        assert_eq!(json["mean"].as_array().unwrap().len(), 3);
        assert!(json["mean"][0][0][0].is_f64());
    }
}
