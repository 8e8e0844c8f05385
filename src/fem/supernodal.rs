//! Triangular solves with a supernodal Cholesky factor, the elimination
//! tree's two largest subtrees side by side on two threads.
//!
//! Why our own: faer's supernodal solves walk the supernodes one after
//! another, and their dense kernels on the small supernodes that are most
//! of a 3D factor gain nothing from a second thread (352k fine tets: a
//! 16-column solve 0.79 s on one thread, 0.64-0.87 s on two). Nested
//! dissection leaves two subtrees of about equal size below the top
//! separators, and no supernode of one updates the other's unknowns, so
//! each can run on its own thread and copy of the unknowns ([`TreeSplit`]).
//! The kernels are faer's (its triangular solves and products on each
//! supernode's dense block), so a solve equals faer's to roundoff.
//!
//! Two layouts have supernodes: faer's own analysis (full factors,
//! [`FaerSupernodes`]) and the compacted leading block of a bordered
//! factor (`super::compact`). The bordered factor and its leading-block
//! view keep faer's solves (`CholeskySymbolic::keep_faer_solves` says why).

use faer::linalg::matmul::matmul;
use faer::linalg::triangular_solve::{solve_lower_triangular_in_place, solve_upper_triangular_in_place};
use faer::sparse::linalg::cholesky::supernodal::SymbolicSupernodalCholesky;
use faer::{Accum, Mat, MatMut, MatRef, Par};

/// A supernodal factor's structure: supernode k holds the columns
/// `columns(k)` as one dense column-major block of `width + below(k).len()`
/// rows, its diagonal block on top.
pub(super) trait Supernodes: Sync {
    fn count(&self) -> usize;
    /// The unknowns: the last supernode's end column.
    fn unknowns(&self) -> usize {
        self.count().checked_sub(1).map_or(0, |last| self.columns(last).1)
    }
    /// The columns `start..end` of supernode k (in elimination order).
    fn columns(&self, k: usize) -> (usize, usize);
    /// Its rows below the diagonal block, ascending.
    fn below(&self, k: usize) -> &[usize];
    /// Where its block starts in the factor's values.
    fn offset(&self, k: usize) -> usize;

    /// Supernode k's diagonal block and the block below it.
    fn blocks<'v>(&self, values: &'v [f64], k: usize) -> (MatRef<'v, f64>, MatRef<'v, f64>) {
        let (start, end) = self.columns(k);
        let w = end - start;
        let rows = w + self.below(k).len();
        let block = MatRef::from_column_major_slice(&values[self.offset(k)..self.offset(k) + rows * w], rows, w);
        block.split_at_row(w)
    }
}

/// faer's supernodal analysis.
pub(super) struct FaerSupernodes<'a>(pub &'a SymbolicSupernodalCholesky<usize>);

impl Supernodes for FaerSupernodes<'_> {
    fn count(&self) -> usize {
        self.0.n_supernodes()
    }
    fn columns(&self, k: usize) -> (usize, usize) {
        (self.0.supernode_begin()[k], self.0.supernode_end()[k])
    }
    fn below(&self, k: usize) -> &[usize] {
        self.0.supernode(k).pattern()
    }
    fn offset(&self, k: usize) -> usize {
        self.0.col_ptr_for_val()[k]
    }
}

/// `rhs <- (L Lᵀ)⁻¹ rhs`: `position[i]` is where unknown i of `rhs` is
/// eliminated. With a split and two threads the subtrees run side by side.
pub(super) fn solve(
    sn: &dyn Supernodes,
    values: &[f64],
    position: &[usize],
    split: Option<&TreeSplit>,
    mut rhs: MatMut<'_, f64>,
    par: Par,
) {
    let n = sn.unknowns();
    let ncols = rhs.ncols();
    let mut x = Mat::<f64>::zeros(n, ncols);
    for j in 0..ncols {
        for (i, &p) in position.iter().enumerate() {
            x[(p, j)] = rhs[(i, j)];
        }
    }
    forward(sn, values, &mut x, split, par);
    backward(sn, values, &mut x, split, par);
    for j in 0..ncols {
        for (i, &p) in position.iter().enumerate() {
            rhs[(i, j)] = x[(p, j)];
        }
    }
}

/// Whether a split is taken: there is one and a second thread to run it.
fn usable(split: Option<&TreeSplit>) -> Option<&TreeSplit> {
    split.filter(|_| rayon::current_num_threads() >= 2)
}

/// `x <- L⁻¹ x` (x in elimination order). A subtree's supernodes write
/// their own columns' unknowns and the top's (their ancestors are in the
/// subtree or the top), never the other subtree's: the first side runs on
/// `x`, the second on a copy of its own and the top's rows
/// ([`SecondSide`]), and the top rows add the copy's changes.
pub(super) fn forward(sn: &dyn Supernodes, values: &[f64], x: &mut Mat<f64>, split: Option<&TreeSplit>, par: Par) {
    let Some(split) = usable(split) else {
        sweep(Sweep::Forward, sn, values, x.as_mut(), None, |_| true, par);
        return;
    };
    let mut second = SecondSide::gather(sn, split, x);
    let top: Vec<usize> = (0..second.global.len())
        .filter(|&r| second.side[r] == Side::Top)
        .collect();
    let before = Mat::from_fn(top.len(), x.ncols(), |t, j| second.rows[(top[t], j)]);
    both_sides(Sweep::Forward, sn, values, x, &mut second, split);
    let mut next_top = 0;
    for (r, (&i, &side)) in second.global.iter().zip(&second.side).enumerate() {
        for j in 0..x.ncols() {
            x[(i, j)] = match side {
                Side::Top => x[(i, j)] + second.rows[(r, j)] - before[(next_top, j)],
                _ => second.rows[(r, j)],
            };
        }
        next_top += usize::from(side == Side::Top);
    }
    sweep(Sweep::Forward, sn, values, x.as_mut(), None, split.on(Side::Top), par);
}

/// `x <- L⁻ᵀ x`: the top first, then the two subtrees side by side (the
/// second on its copy), each reading the top's unknowns.
pub(super) fn backward(sn: &dyn Supernodes, values: &[f64], x: &mut Mat<f64>, split: Option<&TreeSplit>, par: Par) {
    let Some(split) = usable(split) else {
        sweep(Sweep::Backward, sn, values, x.as_mut(), None, |_| true, par);
        return;
    };
    sweep(Sweep::Backward, sn, values, x.as_mut(), None, split.on(Side::Top), par);
    let mut second = SecondSide::gather(sn, split, x);
    both_sides(Sweep::Backward, sn, values, x, &mut second, split);
    for (r, (&i, &side)) in second.global.iter().zip(&second.side).enumerate() {
        if side == Side::Second {
            for j in 0..x.ncols() {
                x[(i, j)] = second.rows[(r, j)];
            }
        }
    }
}

/// The second side's and the top's rows of `x`, ascending (so each
/// supernode's columns stay consecutive): the second thread's copy, about
/// half of `x` instead of all of it (at 1M fine tets a 16-column block is
/// 68 MB).
struct SecondSide {
    /// `local[i]`: the copy's row of unknown i (`usize::MAX` off the copy).
    local: Vec<usize>,
    global: Vec<usize>,
    side: Vec<Side>,
    rows: Mat<f64>,
}

impl SecondSide {
    fn gather(sn: &dyn Supernodes, split: &TreeSplit, x: &Mat<f64>) -> Self {
        let mut local = vec![usize::MAX; x.nrows()];
        let (mut global, mut side) = (Vec::new(), Vec::new());
        for k in (0..sn.count()).filter(|&k| split.side[k] != Side::First) {
            let (start, end) = sn.columns(k);
            for i in start..end {
                local[i] = global.len();
                global.push(i);
                side.push(split.side[k]);
            }
        }
        let rows = Mat::from_fn(global.len(), x.ncols(), |r, j| x[(global[r], j)]);
        Self {
            local,
            global,
            side,
            rows,
        }
    }
}

/// The two subtrees' sweeps side by side: the first on `x`, the second
/// on its copy.
fn both_sides(
    dir: Sweep,
    sn: &dyn Supernodes,
    values: &[f64],
    x: &mut Mat<f64>,
    second: &mut SecondSide,
    split: &TreeSplit,
) {
    let (rows, local) = (&mut second.rows, &second.local);
    rayon::join(
        || sweep(dir, sn, values, x.as_mut(), None, split.on(Side::First), Par::Seq),
        || {
            sweep(
                dir,
                sn,
                values,
                rows.as_mut(),
                Some(local),
                split.on(Side::Second),
                Par::Seq,
            )
        },
    );
}

fn most_rows_below(sn: &dyn Supernodes) -> usize {
    (0..sn.count()).map(|k| sn.below(k).len()).max().unwrap_or(0)
}

/// Which triangular solve a sweep over the supernodes does.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Sweep {
    /// `x <- L⁻¹ x`, the supernodes in order.
    Forward,
    /// `x <- L⁻ᵀ x`, in reverse order.
    Backward,
}

/// One triangular solve over the supernodes `take` accepts; `local` maps
/// an unknown to its row of `x` where `x` holds some rows only.
fn sweep(
    dir: Sweep,
    sn: &dyn Supernodes,
    values: &[f64],
    mut x: MatMut<'_, f64>,
    local: Option<&[usize]>,
    take: impl Fn(usize) -> bool,
    par: Par,
) {
    let at = |i: usize| local.map_or(i, |l| l[i]);
    let ncols = x.ncols();
    let mut tmp = Mat::<f64>::zeros(most_rows_below(sn), ncols);
    let order: Box<dyn Iterator<Item = usize>> = match dir {
        Sweep::Forward => Box::new(0..sn.count()),
        Sweep::Backward => Box::new((0..sn.count()).rev()),
    };
    for k in order.filter(|&k| take(k)) {
        let ((top, bottom), rows) = (sn.blocks(values, k), sn.below(k));
        let mut t = tmp.as_mut().subrows_mut(0, rows.len());
        let start = at(sn.columns(k).0);
        if dir == Sweep::Forward {
            let mut xt = x.as_mut().subrows_mut(start, top.nrows());
            solve_lower_triangular_in_place(top, xt.as_mut(), par);
            matmul(t.as_mut(), Accum::Replace, bottom, xt.as_ref(), 1.0, par);
            for j in 0..ncols {
                for (r, &i) in rows.iter().enumerate() {
                    x[(at(i), j)] -= t[(r, j)];
                }
            }
        } else {
            for j in 0..ncols {
                for (r, &i) in rows.iter().enumerate() {
                    t[(r, j)] = x[(at(i), j)];
                }
            }
            let mut xt = x.as_mut().subrows_mut(start, top.nrows());
            matmul(xt.as_mut(), Accum::Add, bottom.transpose(), t.as_ref(), -1.0, par);
            solve_upper_triangular_in_place(top.transpose(), xt.as_mut(), par);
        }
    }
}

/// Which part of a [`TreeSplit`] a supernode is in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Side {
    First,
    Second,
    Top,
}

/// Two disjoint subtrees of the supernodal elimination tree, of about
/// equal values, and the top: the supernodes above both (the separators
/// nested dissection put last).
#[derive(Debug)]
pub(super) struct TreeSplit {
    pub(super) side: Vec<Side>,
}

impl TreeSplit {
    /// Below this many unknowns a solve is too short to split (and the
    /// small models keep faer's own solves, bit for bit).
    pub(super) const MIN_UNKNOWNS: usize = 20_000;
    /// The smaller side's least share of the two sides' values, and the
    /// top's largest share of all values: outside these the split would
    /// leave a thread idle for most of the solve.
    const MIN_BALANCE: f64 = 0.3;
    const MAX_TOP: f64 = 0.3;
    const MAX_TOP_FACTORISATION: f64 = 0.8;
    /// How many deals past the first a factorisation's split weighs.
    const BALANCE_STEPS: usize = 64;
    /// The top's rate on two threads against a side's on one, measured
    /// 1.35-1.7 (bar-swing's K0 at 352k and 1M fine tets, `cargo bench
    /// --bench factorise`): its updates run in column panels on both
    /// threads, but most of them are narrow.
    const TOP_SPEEDUP: f64 = 1.4;

    fn on(&self, side: Side) -> impl Fn(usize) -> bool + Sync + '_ {
        move |k| self.side[k] == side
    }

    /// Walks down from the roots: while the frontier (the subtrees not yet
    /// taken apart) cannot be dealt into two balanced bins, its largest
    /// subtree's root moves to the top and its children join the frontier.
    /// `None` below `min_unknowns` or when no balanced split exists.
    pub(super) fn of(sn: &dyn Supernodes, min_unknowns: usize) -> Option<Self> {
        let values = |k: usize| {
            let (start, end) = sn.columns(k);
            ((end - start) * (end - start + sn.below(k).len())) as f64
        };
        Self::weighted(sn, min_unknowns, values, Self::MAX_TOP, false)
    }

    /// The split for the numeric factorisation: `work[k]` is supernode
    /// k's share of it (its own dense work and its descendants' updates
    /// of it, as a left-looking factorisation does them). The descent
    /// goes on past the first balanced deal while that lowers the time it
    /// predicts, max(sides) + top / [`TreeSplit::TOP_SPEEDUP`].
    pub(super) fn for_factorisation(sn: &dyn Supernodes, min_unknowns: usize, work: &[f64]) -> Option<Self> {
        Self::weighted(sn, min_unknowns, |k| work[k], Self::MAX_TOP_FACTORISATION, true)
    }

    /// [`TreeSplit::of`] with supernode k's work `weight(k)` and the top's
    /// largest share `max_top`; with `balance`, the deal of least
    /// predicted time among the descent's next steps.
    fn weighted(
        sn: &dyn Supernodes,
        min_unknowns: usize,
        weight: impl Fn(usize) -> f64,
        max_top: f64,
        balance: bool,
    ) -> Option<Self> {
        let m = sn.count();
        if m == 0 || sn.columns(m - 1).1 < min_unknowns {
            return None;
        }
        let starts: Vec<usize> = (0..m).map(|k| sn.columns(k).0).collect();
        let owner = |col: usize| starts.partition_point(|&b| b <= col) - 1;
        let parent: Vec<Option<usize>> = (0..m).map(|k| sn.below(k).first().map(|&r| owner(r))).collect();
        let mut work: Vec<f64> = (0..m).map(weight).collect();
        let total: f64 = work.iter().sum();
        let mut children = vec![Vec::new(); m];
        for k in 0..m {
            if let Some(p) = parent[k] {
                work[p] += work[k];
                children[p].push(k);
            }
        }
        let mut frontier: Vec<usize> = (0..m).filter(|&k| parent[k].is_none()).collect();
        let mut top = 0.0;
        // (predicted time, frontier, its bins) of the best deal so far
        let mut best: Option<(f64, Vec<usize>, Vec<Side>)> = None;
        let mut steps_after_first = 0;
        loop {
            if let Some((bins, larger)) = Self::deal(&frontier, &work) {
                let time = larger + top / Self::TOP_SPEEDUP;
                if best.as_ref().is_none_or(|b| time < b.0) {
                    best = Some((time, frontier.clone(), bins));
                }
                steps_after_first += 1;
                if !balance || steps_after_first > Self::BALANCE_STEPS {
                    break;
                }
            }
            let Some((at, &k)) = frontier
                .iter()
                .enumerate()
                .max_by(|a, b| work[*a.1].total_cmp(&work[*b.1]))
            else {
                break;
            };
            frontier.swap_remove(at);
            top += work[k] - children[k].iter().map(|&c| work[c]).sum::<f64>();
            if top > max_top * total {
                break;
            }
            frontier.extend_from_slice(&children[k]);
        }
        let (_, frontier, bins) = best?;
        if std::env::var_os("HOMOGENIZER_PROFILE").is_some() {
            let share = |b: Side| {
                let w: f64 = frontier
                    .iter()
                    .zip(&bins)
                    .filter(|(_, s)| **s == b)
                    .map(|(&k, _)| work[k])
                    .sum();
                w / total
            };
            let (first, second) = (share(Side::First), share(Side::Second));
            eprintln!(
                "tree split: {m} supernodes, first {first:.3}, second {second:.3}, top {:.3} of {total:.3e}",
                1.0 - first - second
            );
        }
        let mut side = vec![Side::Top; m];
        for (&k, &bin) in frontier.iter().zip(&bins) {
            side[k] = bin;
        }
        // parents come after their children: a subtree's side flows down
        for k in (0..m).rev() {
            if let Some(p) = parent[k]
                && side[p] != Side::Top
            {
                side[k] = side[p];
            }
        }
        Some(Self { side })
    }

    /// The frontier's subtrees dealt largest first into the lighter of two
    /// bins, or `None` when the lighter bin ends under `MIN_BALANCE`.
    fn deal(frontier: &[usize], work: &[f64]) -> Option<(Vec<Side>, f64)> {
        if frontier.len() < 2 {
            return None;
        }
        let mut order: Vec<usize> = (0..frontier.len()).collect();
        order.sort_by(|&a, &b| work[frontier[b]].total_cmp(&work[frontier[a]]));
        let (mut first, mut second) = (0.0, 0.0);
        let mut bins = vec![Side::First; frontier.len()];
        for i in order {
            if first <= second {
                first += work[frontier[i]];
            } else {
                second += work[frontier[i]];
                bins[i] = Side::Second;
            }
        }
        (first.min(second) >= Self::MIN_BALANCE * (first + second)).then_some((bins, first.max(second)))
    }
}

#[cfg(test)]
mod tests {
    use super::super::cholesky::Structure;
    use super::super::leading::tests::{bordered_and_own, bordered_and_own_of};
    use super::*;
    use crate::fem::FillOrdering;
    use faer::Conj;
    use faer::dyn_stack::{MemBuffer, MemStack};
    use faer::sparse::linalg::cholesky::LltRef;
    use faer::sparse::linalg::cholesky::SymbolicCholeskyRaw;

    /// The two subtrees side by side solve as the supernodes one after
    /// another, to roundoff, and each side is closed under the tree's
    /// parents; on a nested-dissection factor (split at any size here),
    /// both faer's layout (the bordered factor) and the compacted one.
    #[test]
    fn the_split_solves_equal_the_sequential_ones() {
        let (factor, view, _, _) = bordered_and_own(FillOrdering::NestedDissection);
        let Structure::Faer(symbolic) = &factor.symbolic else {
            panic!("a faer factor")
        };
        let SymbolicCholeskyRaw::Supernodal(s) = symbolic.inner.raw() else {
            panic!("a supernodal factor")
        };
        check_split(&FaerSupernodes(s), &factor.values);
        drop(view);
        let (factor, view, _, _) = bordered_and_own(FillOrdering::NestedDissection);
        drop(factor);
        let compact = view.compacted();
        let Structure::Compact(layout, _) = &compact.symbolic else {
            panic!("a compacted factor")
        };
        check_split(&**layout, &compact.values);
    }

    /// From `TreeSplit::MIN_UNKNOWNS` on, a factor's solves take the split
    /// (on two threads) and equal faer's own solves of the same factor, as
    /// its leading-block view's do.
    #[test]
    fn a_large_factor_and_its_leading_view_solve_as_faers_own() {
        let (factor, view, reference, _) = bordered_and_own_of(FillOrdering::NestedDissection, [12, 12, 40]);
        let n = reference.dim();
        assert!(n >= TreeSplit::MIN_UNKNOWNS, "{n} unknowns");
        let Structure::Faer(symbolic) = &reference.symbolic else {
            panic!("a faer factor")
        };
        let Structure::Faer(bordered) = &factor.symbolic else {
            panic!("a faer factor")
        };
        assert!(symbolic.split().is_some() && bordered.split().is_some(), "both split");
        let rhs = Mat::<f64>::from_fn(n, 3, |i, j| (((i * 7919 + j * 104729) % 1000) as f64) / 500.0 - 1.0);
        let mut want = rhs.clone();
        let inner = &*symbolic.inner;
        let mut mem = MemBuffer::new(inner.solve_in_place_scratch::<f64>(3, Par::Seq));
        LltRef::new(inner, &reference.values).solve_in_place_with_conj(
            Conj::No,
            want.as_mut(),
            Par::Seq,
            MemStack::new(&mut mem),
        );
        let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
        let scale = want.norm_max();
        for (what, solver) in [("factor", &reference), ("leading view", &view)] {
            let mut got: Vec<f64> = (0..3)
                .flat_map(|j| (0..n).map(move |i| (i, j)))
                .map(|ij| rhs[ij])
                .collect();
            pool.install(|| solver.solve_block_in_place(&mut got, 3));
            let err = (0..3)
                .flat_map(|j| (0..n).map(move |i| (i, j)))
                .map(|(i, j)| (got[j * n + i] - want[(i, j)]).abs())
                .fold(0.0, f64::max);
            assert!(err <= 1e-10 * scale, "{what}: {err:e} against {scale:e}");
        }
    }

    fn check_split(sn: &dyn Supernodes, values: &[f64]) {
        let split = TreeSplit::of(sn, 0).expect("a nested-dissection factor splits");
        let count = |side: Side| split.side.iter().filter(|&&s| s == side).count();
        assert!(count(Side::First) > 0 && count(Side::Second) > 0 && count(Side::Top) > 0);
        let starts: Vec<usize> = (0..sn.count()).map(|k| sn.columns(k).0).collect();
        for k in 0..sn.count() {
            for &r in sn.below(k) {
                let p = starts.partition_point(|&b| b <= r) - 1;
                assert!(
                    split.side[p] == split.side[k] || split.side[p] == Side::Top,
                    "supernode {k} ({:?}) updates {p} ({:?})",
                    split.side[k],
                    split.side[p]
                );
            }
        }
        let n = sn.columns(sn.count() - 1).1;
        let x = Mat::<f64>::from_fn(n, 3, |i, j| (((i * 7919 + j * 104729) % 1000) as f64) / 500.0 - 1.0);
        let mut sequential = x.clone();
        forward(sn, values, &mut sequential, None, Par::Seq);
        backward(sn, values, &mut sequential, None, Par::Seq);
        let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
        let mut side_by_side = x.clone();
        pool.install(|| {
            forward(sn, values, &mut side_by_side, Some(&split), Par::Seq);
            backward(sn, values, &mut side_by_side, Some(&split), Par::Seq);
        });
        let scale = sequential.norm_max();
        let err = (&sequential - &side_by_side).norm_max();
        assert!(err <= 1e-12 * scale, "{err:e} against {scale:e}");
    }
}
