//! The fine stages' data (modes, derivatives, gravity responses) and
//! where they are kept between runs, by a content hash of what they depend
//! on.

use std::path::Path;

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::job::{self, Job, MethodName};
use crate::modal::{self, ModalBasis, ModalDerivative};

/// Bump when the cached data or how it is computed changes.
const CACHE_FORMAT: u32 = 5;

/// Wall times of the fine-model stages, seconds.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct FineTimings {
    pub fem: f64,
    pub modes: f64,
    pub derivatives: f64,
}

/// What the fine-model stages produce: depends only on the fine mesh,
/// materials, boundary, mode count and derivative selection.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct FineData {
    pub basis: ModalBasis,
    pub derivatives: Vec<ModalDerivative>,
    /// Unit-gravity responses (none for free-floating bodies).
    #[serde(default)]
    pub gravity: Option<modal::GravityResponses>,
    /// KMOD09's six harmonic displacements of the free body, where the
    /// method reads them (`None`: not needed, or their solve failed and
    /// the fit stage reports why).
    #[serde(default)]
    pub harmonic: Option<Vec<Vec<f64>>>,
    pub timings: FineTimings,
    /// The scene-aware training data (`method.training_set` `scene`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scene: Option<super::scene_stage::SceneTraining>,
    /// The fine modes past `basis` (the training modes) that the
    /// correction's shape rows use (`job::Method::fine_mode_count`).
    #[serde(default)]
    pub shape_modes: ShapeModes,
}

/// Fine modes above the training ones, ascending, M-orthonormal, full DOF
/// vectors: the correction matches their Rayleigh quotients alone.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct ShapeModes {
    pub eigenvalues: Vec<f64>,
    pub modes: Vec<Vec<f64>>,
}

/// The content hash the fine stages are cached under.
pub fn fine_cache_key(job: &Job) -> String {
    #[derive(Serialize)]
    struct Key<'a> {
        format: u32,
        version: &'a str,
        fine_mesh: &'a job::FineMesh,
        fixed: Vec<usize>,
        modes: usize,
        derivative_cutoff: Option<f64>,
        // absent without a band: the keys of count-based jobs are unchanged
        #[serde(skip_serializing_if = "Option::is_none")]
        max_frequency_hz: Option<f64>,
        // the fine modes computed: method.modes and any shape-only ones
        shape_modes: usize,
        // the load case a scene-aware set is made from; absent otherwise
        #[serde(skip_serializing_if = "Option::is_none")]
        scene: Option<&'a job::LoadCase>,
    }
    let key = Key {
        format: CACHE_FORMAT,
        version: env!("CARGO_PKG_VERSION"),
        fine_mesh: &job.fine_mesh,
        fixed: job::fixed_vertices(job),
        modes: if job.method.max_frequency_hz.is_some() {
            0
        } else {
            job.method.modes
        },
        shape_modes: job.method.fine_mode_count(),
        max_frequency_hz: job.method.max_frequency_hz,
        scene: job
            .scene_load_case()
            .filter(|_| job.method.training_set == job::TrainingSet::Scene),
        derivative_cutoff: (job.method.name == MethodName::NonlinearModal).then_some(job.method.derivative_cutoff),
    };
    let bytes = serde_json::to_vec(&key).expect("key serialises");
    Sha256::digest(&bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// Where the fine stages' data are kept between runs, by content hash
/// ([`fine_cache_key`]): a local directory ([`DirCache`]) for the CLI, the
/// database for the service (so every node reuses any node's work).
pub trait FineCache: Sync {
    /// `None` when absent or unreadable: the stages are recomputed.
    fn load(&self, key: &str) -> Option<FineData>;
    /// A failed store only costs the reuse.
    fn store(&self, key: &str, data: &FineData);
}

/// The cache as files `fine-<key>.json` in a directory (created on first
/// store; several processes may share it).
pub struct DirCache {
    pub dir: std::path::PathBuf,
}

impl DirCache {
    pub fn new(dir: &Path) -> Self {
        Self { dir: dir.to_path_buf() }
    }

    fn file(&self, key: &str) -> std::path::PathBuf {
        self.dir.join(format!("fine-{key}.json"))
    }
}

impl FineCache for DirCache {
    fn load(&self, key: &str) -> Option<FineData> {
        let text = std::fs::read(self.file(key)).ok()?;
        serde_json::from_slice(&text).ok()
    }

    fn store(&self, key: &str, data: &FineData) {
        write_cache(&self.file(key), data);
    }
}

/// Atomic (temp file + rename); a failed write only costs the reuse.
fn write_cache(file: &Path, data: &FineData) {
    let Ok(bytes) = serde_json::to_vec(data) else { return };
    if let Some(dir) = file.parent() {
        let _ = std::fs::create_dir_all(dir);
    }
    // unique per writer: the service's workers share one cache directory
    static WRITER: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let n = WRITER.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let tmp = file.with_extension(format!("tmp{}-{n}", std::process::id()));
    if std::fs::write(&tmp, bytes).is_ok() {
        let _ = std::fs::rename(&tmp, file);
    }
}
