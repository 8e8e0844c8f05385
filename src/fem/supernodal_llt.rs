//! The numeric supernodal Cholesky factorisation, the elimination tree's
//! two largest subtrees side by side on two threads.
//!
//! Why our own: faer's `factorize_supernodal_numeric_llt` walks the
//! supernodes one after another and uses a second thread only inside
//! each supernode's dense kernels. Most supernodes of a 3D factor are
//! small, so on two cores faer reaches 15 Gmadd/s at 1M fine tets where
//! one thread alone does 11.7 (352k). Nested dissection leaves two
//! subtrees of about equal work below the top separators, and no
//! supernode of one reads or writes the other's columns (a left-looking
//! update of supernode s reads only s's descendants). So the two run
//! side by side, each on one thread ([`TreeSplit::for_factorisation`]),
//! then the top on both. The loop is faer's own, step for step (the same
//! gather of A, the same descendant updates in the same order by the same
//! scatter-product kernel, the same dense Cholesky and triangular solve),
//! so the factor equals faer's (to the last bit in the tests).

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::{LltRegularization, cholesky_in_place, cholesky_in_place_scratch};
use faer::linalg::solvers::LltError;
use faer::linalg::triangular_solve::solve_lower_triangular_in_place;
use faer::sparse::SparseColMatRef;
use faer::{MatMut, MatRef, Par};
use std::sync::atomic::{AtomicBool, Ordering};

use super::supernodal::{Side, Supernodes, TreeSplit};

/// Why [`factorise`] gave up.
#[derive(Debug)]
pub(super) enum Failure {
    /// A pivot not positive (the matrix is not positive definite).
    Pivot(LltError),
    /// Told to stop.
    Stopped,
}

/// For each supernode s, the supernodes d < s whose rows below reach
/// into s's columns (the ones that update s), ascending, as faer's
/// analysis keeps them.
struct Descendants {
    start: Vec<usize>,
    of: Vec<u32>,
}

impl Descendants {
    fn of(sn: &dyn Supernodes) -> Self {
        let m = sn.count();
        let n = sn.unknowns();
        let mut owner = vec![0u32; n];
        for k in 0..m {
            let (start, end) = sn.columns(k);
            owner[start..end].fill(k as u32);
        }
        let owner = &owner;
        let targets = |d: usize| {
            let mut last = u32::MAX;
            sn.below(d).iter().filter_map(move |&r| {
                let t = owner[r];
                (t != last).then(|| {
                    last = t;
                    t as usize
                })
            })
        };
        let mut start = vec![0usize; m + 1];
        for d in 0..m {
            for t in targets(d) {
                start[t + 1] += 1;
            }
        }
        for k in 0..m {
            start[k + 1] += start[k];
        }
        let mut next = start.clone();
        let mut of = vec![0u32; start[m]];
        for d in 0..m {
            for t in targets(d) {
                of[next[t]] = d as u32;
                next[t] += 1;
            }
        }
        Self { start, of }
    }

    /// Supernode k's work in multiply-adds, as the loop does it: its
    /// dense Cholesky, its solve below and every descendant's update of it
    /// (and a few per index the update scatters through).
    fn work(&self, sn: &dyn Supernodes) -> Vec<f64> {
        (0..sn.count())
            .map(|s| {
                let (s_start, s_end) = sn.columns(s);
                let (w, below) = ((s_end - s_start) as f64, sn.below(s).len() as f64);
                let own = w * w * w / 6.0 + below * w * (w + 1.0) / 2.0;
                let updates: f64 = self
                    .updating(s)
                    .map(|d| {
                        let (d_start, d_end) = sn.columns(d);
                        let pattern = sn.below(d);
                        let first = pattern.partition_point(|&r| r < s_start);
                        let k = (pattern.len() - first) as f64;
                        let mid = pattern[first..].partition_point(|&r| r < s_end) as f64;
                        (d_end - d_start) as f64 * (mid * (mid + 1.0) / 2.0 + mid * (k - mid)) + 4.0 * k
                    })
                    .sum();
                own + updates
            })
            .collect()
    }

    fn updating(&self, s: usize) -> impl Iterator<Item = usize> + '_ {
        self.of[self.start[s]..self.start[s + 1]].iter().map(|&d| d as usize)
    }
}

/// The factor's values shared by the two sides: each supernode's block is
/// written by the one thread that owns it, and read (as a descendant's)
/// only after that thread has finished it.
#[derive(Clone, Copy)]
struct Values(*mut f64, usize);
// SAFETY: see `block_mut` and `block`: the threads touch disjoint blocks
unsafe impl Send for Values {}
unsafe impl Sync for Values {}

impl Values {
    /// # Safety
    /// No other reference to `offset..offset + len` may be alive.
    unsafe fn block_mut<'a>(self, offset: usize, len: usize) -> &'a mut [f64] {
        assert!(offset + len <= self.1);
        unsafe { std::slice::from_raw_parts_mut(self.0.add(offset), len) }
    }
    /// # Safety
    /// No mutable reference to `offset..offset + len` may be alive.
    unsafe fn block<'a>(self, offset: usize, len: usize) -> &'a [f64] {
        assert!(offset + len <= self.1);
        unsafe { std::slice::from_raw_parts(self.0.add(offset), len) }
    }
}

/// `values <- L`, the supernodal Cholesky factor of `lower` (the lower
/// triangle, permuted into the analysis' elimination order) on the
/// structure `sn`, into `values` zeroed beforehand. From `split_from`
/// unknowns on, the two subtrees of a [`TreeSplit::for_factorisation`]
/// run side by side when a second thread is there, then the top. A
/// non-positive pivot is reported at its column, as faer does; once
/// `stop` is set (a cancelled job) no further supernode is begun.
pub(super) fn factorise(
    values: &mut [f64],
    lower: SparseColMatRef<'_, usize, f64>,
    sn: &dyn Supernodes,
    split_from: Option<usize>,
    par: Par,
    stop: &AtomicBool,
) -> Result<(), Failure> {
    let descendants = Descendants::of(sn);
    let split = split_from
        .filter(|_| rayon::current_num_threads() >= 2)
        .and_then(|min| TreeSplit::for_factorisation(sn, min, &descendants.work(sn)));
    let shared = Values(values.as_mut_ptr(), values.len());
    let run = |take: &(dyn Fn(usize) -> bool + Sync), par: Par| {
        let t = std::time::Instant::now();
        let mut worker = Worker::new(sn, par);
        let result = (0..sn.count()).filter(|&k| take(k)).try_for_each(|s| {
            if stop.load(Ordering::Relaxed) {
                return Err(Failure::Stopped);
            }
            worker
                .supernode(sn, &descendants, lower, shared, s)
                .map_err(Failure::Pivot)
        });
        (result, t.elapsed().as_secs_f64())
    };
    let Some(split) = split else {
        return run(&|_| true, par).0;
    };
    let sides = &split.side;
    let on = |side: Side| move |k: usize| sides[k] == side;
    let ((first, first_s), (second, second_s)) =
        rayon::join(|| run(&on(Side::First), Par::Seq), || run(&on(Side::Second), Par::Seq));
    let (top, top_s) = match (first, second) {
        (Ok(()), Ok(())) => run(&on(Side::Top), par),
        // the earlier pivot, as the sequential loop meets it first
        (
            Err(Failure::Pivot(LltError::NonPositivePivot { index: a })),
            Err(Failure::Pivot(LltError::NonPositivePivot { index: b })),
        ) => {
            return Err(Failure::Pivot(LltError::NonPositivePivot { index: a.min(b) }));
        }
        (Err(e), _) | (_, Err(e)) => return Err(e),
    };
    if std::env::var_os("HOMOGENIZER_PROFILE").is_some() {
        eprintln!(
            "split factorisation: sides {first_s:.3} s and {second_s:.3} s side by side, then the top {top_s:.3} s"
        );
    }
    top
}

/// One thread's workspace: the row map faer calls `global_to_local`, the
/// scatter indices and the dense Cholesky's scratch.
struct Worker {
    par: Par,
    local: Vec<usize>,
    /// Scatter indices (rows, columns) of an update.
    indices: (Vec<usize>, Vec<usize>),
    scratch: MemBuffer,
    instr: Option<private_gemm_x86::InstrSet>,
}

impl Worker {
    /// Supernodes of fewer columns update on one thread.
    const MIN_COLUMN_SPLIT: usize = 16;
    const PANEL: usize = 64;

    fn new(sn: &dyn Supernodes, par: Par) -> Self {
        let n = sn.unknowns();
        let widest = (0..sn.count())
            .map(|k| sn.columns(k).1 - sn.columns(k).0)
            .max()
            .unwrap_or(0);
        Self {
            par,
            local: vec![usize::MAX; n],
            indices: Default::default(),
            scratch: MemBuffer::new(cholesky_in_place_scratch::<f64>(widest, par, Default::default())),
            instr: scatter_kernel(),
        }
    }

    /// Supernode s: A's columns gathered, every descendant's update
    /// subtracted, then its dense Cholesky and the solve of the block
    /// below it.
    fn supernode(
        &mut self,
        sn: &dyn Supernodes,
        descendants: &Descendants,
        lower: SparseColMatRef<'_, usize, f64>,
        values: Values,
        s: usize,
    ) -> Result<(), LltError> {
        let (s_start, s_end) = sn.columns(s);
        let s_pattern = sn.below(s);
        let w = s_end - s_start;
        let s_rows = w + s_pattern.len();
        for (i, &row) in s_pattern.iter().enumerate() {
            self.local[row] = i + w;
        }
        // SAFETY: supernode s is this thread's, and no one reads it before it is done
        let block = unsafe { values.block_mut(sn.offset(s), s_rows * w) };
        let mut ls = MatMut::from_column_major_slice_mut(block, s_rows, w);
        for j in s_start..s_end {
            for (i, &v) in lower.row_idx_of_col(j).zip(lower.val_of_col(j)) {
                if i >= j {
                    let at = if i >= s_end { self.local[i] } else { i - s_start };
                    ls[(at, j - s_start)] += v;
                }
            }
        }
        let updates = Updates {
            sn,
            descendants,
            values,
            local: &self.local,
            instr: self.instr,
            s,
        };
        if self.par.degree() >= 2 && w >= Self::MIN_COLUMN_SPLIT {
            // the top's supernodes: their many small updates are too
            // small for a parallel product, so the two threads take
            // panels of columns instead, each panel small enough to stay
            // in cache across the updates
            use rayon::prelude::*;
            let mut panels: Vec<(usize, MatMut<'_, f64>)> = Vec::new();
            let mut rest = ls.as_mut();
            while rest.ncols() > 0 {
                let width = Self::PANEL.min(rest.ncols());
                let (panel, right) = rest.split_at_col_mut(width);
                panels.push((w - panel.ncols() - right.ncols(), panel));
                rest = right;
            }
            panels
                .into_par_iter()
                .for_each_init(Default::default, |buffers, (col0, panel)| {
                    updates.apply(panel, col0, buffers, Par::Seq)
                });
        } else {
            updates.apply(ls.as_mut(), 0, &mut self.indices, self.par);
        }
        let (mut top, mut below) = ls.split_at_row_mut(w);
        let stack = MemStack::new(&mut self.scratch);
        cholesky_in_place(
            top.as_mut(),
            LltRegularization::default(),
            self.par,
            stack,
            Default::default(),
        )
        .map_err(|LltError::NonPositivePivot { index }| LltError::NonPositivePivot { index: index + s_start })?;
        solve_lower_triangular_in_place(top.as_ref(), below.as_mut().transpose_mut(), self.par);
        for &row in s_pattern {
            self.local[row] = usize::MAX;
        }
        Ok(())
    }
}

/// Supernode s's updates by its descendants.
struct Updates<'a> {
    sn: &'a dyn Supernodes,
    descendants: &'a Descendants,
    values: Values,
    local: &'a [usize],
    instr: Option<private_gemm_x86::InstrSet>,
    s: usize,
}

impl Updates<'_> {
    /// Subtracts every descendant's update of the columns `col0..` of
    /// supernode s that `part` holds (all its rows), in faer's order.
    fn apply(&self, mut part: MatMut<'_, f64>, col0: usize, (rows, cols): &mut (Vec<usize>, Vec<usize>), par: Par) {
        let (sn, values) = (self.sn, self.values);
        let (s_start, s_end) = sn.columns(self.s);
        let (lo, hi) = (s_start + col0, s_start + col0 + part.ncols());
        for d in self.descendants.updating(self.s) {
            let (d_start, d_end) = sn.columns(d);
            let d_pattern = sn.below(d);
            let dw = d_end - d_start;
            // SAFETY: d < s is finished (its side's thread, or before the
            // top), and this supernode's threads only read it
            let d_block = unsafe { values.block(sn.offset(d), (dw + d_pattern.len()) * dw) };
            let ld = MatRef::from_column_major_slice(d_block, dw + d_pattern.len(), dw);
            // d's rows from the first in `lo..hi` on; the ones in `lo..hi`
            // are the columns it updates, the ones from s_end on are below
            let first = d_pattern.partition_point(|&r| r < lo);
            let mid = d_pattern[first..].partition_point(|&r| r < hi);
            if mid == 0 {
                continue;
            }
            let bottom = ld.subrows(dw + first, d_pattern.len() - first);
            rows.clear();
            rows.extend(
                d_pattern[first..]
                    .iter()
                    .map(|&r| if r < s_end { r - s_start } else { self.local[r] }),
            );
            cols.clear();
            cols.extend(d_pattern[first..first + mid].iter().map(|&r| r - lo));
            subtract_update(self.instr, part.as_mut(), rows, cols, bottom, par);
        }
    }
}

/// The x86 scatter-product kernel faer's factorisation uses, where the
/// CPU has it.
fn scatter_kernel() -> Option<private_gemm_x86::InstrSet> {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            return Some(private_gemm_x86::InstrSet::Avx512);
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            return Some(private_gemm_x86::InstrSet::Avx256);
        }
    }
    None
}

/// `ls[rows[i], cols[j]] -= (B Bᵀ)[i, j]` over the lower triangle, B =
/// `bottom` and Bᵀ's columns its first `cols.len()` rows (a descendant's
/// update of supernode s, faer's `spicy_matmul` call).
fn subtract_update(
    instr: Option<private_gemm_x86::InstrSet>,
    mut ls: MatMut<'_, f64>,
    rows: &[usize],
    cols: &[usize],
    bottom: MatRef<'_, f64>,
    par: Par,
) {
    let (nrows, ncols, depth) = (bottom.nrows(), cols.len(), bottom.ncols());
    if nrows == 0 || ncols == 0 {
        return;
    }
    let mid = bottom.subrows(0, ncols);
    let par = if nrows * ncols * depth > 32 * 32 * 32 {
        par
    } else {
        Par::Seq
    };
    match instr {
        Some(instr) => {
            let alpha = -1.0f64;
            // SAFETY: faer's own call (`spicy_matmul` in its supernodal
            // factorisation): every row index is below ls' rows, every
            // column index below its columns, the operands are column-major
            // views of the given sizes and `alpha` outlives the call
            unsafe {
                private_gemm_x86::gemm(
                    private_gemm_x86::DType::F64,
                    private_gemm_x86::IType::U64,
                    instr,
                    nrows,
                    ncols,
                    depth,
                    ls.as_ptr_mut() as _,
                    ls.row_stride(),
                    ls.col_stride(),
                    rows.as_ptr() as _,
                    cols.as_ptr() as _,
                    private_gemm_x86::DstKind::Lower,
                    private_gemm_x86::Accum::Add,
                    bottom.as_ptr() as _,
                    bottom.row_stride(),
                    bottom.col_stride(),
                    false,
                    std::ptr::null(),
                    0,
                    mid.transpose().as_ptr() as _,
                    mid.transpose().row_stride(),
                    mid.transpose().col_stride(),
                    false,
                    &raw const alpha as _,
                    par.degree(),
                );
            }
        }
        None => {
            let mut product = faer::Mat::<f64>::zeros(nrows, ncols);
            faer::linalg::matmul::matmul(
                product.as_mut(),
                faer::Accum::Replace,
                bottom,
                mid.transpose(),
                1.0,
                par,
            );
            for (j, &c) in cols.iter().enumerate() {
                for (i, &r) in rows.iter().enumerate().skip(j) {
                    ls[(r, c)] -= product[(i, j)];
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::super::cholesky::tests::{clamped_block_of, clamped_stiffness_of};
    use super::super::cholesky::{CholeskySymbolic, SparseCholesky};
    use super::super::supernodal::FaerSupernodes;
    use super::*;
    use crate::fem::FillOrdering;
    use faer::sparse::SymbolicSparseColMatRef;
    use faer::sparse::linalg::cholesky::SymbolicCholeskyRaw;

    /// The portable update (no AVX2) subtracts the same lower-triangle
    /// product as faer's x86 kernel, scattered through the same indices.
    #[test]
    fn the_portable_update_equals_the_x86_kernel() {
        let Some(instr) = scatter_kernel() else {
            return;
        };
        let bottom = faer::Mat::<f64>::from_fn(7, 3, |i, j| ((i * 5 + j * 3) % 7) as f64 - 2.5);
        let (rows, cols) = (vec![0, 2, 3, 5, 6, 8, 9], vec![0, 2, 3]);
        let start = faer::Mat::<f64>::from_fn(10, 4, |i, j| (i + 10 * j) as f64);
        let (mut x86, mut portable) = (start.clone(), start.clone());
        subtract_update(Some(instr), x86.as_mut(), &rows, &cols, bottom.as_ref(), Par::Seq);
        subtract_update(None, portable.as_mut(), &rows, &cols, bottom.as_ref(), Par::Seq);
        assert!((&x86 - &portable).norm_max() <= 1e-12, "{x86:?} against {portable:?}");
        assert!((&x86 - &start).norm_max() > 1.0, "the update changed something");
    }

    /// Our loop, sequential and with the two subtrees side by side (split
    /// at any size here), gives faer's factor to the last bit; a
    /// negated matrix is refused at faer's pivot; told to stop, it stops.
    #[test]
    fn the_split_factorisation_is_faers_own() {
        let (k0, coords) = clamped_stiffness_of(clamped_block_of([6, 6, 14]));
        let symbolic =
            CholeskySymbolic::analyse_ordered(&k0, FillOrdering::NestedDissection, &coords).expect("analysis");
        let want = SparseCholesky::factor(&symbolic, &k0).expect("faer's factor");
        let SymbolicCholeskyRaw::Supernodal(s) = symbolic.inner.raw() else {
            panic!("a supernodal analysis")
        };
        let sn = FaerSupernodes(s);
        let work = Descendants::of(&sn).work(&sn);
        let split = TreeSplit::for_factorisation(&sn, 0, &work).expect("a nested-dissection factor splits");
        let sides =
            [Side::First, Side::Second, Side::Top].map(|side| split.side.iter().filter(|&&k| k == side).count());
        assert!(sides.iter().all(|&c| c > 0), "{sides:?}");
        let widest_top = (0..sn.count())
            .filter(|&k| split.side[k] == Side::Top)
            .map(|k| sn.columns(k).1 - sn.columns(k).0)
            .max();
        assert!(
            widest_top >= Some(Worker::MIN_COLUMN_SPLIT),
            "a top supernode updates in panels: {widest_top:?} columns"
        );
        let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
        let factor = |negate: bool, split: Option<usize>, stopped: bool| {
            let mut lower = symbolic.permuted_lower(&k0).expect("permuted");
            if negate {
                lower.values.iter_mut().for_each(|v| *v = -*v);
            }
            let n = k0.nrows();
            // SAFETY: faer's permutation made it (as in `factor_lower`)
            let structure =
                unsafe { SymbolicSparseColMatRef::new_unchecked(n, n, &lower.col_ptr, None, &lower.row_idx) };
            let mut values = vec![0.0; symbolic.inner.len_val()];
            let stop = AtomicBool::new(stopped);
            let result = pool.install(|| {
                factorise(
                    &mut values,
                    SparseColMatRef::new(structure, &lower.values),
                    &sn,
                    split,
                    Par::rayon(2),
                    &stop,
                )
            });
            result.map(|()| values)
        };
        assert_eq!(factor(false, None, false).expect("sequential"), *want.values);
        assert_eq!(factor(false, Some(0), false).expect("split"), *want.values);
        let Failure::Pivot(LltError::NonPositivePivot { index }) = factor(true, Some(0), false).expect_err("negated")
        else {
            panic!("refused for its pivot")
        };
        assert_eq!(index, 0, "the first column is the first pivot faer meets");
        for split in [None, Some(0)] {
            let stopped = factor(false, split, true).expect_err("told to stop");
            assert!(matches!(stopped, Failure::Stopped), "{stopped:?}");
        }
    }
}
