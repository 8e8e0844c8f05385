//! Statistics of samples: quantiles, means, and the distribution summary of
//! the JSON report.

use serde_json::{Value, json};

/// Nearest-rank quantile of sorted samples.
pub fn q(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((sorted.len() as f64 - 1.0) * p).round() as usize]
}

pub fn sorted(mut v: Vec<f64>) -> Vec<f64> {
    v.sort_by(f64::total_cmp);
    v
}

/// The median of unsorted samples.
pub fn median(v: Vec<f64>) -> f64 {
    q(&sorted(v), 0.5)
}

pub fn mean(v: &[f64]) -> f64 {
    v.iter().sum::<f64>() / v.len() as f64
}

pub fn dist(v: &[f64]) -> Value {
    let s = sorted(v.to_vec());
    json!({
        "n": s.len(),
        "mean": mean(&s),
        "min": s.first().copied().unwrap_or(f64::NAN),
        "p50": q(&s, 0.5),
        "p90": q(&s, 0.9),
        "p99": q(&s, 0.99),
        "max": s.last().copied().unwrap_or(f64::NAN),
    })
}
