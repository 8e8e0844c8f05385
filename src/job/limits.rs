//! What a server accepts: bounds on a job's size checked before it is
//! queued (after mesh files are imported, so every job form is counted
//! alike), each refusal naming the field, the estimate and the limit.

use super::format::Job;
use super::validate::Problem;

/// Bounds of a server (`homogenizer serve --max-elements`, `--max-result-mb`,
/// `--max-job-memory-mb`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Limits {
    /// Fine tets plus coarse tets (of the mesh or the grid).
    pub max_elements: usize,
    /// Largest result the job store can hold, bytes.
    pub max_result_bytes: u64,
    /// Largest estimated peak memory of a run, bytes (`job::estimate_cost`).
    pub max_memory_bytes: u64,
}

impl Limits {
    /// No bound (the CLI).
    pub const NONE: Limits = Limits {
        max_elements: usize::MAX,
        max_result_bytes: u64::MAX,
        max_memory_bytes: u64::MAX,
    };
}

/// Bytes of the result JSON per coarse tet, a lower bound: its 6x6
/// elasticity (36 numbers of up to 24 characters), density and fit report
/// come to 1.1-1.3 kB in the results of the built-in scenes.
const RESULT_BYTES_PER_COARSE_TET: u64 = 1000;
/// Per coarse vertex (three coordinates) and per index of a tet.
const RESULT_BYTES_PER_COARSE_VERTEX: u64 = 60;
/// Per mode (eigenvalue, frequency, residual) and per derivative pair.
const RESULT_BYTES_PER_MODE: u64 = 70;
const RESULT_BYTES_PER_PAIR: u64 = 24;

/// (coarse tets, coarse vertices) of the job's coarse mesh or grid
/// (saturating: a grid's product may overflow).
pub fn coarse_size(job: &Job) -> (u64, u64) {
    match (&job.coarse_mesh, &job.coarse_grid) {
        (Some(mesh), _) => (mesh.tets.len() as u64, mesh.vertices.len() as u64),
        (None, Some(grid)) => {
            let tets = grid.cells.iter().fold(6u64, |acc, &n| acc.saturating_mul(n as u64));
            let vertices = grid
                .cells
                .iter()
                .fold(1u64, |acc, &n| acc.saturating_mul((n as u64).saturating_add(1)));
            (tets, vertices)
        }
        (None, None) => (0, 0),
    }
}

/// Tets of the fine mesh plus tets of the coarse mesh or grid.
pub fn element_count(job: &Job) -> u64 {
    (job.fine_mesh.tets.len() as u64).saturating_add(coarse_size(job).0)
}

/// A lower bound of the result JSON's size, bytes.
pub fn estimated_result_bytes(job: &Job) -> u64 {
    let (tets, vertices) = coarse_size(job);
    let modes = job.method.max_mode_count() as u64;
    tets.saturating_mul(RESULT_BYTES_PER_COARSE_TET)
        .saturating_add(vertices.saturating_mul(RESULT_BYTES_PER_COARSE_VERTEX))
        .saturating_add(modes.saturating_mul(RESULT_BYTES_PER_MODE))
        .saturating_add(modes.saturating_mul(modes).saturating_mul(RESULT_BYTES_PER_PAIR) / 2)
}

fn coarse_field(job: &Job) -> &'static str {
    if job.coarse_mesh.is_some() {
        "coarse_mesh.tets"
    } else {
        "coarse_grid.cells"
    }
}

/// The element bound: checked before validation (whose cost grows with the mesh).
pub fn check_elements(job: &Job, limits: &Limits) -> Option<Problem> {
    let elements = element_count(job);
    (elements > limits.max_elements as u64).then(|| Problem {
        field: if job.fine_mesh.tets.len() > limits.max_elements {
            "fine_mesh.tets".into()
        } else {
            coarse_field(job).into()
        },
        message: format!(
            "the job has {elements} elements ({} fine plus {} coarse tets); this server accepts at most {}",
            job.fine_mesh.tets.len(),
            coarse_size(job).0,
            limits.max_elements
        ),
    })
}

/// The result-size bound.
pub fn check_result_size(job: &Job, limits: &Limits) -> Option<Problem> {
    let bytes = estimated_result_bytes(job);
    (bytes > limits.max_result_bytes).then(|| Problem {
        field: coarse_field(job).into(),
        message: format!(
            "the result would take at least {bytes} bytes ({} coarse tets, about {RESULT_BYTES_PER_COARSE_TET} bytes each); \
             this server stores results of at most {} bytes: use a coarser mesh",
            coarse_size(job).0,
            limits.max_result_bytes
        ),
    })
}
