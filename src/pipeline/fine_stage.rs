//! The fine-model stages: FEM, modal analysis and (for `nonlinear-modal`)
//! modal derivatives, or their data from the cache.

use std::time::Instant;

use super::cache::{FineData, FineTimings, ShapeModes, fine_cache_key};
use super::scene_stage;
use super::{PipelineError, RunOptions};
use crate::fem::{BlockSolve, FemModel, NarrowSparse};
use crate::job::{self, MethodName, TrainingSet, ValidJob};
use crate::modal::{self, FineSystem, ModalError, ModalOptions};

/// Up to this many free DOFs (~100k fine tets) the harmonic fields are
/// solved concurrently with the modal analysis (two sparse factors alive).
const CONCURRENT_HARMONIC_MAX_DOFS: usize = 60_000;

/// The modal analysis' result: the basis and what solves with K0 − σM.
type ModalResult<'a> = Result<(modal::ModalBasis, K0Solver<'a>), ModalError>;

/// What solves with K0 − σM after the modal analysis: its factor, or
/// (the factorisation-free path) K0's multigrid and block CG.
enum K0Solver<'a> {
    Factor(crate::fem::SparseCholesky),
    Multigrid(modal::MultigridSolver<'a>),
}

impl K0Solver<'_> {
    fn as_solve(&self) -> &dyn BlockSolve {
        match self {
            K0Solver::Factor(f) => f,
            K0Solver::Multigrid(m) => m,
        }
    }
}

/// Which solver the fine stage uses (`HOMOGENIZER_FINE_SOLVER`): `direct`
/// (the sparse factorisation), `multigrid` (the factorisation-free path,
/// `modal::modal_basis_factor_free`, where it applies: a clamped body, no
/// frequency band, no scene-aware training) or `auto` (the default): the
/// factorisation unless its factor would not fit in the memory budget.
/// The factorisation is the faster path at every size measured (bar-swing
/// refined, README "The factorisation-free path": 104k to 1M fine tets),
/// the multigrid the leaner one (its memory grows as n, the factor's as
/// n^1.4), so the multigrid takes over where the factor could not be held.
fn factor_free(job: &ValidJob, system: &FineSystem, scene_aware: bool) -> bool {
    let applies = !scene_aware
        && job.method.max_frequency_hz.is_none()
        && modal::expected_rigid_modes(&system.model.mesh, &system.dofs) == 0;
    applies
        && match std::env::var("HOMOGENIZER_FINE_SOLVER").as_deref().map(str::trim) {
            Ok("direct") => false,
            Ok("multigrid") => true,
            _ => 8 * crate::job::factor_entries(system.dofs.num_free() as u64, 0) > factor_budget_bytes(),
        }
}

/// The memory a fine factor may take: `HOMOGENIZER_FACTOR_BUDGET_MB`, or
/// half of the machine's memory (the factor is ~80 % of the direct path's
/// peak: 6.3 of 7.9 GiB at 1M fine tets).
fn factor_budget_bytes() -> u64 {
    if let Some(mb) = std::env::var("HOMOGENIZER_FACTOR_BUDGET_MB")
        .ok()
        .and_then(|v| v.trim().parse::<u64>().ok())
    {
        return mb << 20;
    }
    let total_kb = std::fs::read_to_string("/proc/meminfo").ok().and_then(|text| {
        text.lines()
            .find(|l| l.starts_with("MemTotal:"))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|v| v.parse::<u64>().ok())
    });
    // without /proc (not Linux): 8 GiB, the budget of the smallest machine measured
    total_kb.map_or(8 << 30, |kb| (kb << 10) / 2)
}

/// The six harmonic fields of the free body, when solved here.
type HarmonicFields = Option<Vec<Vec<f64>>>;

/// The fine model and its modal data.
pub struct FineStage {
    pub model: FemModel,
    pub data: FineData,
    /// Whether `data` came from the cache.
    pub cache_hit: bool,
    pub cache_key: String,
}

/// FEM, modal analysis and (for `nonlinear-modal`) modal derivatives, read
/// from / written to `options.cache` when given, checking `options.cancel`
/// between the stages.
pub fn fine_stage(job: &ValidJob, options: &RunOptions) -> Result<FineStage, PipelineError> {
    let (progress, cancelled, cache) = (options.progress(), options.cancel(), options.cache);
    let check = |stage: &'static str| {
        if cancelled() {
            Err(PipelineError::Cancelled { stage })
        } else {
            Ok(())
        }
    };
    let t = Instant::now();
    progress("fem", 0.0);
    let model = job::fine_model(job)?;
    let cache_key = fine_cache_key(job);
    if let Some(data) = cache.and_then(|c| c.load(&cache_key)) {
        progress("fem", 1.0);
        return Ok(FineStage {
            model,
            data,
            cache_hit: true,
            cache_key,
        });
    }
    let fixed = job::fixed_vertices(job);
    let mut system = FineSystem::new_cancellable(model, &fixed, cancelled).map_err(cancel_in("fem"))?;
    // K0 and M hold the structure themselves, and nothing below assembles
    // a matrix on the pattern (the derivatives' forces are vectors): its
    // CSC structure and element slots (0.36 GiB at 1M fine tets) would sit
    // beside the fine factor to the end
    system.pattern.release_matrix();
    progress("fem", 1.0);
    let fem = t.elapsed().as_secs_f64();

    check("fem")?;
    let t = Instant::now();
    progress("modes", 0.0);
    let scene_aware = job.method.training_set == TrainingSet::Scene && job.scene_load_case().is_some();
    let modes = mode_count(job, &system, scene_aware);
    let (modal_basis, harmonic, mut narrow) = if factor_free(job, &system, scene_aware) {
        modes_and_harmonic_fields_factor_free(job, &system, modes, cancelled)
    } else {
        modes_and_harmonic_fields(job, &mut system, modes, cancelled)?
    };
    if scene_aware && let Some(k) = narrow.take() {
        // the scene's responses multiply with K0 itself
        system.stiffness = crate::fem::widen(k);
    }
    crate::fem::memory_note("modal analysis done");
    let (mut basis, factor) = modal_basis.map_err(cancel_in("modes"))?;
    // before the derivatives: everything downstream then depends on the
    // degenerate eigenspaces, not on the basis the solver returned in them
    modal::canonicalize_clusters(&system, &mut basis);
    let scene = match &factor {
        K0Solver::Factor(f) if scene_aware => Some(scene_stage::select(job, &system, &mut basis, f)),
        _ => None,
    };
    let shape_modes = split_shape_modes(&mut basis, job);
    progress("modes", 1.0);
    let modes = t.elapsed().as_secs_f64();

    check("modes")?;
    let t = Instant::now();
    let pairs = match job.method.name {
        MethodName::NonlinearModal => modal::derivative_pairs(&basis.eigenvalues, job.method.derivative_cutoff),
        _ => Vec::new(),
    };
    progress("derivatives", 0.0);
    let k0: &dyn modal::Stiffness = match &narrow {
        Some(k) => k,
        None => &system.stiffness,
    };
    let derivatives = modal::modal_derivatives_cancellable(k0, &system, &basis, factor.as_solve(), &pairs, cancelled)
        .map_err(cancel_in("derivatives"))?;
    check("derivatives")?;
    let gravity = modal::gravity_responses(&system, &basis, factor.as_solve());
    progress("derivatives", 1.0);
    let timings = FineTimings {
        fem,
        modes,
        derivatives: t.elapsed().as_secs_f64(),
    };
    let data = FineData {
        basis,
        derivatives,
        gravity,
        harmonic,
        timings,
        scene,
        shape_modes,
    };
    if let Some(cache) = cache {
        cache.store(&cache_key, &data);
    }
    Ok(FineStage {
        model: system.model,
        data,
        cache_hit: false,
        cache_key,
    })
}

/// How many fine modes the modal analysis finds: the training modes, the
/// scene-aware candidates, or the correction's shape-only modes above them.
fn mode_count(job: &ValidJob, system: &FineSystem, scene_aware: bool) -> usize {
    // the elastic modes the model has (a pass over its components: only
    // where more modes than `method.modes` are wanted)
    let available = || {
        system
            .dofs
            .num_free()
            .saturating_sub(modal::expected_rigid_modes(&system.model.mesh, &system.dofs))
    };
    let wanted = job.method.fine_mode_count();
    if scene_aware {
        scene_stage::candidate_count(job.method.modes, available())
    } else if wanted > job.method.modes {
        // the training modes and the correction's shape-only modes above them
        wanted.min(available()).max(job.method.modes)
    } else {
        job.method.modes
    }
}

/// The modes above `method.modes` (with a mode count), taken out of
/// `basis`: the fit, the derivatives and everything but the correction's
/// shape rows see the training modes alone.
fn split_shape_modes(basis: &mut modal::ModalBasis, job: &ValidJob) -> ShapeModes {
    let keep = job.method.modes;
    if job.method.max_frequency_hz.is_some() || basis.modes.len() <= keep {
        return ShapeModes::default();
    }
    basis.residuals.truncate(keep);
    ShapeModes {
        eigenvalues: basis.eigenvalues.split_off(keep),
        modes: basis.modes.split_off(keep),
    }
}

/// The modal basis (and K0's factor) and the harmonic fields (`None` when
/// the method does not need them or they failed: the fit then solves them).
fn modes_and_harmonic_fields(
    job: &ValidJob,
    system: &mut FineSystem,
    modes: usize,
    cancelled: &(dyn Fn() -> bool + Sync),
) -> Result<(ModalResult<'static>, HarmonicFields, Option<NarrowSparse>), PipelineError> {
    let needs_harmonic = job.method.fit_options().needs_harmonic_fields();
    // K0 with u32 indices from the shared factorisation through the
    // derivatives: the harmonic fields' products with the free body's K
    // (K0 and its border), the Lanczos run's (K0 ψ of the residuals) and
    // the derivatives' residuals; the same loops over the same entries
    let mut narrow = if share_factor(system, needs_harmonic && job.method.max_frequency_hz.is_none()) {
        crate::fem::narrow(&mut system.stiffness)
    } else {
        None
    };
    let shared = match &narrow {
        Some(k0) => modal::shared_factor(system, k0, cancelled).map_err(cancel_in("modes"))?,
        None => None,
    };
    let tol = ModalOptions::default().tol;
    let (modal_basis, harmonic, narrow) = if let Some(shared) = shared {
        // one factorisation: K0's is the leading block of the free body's;
        // the free body's matrices are dropped before the Lanczos run
        let modal::SharedFactor {
            free,
            factor,
            k0,
            system: clamped,
            setup_s,
            numeric_s,
        } = shared;
        let harmonic = crate::fit::harmonic_displacements_with(&clamped.model.mesh, &free, &factor, cancelled).ok();
        drop((free, factor));
        // K0's solves need only the leading block: the clamped DOFs' rows
        // and columns go, in place (`SparseCholesky::compacted`; ~0.75 GiB
        // of the factor's 7.2 at 1M fine tets), and with them the bordered
        // analysis; `HOMOGENIZER_COMPACT_FACTOR=0` keeps the view (to measure)
        let k0 = if std::env::var("HOMOGENIZER_COMPACT_FACTOR").is_ok_and(|v| v.trim() == "0") {
            k0
        } else {
            k0.compacted()
        };
        // the Lanczos run (the factor, K0, M and the basis; below the
        // factorisation's end once the factor is compacted) assembles nothing either: the
        // shape gradients and the pattern's colouring, released by
        // `shared_factor`, are rebuilt bit for bit after it; the allocator
        // hands back what the factorisation left free
        crate::fem::release_free_memory();
        crate::fem::memory_note(&format!(
            "harmonic fields done, the free body dropped, K0's factor of {} values",
            k0.stored_values()
        ));
        let options = ModalOptions { modes, tol };
        let cost = (1, setup_s + numeric_s);
        let basis = match &narrow {
            Some(k) => modal::modal_basis_with_k0(k.as_ref(), system, &options, (0.0, k0), cost, cancelled),
            None => modal::modal_basis_with_factor(system, &options, (0.0, k0), cost, cancelled),
        }
        .map(|(b, f)| (b, K0Solver::Factor(f)));
        system.model.restore_shape();
        system.pattern.restore(&system.model.mesh);
        (basis, harmonic, narrow)
    } else {
        drop(shared);
        if let Some(k) = narrow.take() {
            system.stiffness = crate::fem::widen(k);
        }
        // a shared factorisation that did not apply released them
        system.model.restore_shape();
        system.pattern.restore(&system.model.mesh);
        let system: &FineSystem = system;
        let modal_basis = || {
            match job.method.max_frequency_hz {
                Some(hz) => modal::modal_basis_in_band(system, hz, tol, cancelled),
                None => modal::modal_basis_cancellable(system, &ModalOptions { modes, tol }, cancelled),
            }
            .map(|(b, f)| (b, K0Solver::Factor(f)))
        };
        // The harmonic fields (a factorisation of the free body's K and six
        // solves, ~0.35 s of bar-swing's 2.3 s) do not depend on the modes: on
        // a small model they run beside the modal analysis, whose Lanczos
        // iterations leave a core idle; on a big one after it, so the two
        // factors are never held at once (peak memory).
        let harmonic_fields = || {
            job.method
                .fit_options()
                .needs_harmonic_fields()
                .then(|| crate::fit::harmonic_displacements(&system.model, cancelled).ok())
                .flatten()
        };
        if system.dofs.num_free() <= CONCURRENT_HARMONIC_MAX_DOFS {
            let (basis, harmonic) = rayon::join(modal_basis, harmonic_fields);
            (basis, harmonic, None)
        } else {
            let harmonic = harmonic_fields();
            (modal_basis(), harmonic, None)
        }
    };
    Ok((modal_basis, harmonic, narrow))
}

/// [`modes_and_harmonic_fields`] without a factorisation: the modes by
/// LOBPCG, then the harmonic fields by the projected CG on the free body's
/// multigrid (one hierarchy alive at a time).
fn modes_and_harmonic_fields_factor_free<'a>(
    job: &ValidJob,
    system: &FineSystem,
    modes: usize,
    cancelled: &'a (dyn Fn() -> bool + Sync),
) -> (ModalResult<'a>, HarmonicFields, Option<NarrowSparse>) {
    let options = ModalOptions {
        modes,
        ..ModalOptions::default()
    };
    let harmonic = job
        .method
        .fit_options()
        .needs_harmonic_fields()
        .then(|| {
            let (free, preconditioner) = modal::free_body_multigrid(&system.model, cancelled).ok()?;
            crate::fit::harmonic_displacements_with(&system.model.mesh, &free, &preconditioner, cancelled).ok()
        })
        .flatten();
    crate::fem::memory_note("harmonic fields done (multigrid)");
    let basis = modal::modal_basis_factor_free(system, &options, cancelled).map(|(b, s)| (b, K0Solver::Multigrid(s)));
    (basis, harmonic, None)
}

/// Whether the modes and the harmonic fields share one factorisation
/// ([`modal::shared_factor`]): where both are needed (`wanted`; not with a
/// frequency band, which factors on its own) from
/// [`modal::SHARED_FACTOR_MIN_DOFS`] on; `HOMOGENIZER_SHARED_FACTOR=0`
/// turns it off (to measure against the two factorisations).
fn share_factor(system: &FineSystem, wanted: bool) -> bool {
    let off = std::env::var("HOMOGENIZER_SHARED_FACTOR").is_ok_and(|v| v.trim() == "0");
    wanted && !off && system.dofs.num_free() >= modal::SHARED_FACTOR_MIN_DOFS
}

/// A cancel seen inside a fine stage's numerics is a cancel of that stage.
fn cancel_in(stage: &'static str) -> impl Fn(ModalError) -> PipelineError {
    move |e| match e {
        ModalError::Cancelled => PipelineError::Cancelled { stage },
        e => e.into(),
    }
}
