//! Sparse Cholesky (LLᵀ) of a symmetric positive-definite matrix on a
//! `SparsePattern`, with the symbolic analysis done once and reused for
//! every refactorisation of the same pattern (faer's low-level API, so the
//! fill-reducing ordering can be ours: [`super::ordering`]).
//!
//! Every analysis and factorisation keeps what it cost ([`SymbolicProfile`],
//! [`SparseCholesky::numeric_s`], [`SparseCholesky::solve_stats`]); with the
//! environment variable `HOMOGENIZER_PROFILE` set, each factorisation prints
//! its line to stderr when it is dropped.

use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering as Atomic};
use std::sync::{Arc, OnceLock};
use std::time::Instant;

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::solvers::LltError;
use faer::perm::PermRef;
use faer::sparse::linalg::cholesky::supernodal::{self, SupernodalLltRef};
use faer::sparse::linalg::cholesky::{
    CholeskySymbolicParams, LltRef, SymbolicCholesky, SymbolicCholeskyRaw, SymmetricOrdering,
    factorize_symbolic_cholesky,
};
use faer::sparse::utils::{permute_self_adjoint_scratch, permute_self_adjoint_to_unsorted};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{ColMut, Conj, Mat, MatMut, Par, Side};

use super::SymmetricSparse;
use super::compact::CompactLayout;
use super::ordering::{FillOrdering, nested_dissection};
use super::supernodal::{self as tree_solve, FaerSupernodes, TreeSplit};
use super::supernodal_llt;

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum CholeskyError {
    #[error("matrix is not positive definite (pivot {pivot} of {dim} is not positive)")]
    NotPositiveDefinite { pivot: usize, dim: usize },
    #[error("sparse Cholesky failed: {0}")]
    Other(String),
}

/// What a symbolic analysis cost and how large its factor is.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SymbolicProfile {
    pub dim: usize,
    /// `"amd"` or `"nd"`.
    pub ordering: String,
    /// Our ordering's time (nested dissection); 0 for AMD, which faer
    /// computes inside `symbolic_s`.
    pub ordering_s: f64,
    pub symbolic_s: f64,
    /// Stored values of L (the supernodes' dense blocks when supernodal).
    pub nnz_l: usize,
    pub supernodal: bool,
    /// Multiply-adds of the numeric factorisation, Σ_j c_j (c_j + 1) / 2
    /// over the columns' counts c_j (the diagonal included): its cost,
    /// independent of the machine's load.
    #[serde(default)]
    pub flops: f64,
}

/// Symbolic analysis of a pattern (fill-reducing ordering, elimination tree).
#[derive(Clone, Debug)]
pub struct CholeskySymbolic {
    pub(super) inner: Arc<SymbolicCholesky<usize>>,
    pub(super) profile: SymbolicProfile,
    /// The elimination tree's two-way split for the solves, found at the
    /// first solve (supernodal factors from `TreeSplit::MIN_UNKNOWNS` on).
    pub(super) split: Arc<OnceLock<Option<TreeSplit>>>,
}

impl CholeskySymbolic {
    /// With faer's AMD ordering.
    pub fn analyse(a: &SymmetricSparse) -> Result<Self, CholeskyError> {
        Self::analyse_ordered(a, FillOrdering::Amd, &[])
    }

    /// With `ordering`; `coords` are the nodes' positions (the unknowns are
    /// `a.nrows() / coords.len()` consecutive DOFs per node), needed by
    /// nested dissection: without them (empty) it falls back to AMD.
    pub fn analyse_ordered(
        a: &SymmetricSparse,
        ordering: FillOrdering,
        coords: &[[f64; 3]],
    ) -> Result<Self, CholeskyError> {
        let n = a.nrows();
        let mut ordering = ordering.resolve(n);
        if ordering == FillOrdering::NestedDissection && (coords.is_empty() || !n.is_multiple_of(coords.len())) {
            ordering = FillOrdering::Amd;
        }
        let fail = |e: faer::sparse::FaerError| CholeskyError::Other(format!("{e:?}"));
        let params = CholeskySymbolicParams::default();
        if ordering == FillOrdering::NestedDissection {
            let t = Instant::now();
            let fwd = nested_dissection(a.symbolic(), coords);
            return Self::analyse_permuted(a, &fwd, ordering.name(), t.elapsed().as_secs_f64());
        }
        let t = Instant::now();
        let inner =
            factorize_symbolic_cholesky(a.symbolic(), Side::Lower, SymmetricOrdering::Amd, params).map_err(fail)?;
        Ok(Self::with_profile(
            inner,
            ordering.name(),
            0.0,
            t.elapsed().as_secs_f64(),
        ))
    }

    /// With the elimination order `fwd` (`fwd[i]`: the unknown eliminated
    /// i-th), which took `ordering_s` to find.
    pub(super) fn analyse_permuted(
        a: &SymmetricSparse,
        fwd: &[usize],
        name: &str,
        ordering_s: f64,
    ) -> Result<Self, CholeskyError> {
        let n = a.nrows();
        let mut inv = vec![0usize; n];
        for (i, &p) in fwd.iter().enumerate() {
            inv[p] = i;
        }
        let t = Instant::now();
        let perm = PermRef::new_checked(fwd, &inv, n);
        let params = CholeskySymbolicParams::default();
        let inner = factorize_symbolic_cholesky(a.symbolic(), Side::Lower, SymmetricOrdering::Custom(perm), params)
            .map_err(|e| CholeskyError::Other(format!("{e:?}")))?;
        Ok(Self::with_profile(inner, name, ordering_s, t.elapsed().as_secs_f64()))
    }

    fn with_profile(inner: SymbolicCholesky<usize>, name: &str, ordering_s: f64, symbolic_s: f64) -> Self {
        let n = inner.nrows();
        let profile = SymbolicProfile {
            flops: factor_flops(&inner),
            dim: n,
            ordering: name.into(),
            ordering_s,
            symbolic_s,
            nnz_l: inner.len_val(),
            supernodal: matches!(inner.raw(), SymbolicCholeskyRaw::Supernodal(_)),
        };
        Self {
            inner: Arc::new(inner),
            profile,
            split: Arc::default(),
        }
    }

    /// Solves with this analysis' factors keep faer's own, without the
    /// tree split ([`super::supernodal`]): for the bordered factor of
    /// `modal::shared_factor`, alive where the fine stage's memory peaks.
    /// There the split's copy of half the unknowns (and its second
    /// thread's buffers) raised the peak at 1M fine tets from 8 114 to
    /// 8 173 MiB, 19 MiB under the 8 GiB goal, for 2.9 of its 12.3 s of
    /// solves. Call before the first solve.
    pub fn keep_faer_solves(&self) {
        let _ = self.split.set(None);
    }

    /// The split of the elimination tree the solves take, if any.
    pub(super) fn split(&self) -> Option<&TreeSplit> {
        self.split
            .get_or_init(|| match self.inner.raw() {
                SymbolicCholeskyRaw::Supernodal(s) => TreeSplit::of(&FaerSupernodes(s), TreeSplit::MIN_UNKNOWNS),
                SymbolicCholeskyRaw::Simplicial(_) => None,
            })
            .as_ref()
    }

    pub fn profile(&self) -> &SymbolicProfile {
        &self.profile
    }

    /// `a`'s lower triangle (both triangles stored, the lower read) in
    /// this analysis' elimination order, as faer's numeric factorisation
    /// permutes it; `None` for a simplicial analysis or one without a
    /// permutation (faer's own path factors those).
    pub fn permuted_lower(&self, a: &SymmetricSparse) -> Option<PermutedLower> {
        let perm = self.inner.perm()?;
        if !matches!(self.inner.raw(), SymbolicCholeskyRaw::Supernodal(_)) {
            return None;
        }
        let n = a.nrows();
        let (col_ptr, rows) = (a.symbolic().col_ptr(), a.symbolic().row_idx());
        let nnz = (0..n)
            .map(|j| rows[col_ptr[j]..col_ptr[j + 1]].iter().filter(|&&i| i >= j).count())
            .sum();
        let mut out = PermutedLower {
            col_ptr: vec![0; n + 1],
            row_idx: vec![0; nnz],
            values: vec![0.0; nnz],
        };
        let mut mem = MemBuffer::new(permute_self_adjoint_scratch::<usize>(n));
        permute_self_adjoint_to_unsorted(
            &mut out.values,
            &mut out.col_ptr,
            &mut out.row_idx,
            a.as_ref(),
            perm,
            Side::Lower,
            Side::Lower,
            MemStack::new(&mut mem),
        );
        Some(out)
    }
}

/// A symmetric matrix's lower triangle in a factor's elimination order
/// (rows unsorted within a column): the input of
/// [`SparseCholesky::factor_lower`].
#[derive(Debug)]
pub struct PermutedLower {
    pub(super) col_ptr: Vec<usize>,
    pub(super) row_idx: Vec<usize>,
    pub(super) values: Vec<f64>,
}

impl PermutedLower {
    /// `self − s other` entry by entry, for `other` permuted from a
    /// matrix of the same pattern by the same analysis (so the entries
    /// lie where the sum's would: the permuted `A − s B`, to the last bit).
    pub fn subtract_scaled(&mut self, s: f64, other: &PermutedLower) {
        assert!(
            self.col_ptr == other.col_ptr && self.row_idx == other.row_idx,
            "subtract_scaled: the two triangles' structures differ"
        );
        self.values.iter_mut().zip(&other.values).for_each(|(v, o)| *v -= s * o);
    }
}

const MIB: f64 = 1024.0 * 1024.0;

/// Hands the allocator's free pages back to the system (glibc's
/// `malloc_trim`; elsewhere nothing): memory freed between large
/// allocations (a dropped factor, assembly buffers) otherwise stays
/// resident in malloc's arenas and counts in the next peak. Touches no
/// live allocation, so no number changes.
pub fn release_free_memory() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        unsafe extern "C" {
            fn malloc_trim(pad: usize) -> i32;
        }
        // SAFETY: glibc's malloc_trim only returns unused pages of its own arenas
        unsafe {
            malloc_trim(0);
        }
    }
}

/// With `HOMOGENIZER_PROFILE` set, prints the process' resident memory
/// now and its high-water mark (`/proc/self/status`, Linux) after `label`
/// to stderr: where a big factorisation's peak comes from.
pub fn memory_note(label: &str) {
    if std::env::var_os("HOMOGENIZER_PROFILE").is_none() {
        return;
    }
    let status = std::fs::read_to_string("/proc/self/status").unwrap_or_default();
    let field = |name: &str| {
        status
            .lines()
            .find(|l| l.starts_with(name))
            .and_then(|l| l.split_whitespace().nth(1))
            .and_then(|kb| kb.parse::<f64>().ok())
            .map_or(f64::NAN, |kb| kb / 1024.0)
    };
    eprintln!(
        "memory: {label}: VmRSS {:.0} MiB, VmHWM {:.0} MiB",
        field("VmRSS:"),
        field("VmHWM:")
    );
}

/// Σ_j c_j (c_j + 1) / 2 over the factor's column counts.
fn factor_flops(inner: &SymbolicCholesky<usize>) -> f64 {
    let sum = |c: usize| (c as f64) * (c as f64 + 1.0) / 2.0;
    match inner.raw() {
        SymbolicCholeskyRaw::Supernodal(s) => {
            let (begin, end, ptr) = (s.supernode_begin(), s.supernode_end(), s.col_ptr_for_row_idx());
            (0..begin.len())
                .map(|k| {
                    let (w, below) = (end[k] - begin[k], ptr[k + 1] - ptr[k]);
                    (0..w).map(|j| sum(w - j + below)).sum::<f64>()
                })
                .sum()
        }
        SymbolicCholeskyRaw::Simplicial(s) => s.col_ptr().windows(2).map(|w| sum(w[1] - w[0])).sum(),
    }
}

/// Triangular solves done with one factor: right-hand sides, calls, seconds.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SolveStats {
    pub rhs: usize,
    pub calls: usize,
    pub seconds: f64,
}

#[derive(Debug, Default)]
pub(super) struct SolveCounters {
    rhs: AtomicUsize,
    calls: AtomicUsize,
    nanos: AtomicU64,
}

/// What a factor's values are laid out by.
#[derive(Clone, Debug)]
pub(super) enum Structure {
    /// faer's analysis of the factored matrix.
    Faer(CholeskySymbolic),
    /// The leading block of a bordered factor, compacted out of it
    /// ([`super::compact`]), and the factored analysis' profile.
    Compact(Arc<CompactLayout>, SymbolicProfile),
}

impl Structure {
    fn profile(&self) -> &SymbolicProfile {
        match self {
            Structure::Faer(s) => &s.profile,
            Structure::Compact(_, p) => p,
        }
    }
}

/// A numeric factorisation, ready to solve.
#[derive(Debug)]
pub struct SparseCholesky {
    pub(super) symbolic: Structure,
    /// Shared by the views of one factorisation ([`SparseCholesky::leading`]).
    pub(super) values: Arc<Vec<f64>>,
    pub(super) dim: usize,
    pub(super) numeric_s: f64,
    pub(super) counters: SolveCounters,
    /// For a view of the factor's leading block: the factor's index of
    /// each of the view's unknowns ([`super::leading`]).
    pub(super) leading: Option<Arc<Vec<usize>>>,
}

impl Clone for SparseCholesky {
    fn clone(&self) -> Self {
        let s = self.solve_stats();
        Self {
            symbolic: self.symbolic.clone(),
            values: Arc::clone(&self.values),
            leading: self.leading.clone(),
            dim: self.dim,
            numeric_s: self.numeric_s,
            counters: SolveCounters {
                rhs: AtomicUsize::new(s.rhs),
                calls: AtomicUsize::new(s.calls),
                nanos: AtomicU64::new((s.seconds * 1e9) as u64),
            },
        }
    }
}

impl Drop for SparseCholesky {
    fn drop(&mut self) {
        // a factor whose values moved to its compacted self
        // ([`SparseCholesky::compacted`]) reports nothing
        if std::env::var_os("HOMOGENIZER_PROFILE").is_some() && !self.values.is_empty() {
            let (p, s) = (self.symbolic.profile(), self.solve_stats());
            eprintln!(
                "cholesky: n {} ordering {} nnz(L) {} ({}) ordering {:.3} s symbolic {:.3} s numeric {:.3} s; {} solves in {} calls {:.3} s",
                p.dim,
                p.ordering,
                p.nnz_l,
                if p.supernodal { "supernodal" } else { "simplicial" },
                p.ordering_s,
                p.symbolic_s,
                self.numeric_s,
                s.rhs,
                s.calls,
                s.seconds
            );
        }
    }
}

/// A zeroed buffer for a factor's `len` values, or an error naming the
/// size where the allocation fails. Zeroed by the allocator (fresh pages
/// from the system, zero until first touched) and backed by transparent
/// huge pages where the system offers them ([`huge_pages`]).
fn factor_values(len: usize) -> Result<Vec<f64>, CholeskyError> {
    let oom = || CholeskyError::Other(format!("out of memory for a factor of {len} values"));
    if len == 0 {
        return Ok(Vec::new());
    }
    let layout = std::alloc::Layout::array::<f64>(len).map_err(|_| oom())?;
    // SAFETY: the layout's size is not zero; a null pointer is refused
    let ptr = unsafe { std::alloc::alloc_zeroed(layout) }.cast::<f64>();
    if ptr.is_null() {
        return Err(oom());
    }
    // SAFETY: allocated by the global allocator with `f64`'s alignment and
    // `len` values' size; all-zero bytes are 0.0, so all `len` are initialised
    let mut values = unsafe { Vec::from_raw_parts(ptr, len, len) };
    huge_pages(&mut values);
    Ok(values)
}

/// Asks Linux for transparent huge pages (2 MiB) under a large buffer not
/// yet touched (`madvise`; this machine's THP mode is "madvise"). A factor
/// at 1M fine tets is 7.5 GB: 1.8 million 4 KiB page faults, which cost
/// more than a second at 352k when the factorisation's threads took them,
/// and a TLB miss on most scattered updates. Advice only: where it is
/// refused nothing changes.
fn huge_pages(buffer: &mut [f64]) {
    #[cfg(target_os = "linux")]
    {
        const PAGE: usize = 4096;
        const MADV_HUGEPAGE: i32 = 14;
        unsafe extern "C" {
            fn madvise(addr: *mut std::ffi::c_void, len: usize, advice: i32) -> i32;
        }
        let (start, end) = (
            buffer.as_mut_ptr() as usize,
            buffer.as_mut_ptr() as usize + std::mem::size_of_val(buffer),
        );
        let aligned = start.next_multiple_of(PAGE);
        if end > aligned + (2 << 20) {
            // SAFETY: the range lies inside `buffer`'s allocation and starts
            // on a page; MADV_HUGEPAGE changes no contents
            unsafe {
                madvise(
                    aligned as *mut std::ffi::c_void,
                    (end - aligned) / PAGE * PAGE,
                    MADV_HUGEPAGE,
                );
            }
        }
    }
}

fn not_positive_definite(e: LltError, dim: usize) -> CholeskyError {
    match e {
        LltError::NonPositivePivot { index } => CholeskyError::NotPositiveDefinite { pivot: index, dim },
    }
}

impl SparseCholesky {
    /// A fresh numeric factor of `symbolic`, factored since `started`.
    fn numeric(symbolic: &CholeskySymbolic, values: Vec<f64>, dim: usize, started: Instant) -> Self {
        Self {
            symbolic: Structure::Faer(symbolic.clone()),
            values: Arc::new(values),
            dim,
            numeric_s: started.elapsed().as_secs_f64(),
            counters: SolveCounters::default(),
            leading: None,
        }
    }

    /// A view of the same factor with `dim` unknowns and `leading` set
    /// (no copy of the values).
    pub(super) fn view(&self, dim: usize, leading: Option<Arc<Vec<usize>>>) -> Self {
        Self {
            symbolic: self.symbolic.clone(),
            values: Arc::clone(&self.values),
            dim,
            numeric_s: self.numeric_s,
            counters: SolveCounters::default(),
            leading,
        }
    }

    /// Factors `a` (lower triangle read) with a symbolic analysis of its pattern.
    pub fn factor(symbolic: &CholeskySymbolic, a: &SymmetricSparse) -> Result<Self, CholeskyError> {
        let t = Instant::now();
        let dim = a.nrows();
        let inner = &symbolic.inner;
        let len = inner.len_val();
        let mut values = factor_values(len)?;
        let par = faer::get_global_parallelism();
        let mut mem = MemBuffer::try_new(inner.factorize_numeric_llt_scratch::<f64>(par, Default::default()))
            .map_err(|_| CholeskyError::Other("out of memory for the factorisation's workspace".into()))?;
        inner
            .factorize_numeric_llt::<f64>(
                &mut values,
                a.as_ref(),
                Side::Lower,
                Default::default(),
                par,
                MemStack::new(&mut mem),
                Default::default(),
            )
            .map_err(|e| not_positive_definite(e, dim))?;
        Ok(Self::numeric(symbolic, values, dim, t))
    }

    /// Factors `a`'s lower triangle in the analysis' elimination order
    /// ([`CholeskySymbolic::permuted_lower`]), the permuted copy faer's
    /// own factorisation makes inside its workspace, made beforehand so
    /// that the caller can drop `a` (and the copy goes before the
    /// factor's workspace comes). The factor is the one
    /// [`SparseCholesky::factor`] computes, to the last bit (the same
    /// permutation routine, the same supernodal factorisation).
    pub fn factor_lower(symbolic: &CholeskySymbolic, a: PermutedLower) -> Result<Self, CholeskyError> {
        Self::factor_lower_until(symbolic, a, &AtomicBool::new(false))
    }

    /// [`SparseCholesky::factor_lower`], given up (an error) soon after
    /// `stop` is set where our own loop factors (from
    /// `TreeSplit::MIN_UNKNOWNS` unknowns on: it looks at `stop` before
    /// each supernode).
    fn factor_lower_until(
        symbolic: &CholeskySymbolic,
        a: PermutedLower,
        stop: &AtomicBool,
    ) -> Result<Self, CholeskyError> {
        let t = Instant::now();
        let SymbolicCholeskyRaw::Supernodal(s) = symbolic.inner.raw() else {
            return Err(CholeskyError::Other(
                "a permuted lower triangle needs a supernodal analysis".into(),
            ));
        };
        let dim = s.nrows();
        let len = symbolic.inner.len_val();
        let mut values = factor_values(len)?;
        let par = faer::get_global_parallelism();
        // SAFETY: faer's permutation made the structure: `col_ptr` rises
        // from 0 to the length of `row_idx`, every row index is below
        // `dim`; the rows are unsorted within a column, as faer's own
        // factorisation reads this same output (`new_checked` refuses it)
        let structure = unsafe { SymbolicSparseColMatRef::new_unchecked(dim, dim, &a.col_ptr, None, &a.row_idx) };
        let lower = SparseColMatRef::new(structure, &a.values);
        let sn = FaerSupernodes(s);
        // `HOMOGENIZER_FAER_FACTOR` keeps faer's own loop (to compare)
        if dim >= TreeSplit::MIN_UNKNOWNS && std::env::var_os("HOMOGENIZER_FAER_FACTOR").is_none() {
            memory_note(&format!("factor of {len} values allocated (split factorisation)"));
            supernodal_llt::factorise(&mut values, lower, &sn, Some(TreeSplit::MIN_UNKNOWNS), par, stop).map_err(
                |e| match e {
                    supernodal_llt::Failure::Pivot(e) => not_positive_definite(e, dim),
                    supernodal_llt::Failure::Stopped => CholeskyError::Other("the factorisation was stopped".into()),
                },
            )?;
        } else {
            let req = supernodal::factorize_supernodal_numeric_llt_scratch::<usize, f64>(s, par, Default::default());
            let mut mem = MemBuffer::try_new(req)
                .map_err(|_| CholeskyError::Other("out of memory for the factorisation's workspace".into()))?;
            memory_note(&format!(
                "factor of {len} values and its workspace of {:.1} MiB allocated",
                req.size_bytes() as f64 / MIB
            ));
            supernodal::factorize_supernodal_numeric_llt::<usize, f64>(
                &mut values,
                lower,
                Default::default(),
                s,
                par,
                MemStack::new(&mut mem),
                Default::default(),
            )
            .map_err(|e| not_positive_definite(e, dim))?;
        }
        memory_note("numeric factorisation done");
        Ok(Self::numeric(symbolic, values, dim, t))
    }

    /// [`SparseCholesky::factor`] on a thread of its own (with a rayon pool
    /// of the caller's size), polling `cancelled` every 50 ms meanwhile:
    /// faer's numeric factorisation has no place to poll, and it is most of
    /// the modes stage from 100k tets on (5-20 s). `Ok(None)` on a cancel,
    /// at once; our own loop (from `TreeSplit::MIN_UNKNOWNS` unknowns on)
    /// is then told to stop and ends within a supernode, freeing its
    /// memory; faer's (smaller factors) runs to its end on its thread and
    /// is dropped.
    /// `a` is moved, not copied, to the thread; a supernodal factorisation
    /// drops it once its permuted lower triangle is made
    /// ([`SparseCholesky::factor_lower`]), before the factor is allocated.
    pub fn factor_cancellable(
        symbolic: &CholeskySymbolic,
        a: SymmetricSparse,
        cancelled: &dyn Fn() -> bool,
    ) -> Result<Option<Self>, CholeskyError> {
        let symbolic = symbolic.clone();
        Self::on_thread(
            move |stop| match symbolic.permuted_lower(&a) {
                Some(lower) => {
                    drop(a);
                    Self::factor_lower_until(&symbolic, lower, stop)
                }
                None => Self::factor(&symbolic, &a),
            },
            cancelled,
        )
    }

    /// [`SparseCholesky::factor_lower`] on a thread of its own, as
    /// [`SparseCholesky::factor_cancellable`].
    pub fn factor_lower_cancellable(
        symbolic: &CholeskySymbolic,
        a: PermutedLower,
        cancelled: &dyn Fn() -> bool,
    ) -> Result<Option<Self>, CholeskyError> {
        let symbolic = symbolic.clone();
        Self::on_thread(move |stop| Self::factor_lower_until(&symbolic, a, stop), cancelled)
    }

    /// Runs `factor` on a thread with a rayon pool of the caller's size,
    /// polling `cancelled` every 50 ms; on a cancel it sets the flag
    /// `factor` is given.
    fn on_thread<F>(factor: F, cancelled: &dyn Fn() -> bool) -> Result<Option<Self>, CholeskyError>
    where
        F: FnOnce(&AtomicBool) -> Result<Self, CholeskyError> + Send + 'static,
    {
        use std::sync::mpsc::{RecvTimeoutError, channel};
        let threads = rayon::current_num_threads();
        let (tx, rx) = channel();
        let stop = Arc::new(AtomicBool::new(false));
        let told = Arc::clone(&stop);
        std::thread::Builder::new()
            .name("cholesky".into())
            .spawn(move || {
                let result = match rayon::ThreadPoolBuilder::new().num_threads(threads).build() {
                    Ok(pool) => pool.install(|| factor(&told)),
                    Err(_) => factor(&told),
                };
                let _ = tx.send(result);
            })
            .map_err(|e| CholeskyError::Other(format!("cannot start the factorisation's thread: {e}")))?;
        loop {
            match rx.recv_timeout(std::time::Duration::from_millis(50)) {
                Ok(result) => return result.map(Some),
                Err(RecvTimeoutError::Timeout) if cancelled() => {
                    stop.store(true, Atomic::Relaxed);
                    return Ok(None);
                }
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => {
                    return Err(CholeskyError::Other("the factorisation's thread panicked".into()));
                }
            }
        }
    }

    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The symbolic analysis' profile (ordering, nnz(L)).
    pub fn symbolic_profile(&self) -> &SymbolicProfile {
        self.symbolic.profile()
    }

    /// Seconds of the numeric factorisation.
    pub fn numeric_s(&self) -> f64 {
        self.numeric_s
    }

    /// The solves done with this factor so far.
    pub fn solve_stats(&self) -> SolveStats {
        SolveStats {
            rhs: self.counters.rhs.load(Atomic::Relaxed),
            calls: self.counters.calls.load(Atomic::Relaxed),
            seconds: self.counters.nanos.load(Atomic::Relaxed) as f64 * 1e-9,
        }
    }

    fn solve(&self, rhs: MatMut<'_, f64>) {
        let t = Instant::now();
        let ncols = rhs.ncols();
        let par = faer::get_global_parallelism();
        match (&self.symbolic, &self.leading) {
            (Structure::Compact(layout, _), _) => layout.solve(&self.values, rhs, par),
            (Structure::Faer(symbolic), Some(map)) => solve_leading(&symbolic.inner, &self.values, map, rhs, par),
            (Structure::Faer(symbolic), None) if symbolic.split().is_some() => {
                let SymbolicCholeskyRaw::Supernodal(s) = symbolic.inner.raw() else {
                    unreachable!("a split exists for supernodal factors only")
                };
                let identity: Vec<usize>;
                let position = match symbolic.inner.perm() {
                    Some(p) => p.arrays().1,
                    None => {
                        identity = (0..self.dim).collect();
                        &identity
                    }
                };
                tree_solve::solve(&FaerSupernodes(s), &self.values, position, symbolic.split(), rhs, par);
            }
            (Structure::Faer(symbolic), None) => {
                let inner = &*symbolic.inner;
                let mut mem = MemBuffer::new(inner.solve_in_place_scratch::<f64>(ncols, par));
                LltRef::new(inner, &self.values).solve_in_place_with_conj(Conj::No, rhs, par, MemStack::new(&mut mem));
            }
        }
        self.counters.rhs.fetch_add(ncols, Atomic::Relaxed);
        self.counters.calls.fetch_add(1, Atomic::Relaxed);
        self.counters
            .nanos
            .fetch_add(t.elapsed().as_nanos() as u64, Atomic::Relaxed);
    }

    /// x <- A⁻¹ x.
    pub fn solve_in_place(&self, x: &mut [f64]) {
        assert_eq!(x.len(), self.dim);
        self.solve(ColMut::from_slice_mut(x).as_mat_mut());
    }

    /// Solves for several right-hand sides at once (columns of a column-major block).
    pub fn solve_block_in_place(&self, block: &mut [f64], ncols: usize) {
        assert_eq!(block.len(), self.dim * ncols);
        self.solve(MatMut::from_column_major_slice_mut(block, self.dim, ncols));
    }
}

/// A solve (or its approximation, a preconditioner) with a fixed SPD
/// matrix on column-major blocks of right-hand sides: a sparse factor, or
/// the factorisation-free multigrid's block CG and V-cycle
/// (`crate::modal::factor_free`).
pub trait BlockSolve: Sync {
    fn dim(&self) -> usize;
    /// The `ncols` columns of `block` (column-major, `dim` rows) <- A⁻¹ (or
    /// the preconditioner) times them.
    fn solve_block_in_place(&self, block: &mut [f64], ncols: usize);
}

impl BlockSolve for SparseCholesky {
    fn dim(&self) -> usize {
        SparseCholesky::dim(self)
    }

    fn solve_block_in_place(&self, block: &mut [f64], ncols: usize) {
        SparseCholesky::solve_block_in_place(self, block, ncols);
    }
}

/// `rhs <- K⁻¹ rhs` for the leading block `K` of a bordered factor (see
/// [`super::leading`]): the forward solve, the trailing part zeroed, the
/// backward solve, with faer's solves: the view lives beside the bordered
/// factor, whose solves keep faer's too ([`CholeskySymbolic::keep_faer_solves`]).
fn solve_leading(inner: &SymbolicCholesky<usize>, values: &[f64], map: &[usize], mut rhs: MatMut<'_, f64>, par: Par) {
    let SymbolicCholeskyRaw::Supernodal(s) = inner.raw() else {
        unreachable!("SparseCholesky::leading accepts supernodal factors only")
    };
    let (n, k, lead) = (inner.nrows(), rhs.ncols(), map.len());
    let position = |i: usize| inner.perm().map_or(i, |p| p.arrays().1[i]);
    let mut x = Mat::<f64>::zeros(n, k);
    for j in 0..k {
        for (i, &f) in map.iter().enumerate() {
            x[(position(f), j)] = rhs[(i, j)];
        }
    }
    let llt = SupernodalLltRef::new(s, values);
    let mut mem = MemBuffer::new(s.solve_in_place_scratch::<f64>(k, par));
    llt.l_solve_with_conj(Conj::No, x.as_mut(), par, MemStack::new(&mut mem));
    x.as_mut().subrows_mut(lead, n - lead).fill(0.0);
    llt.l_transpose_solve_with_conj(Conj::No, x.as_mut(), par, MemStack::new(&mut mem));
    for j in 0..k {
        for (i, &f) in map.iter().enumerate() {
            rhs[(i, j)] = x[(position(f), j)];
        }
    }
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;
    use crate::fem::{DofMap, FemModel};
    use crate::material::{IsotropicMaterial, StvkLaw};
    use crate::mesh::{BoundingBox, grid};
    use nalgebra::Vector3;

    /// A block clamped at z = 0, large enough for a supernodal factor:
    /// the model and its clamped vertices (also the leading-block tests').
    pub(in crate::fem) fn clamped_block() -> (FemModel, Vec<usize>) {
        clamped_block_of([6, 6, 10])
    }

    /// [`clamped_block`] with `cells` cells of 1 cm.
    pub(in crate::fem) fn clamped_block_of(cells: [usize; 3]) -> (FemModel, Vec<usize>) {
        let bbox = BoundingBox {
            min: Vector3::zeros(),
            max: Vector3::new(cells[0] as f64, cells[1] as f64, cells[2] as f64) * 0.01,
        };
        let mesh = grid(&bbox, cells);
        let mat = IsotropicMaterial {
            youngs_modulus: 1e6,
            poisson_ratio: 0.3,
            density: 1000.0,
        };
        let n_tets = mesh.num_tets();
        let model = FemModel::new(
            mesh,
            vec![StvkLaw::Isotropic(mat.lame()); n_tets],
            vec![mat.density; n_tets],
        )
        .expect("model");
        let clamped: Vec<usize> = (0..model.mesh.num_vertices())
            .filter(|&v| model.mesh.vertices[v].z.abs() < 1e-12)
            .collect();
        (model, clamped)
    }

    /// K0 of [`clamped_block`] and its free nodes' positions.
    pub(in crate::fem) fn clamped_stiffness() -> (SymmetricSparse, Vec<[f64; 3]>) {
        clamped_stiffness_of(clamped_block())
    }

    /// K0 of a clamped model and its free nodes' positions.
    pub(in crate::fem) fn clamped_stiffness_of(
        (model, clamped): (FemModel, Vec<usize>),
    ) -> (SymmetricSparse, Vec<[f64; 3]>) {
        let dofs = DofMap::for_mesh(&model.mesh, &clamped);
        let k0 = model.tangent_stiffness(&model.pattern(&dofs), &vec![0.0; model.num_dofs()]);
        let coords = (0..model.mesh.num_vertices())
            .filter(|v| !clamped.contains(v))
            .map(|v| {
                let p = model.mesh.vertices[v];
                [p.x, p.y, p.z]
            })
            .collect();
        (k0, coords)
    }

    /// The factorisation of the permuted lower triangle made beforehand
    /// (and the one on the cancellable thread, which makes it there) is
    /// faer's own, to the last bit, under both orderings.
    #[test]
    fn the_permuted_lower_factor_is_faers_own_to_the_last_bit() {
        let (k0, coords) = clamped_stiffness();
        for ordering in [FillOrdering::Amd, FillOrdering::NestedDissection] {
            let symbolic = CholeskySymbolic::analyse_ordered(&k0, ordering, &coords).expect("analysis");
            assert!(symbolic.profile().supernodal, "the test needs a supernodal factor");
            let own = SparseCholesky::factor(&symbolic, &k0).expect("factor");
            let lower = symbolic
                .permuted_lower(&k0)
                .expect("a supernodal analysis with a permutation");
            let got = SparseCholesky::factor_lower(&symbolic, lower).expect("factor");
            assert_eq!(own.values, got.values, "{ordering:?}");
            let threaded = SparseCholesky::factor_cancellable(&symbolic, k0.clone(), &|| false)
                .expect("factor")
                .expect("not cancelled");
            assert_eq!(own.values, threaded.values, "{ordering:?}");
            assert_eq!(got.dim(), k0.nrows());
        }
    }

    /// An indefinite matrix is refused as faer's path refuses it.
    #[test]
    fn the_permuted_lower_factor_refuses_an_indefinite_matrix() {
        let (mut k0, _) = clamped_stiffness();
        k0.val_mut().iter_mut().for_each(|v| *v = -*v);
        let symbolic = CholeskySymbolic::analyse(&k0).expect("analysis");
        let lower = symbolic.permuted_lower(&k0).expect("supernodal");
        let err = SparseCholesky::factor_lower(&symbolic, lower).expect_err("indefinite");
        assert!(matches!(err, CholeskyError::NotPositiveDefinite { .. }), "{err}");
        assert_eq!(SparseCholesky::factor(&symbolic, &k0).expect_err("indefinite"), err);
    }
}
