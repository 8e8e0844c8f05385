//! The fidelity table: per scene and method variant, frequencies against
//! the fine modes and the generalisation statics, no dynamic simulation.
//! The fine side (reference modes, fine statics) is computed once per scene.

use serde::{Deserialize, Serialize};

use super::bench::BenchError;
use super::frequencies::{FREQUENCY_MODES, fine_reference, frequency_report};
use super::generalisation::{FineStatics, LoadResult, compare, frame};
use super::variants::Variant;
use crate::job::{Job, ValidJob};
use crate::pipeline::{self, RunOptions};
use crate::result::coarse_model;

/// One variant on one scene.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FidelityRow {
    pub label: String,
    pub t_h_s: Option<f64>,
    pub freq_err_mean: Option<f64>,
    pub freq_err_max: Option<f64>,
    /// Fine modes whose best coarse partner has MAC < 0.5.
    pub unreliable_pairs: Option<usize>,
    pub loads: Vec<LoadResult>,
    /// Why the homogenization or the coarse modes failed (metrics then null).
    pub error: Option<String>,
}

/// The fine model's answer to one generalisation load.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FineLoad {
    pub label: String,
    pub main_deflection_m: Option<f64>,
    pub off_axis: Option<f64>,
    pub error: Option<String>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct SceneFidelity {
    pub scene: String,
    pub fine_elements: usize,
    pub coarse_elements: usize,
    /// `-z` for the bars: the direction from the fixed region to the free end.
    pub axis: Option<String>,
    pub fine_hz: Vec<f64>,
    pub fine_loads: Vec<FineLoad>,
    pub rows: Vec<FidelityRow>,
}

fn finite(x: f64) -> Option<f64> {
    x.is_finite().then_some(x)
}

/// Runs every variant on `job`; without `statics`, frequencies only (no
/// load is solved, `loads` stay empty). `progress(stage, fraction)`.
pub fn fidelity(
    scene: &str,
    job: &Job,
    variants: &[Variant],
    statics: bool,
    progress: &(dyn Fn(&str, f64) + Sync),
) -> Result<SceneFidelity, BenchError> {
    let total = variants.len() as f64 + 1.0;
    progress("fine modes", 0.0);
    let (fine, basis) = fine_reference(job, FREQUENCY_MODES)?;
    progress("fine statics", 0.5 / total);
    let statics = if statics {
        FineStatics::new(job, &fine)
    } else {
        FineStatics::none()
    };
    let mut rows = Vec::new();
    let mut coarse_elements = 0;
    for (k, v) in variants.iter().enumerate() {
        progress(&v.label, (k as f64 + 1.0) / total);
        let mut vjob = job.clone();
        vjob.method = v.method.clone();
        let empty = |why: String| FidelityRow {
            label: v.label.clone(),
            t_h_s: None,
            freq_err_mean: None,
            freq_err_max: None,
            unreliable_pairs: None,
            loads: Vec::new(),
            error: Some(why),
        };
        let result = match ValidJob::new(vjob.clone()) {
            Ok(valid) => pipeline::run(&valid, &RunOptions::default()).map_err(|e| e.to_string()),
            Err(e) => Err(e.to_string()),
        };
        let result = match result {
            Ok(r) => r,
            Err(e) => {
                rows.push(empty(format!("homogenization: {e}")));
                continue;
            }
        };
        coarse_elements = result.elements.len();
        let coarse = match coarse_model(&result) {
            Ok(c) => c,
            Err(e) => {
                rows.push(empty(format!("coarse model: {e}")));
                continue;
            }
        };
        let freq = frequency_report(&vjob, &fine, &basis, &coarse);
        let loads = compare(&vjob, &statics, &coarse);
        let (mean, max, unreliable, error) = match freq {
            Ok(f) => (Some(f.mean), Some(f.max), Some(f.unreliable), None),
            Err(e) => (None, None, None, Some(format!("coarse modes: {e}"))),
        };
        rows.push(FidelityRow {
            label: v.label.clone(),
            t_h_s: Some(result.timings_s.total),
            freq_err_mean: mean,
            freq_err_max: max,
            unreliable_pairs: unreliable,
            loads,
            error,
        });
    }
    progress("done", 1.0);
    let fine_loads = statics
        .loads
        .iter()
        .zip(&statics.runs)
        .zip(statics.fine_summary())
        .map(|((l, r), (main, off))| FineLoad {
            label: l.label.clone(),
            main_deflection_m: finite(main),
            off_axis: finite(off),
            error: r.as_ref().err().cloned(),
        })
        .collect();
    Ok(SceneFidelity {
        scene: scene.to_string(),
        fine_elements: fine.mesh.num_tets(),
        coarse_elements,
        axis: frame(job).map(|f| format!("{}{}", if f.sign > 0.0 { '+' } else { '-' }, ["x", "y", "z"][f.axis])),
        fine_hz: basis.frequencies_hz(),
        fine_loads,
        rows,
    })
}
