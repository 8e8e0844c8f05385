//! `method.target`: the cheapest configuration that meets an accuracy
//! target. Candidates are coarse grids from the coarsest up (the same cell
//! size along every axis of the fine bounding box) and, within a grid,
//! mode counts from the fewest up; each is homogenized (the fine stages
//! come from a cache after the first run of a mode count) and measured by
//! the fast measure, freq_err of the first 10 fine modes (and, reported
//! beside it, the linear static response to the validation load case) (every one of
//! them within the target: the max, and every one MAC-paired above 0.5),
//! until one meets the target. None within the element bound: the most accurate, with a
//! warning naming the best error reached.

use std::collections::HashMap;
use std::sync::Mutex;

use super::frequencies::{FREQUENCY_MODES, fine_reference, frequency_report};
use super::linear_static::LinearStatic;
use crate::job::{CoarseGrid, Job, ValidJob};
use crate::mesh::BoundingBox;
use crate::pipeline::{self, FineCache, FineData, PipelineError, RunOptions};
use crate::result::{HomogenizationResult, PlanCandidate, PlanReport, coarse_model};

/// Cells along the longest side of the fine bounding box, coarsest first
/// (the bars: 2x2x9, 3x3x13, 4x4x17, 5x5x22, ...).
pub const CELLS_ALONG_LONGEST: [usize; 8] = [4, 6, 9, 13, 17, 22, 28, 36];

/// Mode counts tried on each grid, fewest first (the sweep's).
pub const MODE_COUNTS: [usize; 3] = [6, 10, 16];

/// The grid of `n` cells along the longest side of `bbox`, cubes as near
/// as the other sides allow.
pub fn grid_of(bbox: &BoundingBox, n: usize) -> [usize; 3] {
    let size = bbox.max - bbox.min;
    let h = size.max() / n as f64;
    std::array::from_fn(|a| ((size[a] / h).round() as usize).max(1))
}

/// The candidate grids, coarsest first, each with fewer coarse tets than
/// `max_coarse` and than the fine mesh has (a finer coarse mesh is no
/// homogenization).
pub fn candidate_grids(bbox: &BoundingBox, fine_tets: usize, max_coarse: usize) -> Vec<[usize; 3]> {
    let mut out: Vec<[usize; 3]> = Vec::new();
    for n in CELLS_ALONG_LONGEST {
        let g = grid_of(bbox, n);
        let tets = 6 * g[0] * g[1] * g[2];
        if tets > max_coarse.min(fine_tets) {
            break;
        }
        if out.last() != Some(&g) {
            out.push(g);
        }
    }
    out
}

/// The fine stages kept in memory for the planner's runs (in front of the
/// job's own cache, if any).
struct MemoryCache<'a> {
    entries: Mutex<HashMap<String, FineData>>,
    outer: Option<&'a dyn FineCache>,
}

impl FineCache for MemoryCache<'_> {
    fn load(&self, key: &str) -> Option<FineData> {
        let hit = self.entries.lock().ok()?.get(key).cloned();
        hit.or_else(|| self.outer.and_then(|c| c.load(key)))
    }

    fn store(&self, key: &str, data: &FineData) {
        if let Ok(mut e) = self.entries.lock() {
            e.insert(key.to_string(), data.clone());
        }
        if let Some(c) = self.outer {
            c.store(key, data);
        }
    }
}

/// Runs `job`: as given without `method.target`; with one, the cheapest
/// candidate that meets it (its result, with `diagnostics.plan`).
/// `max_elements` bounds fine + coarse tets (the server's `--max-elements`).
pub fn run_job(
    job: &ValidJob,
    options: &RunOptions,
    max_elements: usize,
) -> Result<HomogenizationResult, PipelineError> {
    match &job.method.target {
        None => pipeline::run(job, options),
        Some(t) => plan(job, t.freq_err, options, max_elements),
    }
}

/// The planner (see the module doc).
pub fn plan(
    job: &ValidJob,
    target: f64,
    options: &RunOptions,
    max_elements: usize,
) -> Result<HomogenizationResult, PipelineError> {
    let progress = options.progress.unwrap_or(&|_, _| {});
    progress("plan: fine reference", 0.0);
    let (fine, reference) = fine_reference(job, FREQUENCY_MODES)?;
    let statics = LinearStatic::new(job, &fine);
    let fine_tets = fine.mesh.num_tets();
    let max_coarse = max_elements.saturating_sub(fine_tets);
    let grids = candidate_grids(&fine.mesh.bounding_box(), fine_tets, max_coarse);
    let counts: Vec<usize> = match job.method.max_frequency_hz {
        Some(_) => vec![job.method.modes], // the band decides the count
        None => MODE_COUNTS.to_vec(),
    };
    let cache = MemoryCache {
        entries: Mutex::new(HashMap::new()),
        outer: options.cache,
    };
    let run_options = RunOptions {
        cache: Some(&cache),
        ..*options
    };
    let mut candidates = Vec::new();
    let mut best: Option<(f64, HomogenizationResult)> = None;
    let total = (grids.len() * counts.len()).max(1) as f64;
    'grids: for cells in &grids {
        for &modes in &counts {
            progress(
                &format!("plan: {}x{}x{}, {modes} modes", cells[0], cells[1], cells[2]),
                candidates.len() as f64 / total,
            );
            let candidate_job = configured(job, *cells, modes);
            let (candidate, result) = measure(
                &candidate_job,
                &Reference {
                    fine: &fine,
                    modes: &reference,
                    statics: statics.as_ref(),
                },
                target,
                &run_options,
            )?;
            let met = candidate.meets_target;
            let err = candidate.freq_err_max.unwrap_or(f64::INFINITY);
            candidates.push(candidate);
            if let Some(r) = result
                && best.as_ref().is_none_or(|(e, _)| err < *e || met)
            {
                best = Some((err, r));
            }
            if met {
                break 'grids;
            }
        }
    }
    let Some((best_err, mut result)) = best else {
        return Err(PipelineError::Plan(format!(
            "method.target: no candidate could be homogenized (tried {}; coarse grids {:?})",
            candidates.len(),
            grids
        )));
    };
    let met = best_err <= target;
    let chosen = candidates
        .iter()
        .rposition(|c| c.freq_err_max == Some(best_err))
        .unwrap_or(0);
    if !met {
        result.warnings.push(format!(
            "method.target: no candidate reached freq_err {target} within {} coarse elements; the best reached {best_err:.4} ({}x{}x{} cells, {} modes), which is returned",
            max_coarse.min(fine_tets),
            candidates[chosen].coarse_cells[0],
            candidates[chosen].coarse_cells[1],
            candidates[chosen].coarse_cells[2],
            candidates[chosen].modes,
        ));
    }
    result.diagnostics.plan = Some(PlanReport {
        target_freq_err: target,
        met,
        chosen,
        best_freq_err: best_err,
        candidates,
        max_coarse_elements: max_coarse.min(fine_tets),
    });
    progress("plan", 1.0);
    Ok(result)
}

/// What candidates are measured against, computed once.
struct Reference<'a> {
    fine: &'a crate::fem::FemModel,
    modes: &'a crate::modal::ModalBasis,
    statics: Option<&'a LinearStatic>,
}

/// `job` on a coarse grid of `cells` with `modes` modes, no target.
fn configured(job: &Job, cells: [usize; 3], modes: usize) -> ValidJob {
    let mut j = job.clone();
    j.coarse_mesh = None;
    j.coarse_grid = Some(CoarseGrid { cells });
    if j.method.max_frequency_hz.is_none() {
        j.method.modes = modes;
    }
    j.method.target = None;
    ValidJob::new(j).expect("a valid job on another grid and mode count stays valid")
}

/// One candidate homogenized and measured; a candidate whose homogenization
/// or coarse modal analysis fails is reported, not fatal (a coarser grid
/// may have too few DOFs for the modes), except a cancel.
fn measure(
    job: &ValidJob,
    reference: &Reference,
    target: f64,
    options: &RunOptions,
) -> Result<(PlanCandidate, Option<HomogenizationResult>), PipelineError> {
    let cells = job.coarse_grid.as_ref().map_or([0; 3], |g| g.cells);
    let mut candidate = PlanCandidate {
        coarse_cells: cells,
        coarse_elements: 6 * cells.iter().product::<usize>(),
        modes: job.method.modes,
        t_h_s: 0.0,
        freq_err_mean: None,
        freq_err_max: None,
        unreliable_pairs: 0,
        static_err_linear: None,
        meets_target: false,
        failure: None,
    };
    let outcome = pipeline::run(job, options).and_then(|r| {
        let coarse = coarse_model(&r)?;
        let report = frequency_report(job, reference.fine, reference.modes, &coarse)?;
        candidate.static_err_linear = reference.statics.and_then(|s| s.error(job, &coarse));
        Ok((r, report))
    });
    match outcome {
        Ok((r, report)) => {
            candidate.modes = r.modes.eigenvalues.len();
            candidate.t_h_s = r.timings_s.total;
            candidate.freq_err_mean = Some(report.mean);
            candidate.freq_err_max = Some(report.max);
            candidate.unreliable_pairs = report.unreliable;
            candidate.meets_target = report.max <= target && report.unreliable == 0;
            Ok((candidate, Some(r)))
        }
        Err(e @ PipelineError::Cancelled { .. }) => Err(e),
        Err(e) => {
            candidate.failure = Some(e.to_string());
            Ok((candidate, None))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn grids_of_the_bars_box_go_from_coarse_to_fine_within_the_bound() {
        let bbox = BoundingBox {
            min: Vector3::zeros(),
            max: Vector3::new(0.08, 0.08, 0.34),
        };
        assert_eq!(grid_of(&bbox, 13), [3, 3, 13]);
        let grids = candidate_grids(&bbox, 13056, 2000);
        assert_eq!(grids, vec![[1, 1, 4], [1, 1, 6], [2, 2, 9], [3, 3, 13], [4, 4, 17]]);
        assert!(candidate_grids(&bbox, 13056, 10).is_empty());
    }
}
