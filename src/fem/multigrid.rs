//! Smoothed-aggregation algebraic multigrid (Vaněk, Mandel & Brezina 1996)
//! for the elastic stiffness: a preconditioner that needs no factorisation
//! of the fine matrix, for the factorisation-free path of issue 16.
//!
//! Written here rather than bound: no maintained Rust AMG crate takes a
//! near-null space (the six rigid motions, without which aggregation
//! multigrid for elasticity converges slowly), and the pieces are short:
//! the strength graph and greedy aggregation on node blocks, a tentative
//! prolongator from the rigid motions orthonormalised per aggregate, one
//! damped-Jacobi smoothing of it, Galerkin coarse matrices `Pᵀ A P` (faer's
//! sparse products), Chebyshev smoothing with the block-diagonal inverse,
//! and a dense Cholesky on the coarsest level.
//!
//! Every product works on blocks of k vectors stored interleaved (entry
//! `i * k + c` is row i of column c), so each matrix is streamed once per
//! block, and runs as a per-column gather split over rayon's threads.

use faer::linalg::solvers::Solve;
use faer::sparse::SparseColMat;
use faer::{Mat, Par, Side};
use rayon::prelude::*;

use super::SymmetricSparse;

/// Aggregation stops once a level has at most this many unknowns; it is
/// factored densely (its Cholesky ~n³/3: 0.3 s at 3000).
const COARSEST_MAX: usize = 3000;
/// The largest coarsest level factored densely when coarsening stalls
/// above [`COARSEST_MAX`] (0.5 GiB of values, ~1 min of Cholesky).
const DENSE_MAX: usize = 8000;
/// Strength threshold: block (I, J) is a strong connection when
/// ‖A_IJ‖ >= θ sqrt(‖A_II‖ ‖A_JJ‖) (Frobenius norms). Measured on
/// bar-swing at 104k fine tets (block CG to 1e-10, 16 right-hand sides):
/// θ = 0 53 iterations, 0.02 39, 0.04 36, 0.05 31, 0.06-0.07 30, 0.1 25
/// but a 4x denser hierarchy and 20x the setup. Chebyshev degree 3 or 4
/// instead of 2 saves iterations (33, 31) but not time.
const STRENGTH: f64 = 0.05;
/// Chebyshev degree of the pre- and post-smoothing, and the lower end of its
/// interval as a fraction of the largest eigenvalue of D⁻¹A.
const CHEBYSHEV_DEGREE: usize = 2;
const CHEBYSHEV_RATIO: f64 = 30.0;
const NONE: u32 = u32::MAX;

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum MultigridError {
    #[error("multigrid: {0}")]
    Setup(String),
    #[error("multigrid: the coarsest level ({dim} unknowns) is not positive definite")]
    CoarsestIndefinite { dim: usize },
}

/// Block-diagonal inverse: block b spans unknowns `start[b]..start[b + 1]`,
/// its inverse stored row-major from `offset[b]`.
struct BlockInverse {
    start: Vec<usize>,
    offset: Vec<usize>,
    inv: Vec<f64>,
}

struct Level {
    a: SymmetricSparse,
    /// n x n_coarse, and its transpose (column-major both: a gather over
    /// `p`'s columns is Pᵀ x, over `pt`'s is P x).
    p: SparseColMat<usize, f64>,
    pt: SparseColMat<usize, f64>,
    smoother: BlockInverse,
    /// The largest eigenvalue of D⁻¹A (estimated, times 1.1).
    lambda_max: f64,
}

/// The hierarchy, applied as one V-cycle per call ([`Multigrid::apply_block`]).
pub struct Multigrid {
    levels: Vec<Level>,
    coarsest: faer::linalg::solvers::Llt<f64>,
    coarsest_dim: usize,
    /// Unknowns per level, finest first (the coarsest last).
    pub dims: Vec<usize>,
    /// Stored entries of every level's matrix and prolongator.
    pub entries: usize,
    scratch: std::sync::Mutex<Option<(usize, Vec<Scratch>)>>,
}

impl Multigrid {
    /// The hierarchy of `a` (symmetric, both triangles stored), whose
    /// unknowns are `coords.len()` nodes of three DOFs each in order
    /// (unknown 3i + d is node i's axis d), positive definite.
    pub fn new(a: &SymmetricSparse, coords: &[[f64; 3]]) -> Result<Self, MultigridError> {
        Self::with_coarsest(a, coords, COARSEST_MAX)
    }

    /// [`Multigrid::new`] coarsening until at most `coarsest_max` unknowns
    /// are left (tests: several levels on small meshes).
    pub fn with_coarsest(
        a: &SymmetricSparse,
        coords: &[[f64; 3]],
        coarsest_max: usize,
    ) -> Result<Self, MultigridError> {
        let n = a.nrows();
        if n != 3 * coords.len() {
            return Err(MultigridError::Setup(format!(
                "{n} unknowns for {} nodes of three DOFs",
                coords.len()
            )));
        }
        let mut start: Vec<usize> = (0..=coords.len()).map(|i| 3 * i).collect();
        let mut nullspace = rigid_motions(coords);
        let mut a = a.clone();
        let mut levels = Vec::new();
        let mut dims = vec![n];
        let mut entries = a.compute_nnz();
        while a.nrows() > coarsest_max {
            let smoother = BlockInverse::new(&a, &start)?;
            let lambda_max = 1.1 * largest_eigenvalue(&a, &smoother);
            let aggregates = aggregate(&a, &start);
            let (tentative, coarse_start, coarse_nullspace) = tentative_prolongator(&start, &aggregates, &nullspace);
            if coarse_start.last().copied().unwrap_or(0) >= a.nrows() {
                break; // no coarsening left
            }
            let p = smooth_prolongator(&a, &tentative)?;
            let pt = p
                .as_ref()
                .transpose()
                .to_col_major()
                .map_err(|e| MultigridError::Setup(format!("{e:?}")))?;
            let ap = faer::sparse::linalg::matmul::sparse_sparse_matmul(a.as_ref(), p.as_ref(), 1.0, Par::rayon(0))
                .map_err(|e| MultigridError::Setup(format!("{e:?}")))?;
            let coarse =
                faer::sparse::linalg::matmul::sparse_sparse_matmul(pt.as_ref(), ap.as_ref(), 1.0, Par::rayon(0))
                    .map_err(|e| MultigridError::Setup(format!("{e:?}")))?;
            entries += p.compute_nnz() * 2 + coarse.compute_nnz();
            dims.push(coarse.nrows());
            let fine = std::mem::replace(&mut a, coarse);
            levels.push(Level {
                a: fine,
                p,
                pt,
                smoother,
                lambda_max,
            });
            start = coarse_start;
            nullspace = coarse_nullspace;
        }
        let dim = a.nrows();
        // aggregation that stopped reducing (no strong connections left)
        // would hand a dense Cholesky a matrix of any size
        if dim > DENSE_MAX {
            return Err(MultigridError::Setup(format!(
                "coarsening stalled at {dim} unknowns on level {} (no strong connections to aggregate)",
                levels.len()
            )));
        }
        let mut dense = Mat::<f64>::zeros(dim, dim);
        for j in 0..dim {
            let (rows, vals) = column(&a, j);
            for (&i, &v) in rows.iter().zip(vals) {
                dense[(i, j)] = v;
            }
        }
        let coarsest = dense
            .llt(Side::Lower)
            .map_err(|_| MultigridError::CoarsestIndefinite { dim })?;
        Ok(Self {
            levels,
            coarsest,
            coarsest_dim: dim,
            dims,
            entries,
            scratch: std::sync::Mutex::new(None),
        })
    }

    /// y = one V-cycle applied to the k interleaved columns of `b`: in
    /// slabs of 8, 4, 2 and 1 columns, each cycled with its width compiled
    /// in (the inner loops then run in registers).
    pub fn apply_block(&self, b: &[f64], k: usize, y: &mut [f64]) {
        let n = self.dims[0];
        assert!(b.len() == n * k && y.len() == n * k);
        if k == 8 {
            return self.cycle_width::<8>(b, y);
        }
        let mut c0 = 0;
        while c0 < k {
            let w = [8, 4, 2, 1].into_iter().find(|&w| w <= k - c0).expect("width 1");
            let mut slab = vec![0.0; n * w];
            slab.par_chunks_mut(w)
                .zip(b.par_chunks(k))
                .for_each(|(s, b)| s.copy_from_slice(&b[c0..c0 + w]));
            let mut out = vec![0.0; n * w];
            match w {
                8 => self.cycle_width::<8>(&slab, &mut out),
                4 => self.cycle_width::<4>(&slab, &mut out),
                2 => self.cycle_width::<2>(&slab, &mut out),
                _ => self.cycle_width::<1>(&slab, &mut out),
            }
            y.par_chunks_mut(k)
                .zip(out.par_chunks(w))
                .for_each(|(y, o)| y[c0..c0 + w].copy_from_slice(o));
            c0 += w;
        }
    }

    fn cycle_width<const K: usize>(&self, b: &[f64], y: &mut [f64]) {
        // the levels' work vectors, kept between calls of the same width
        // (fresh ones would be fresh pages to fault in every cycle)
        let mut cache = self.scratch.lock().unwrap_or_else(|e| e.into_inner());
        let mut scratch = match cache.take() {
            Some((w, s)) if w == K => s,
            _ => self
                .levels
                .iter()
                .map(|l| Scratch::new(l.a.nrows() * K, l.p.ncols() * K))
                .collect(),
        };
        drop(cache);
        self.cycle::<K>(0, b, y, &mut scratch);
        *self.scratch.lock().unwrap_or_else(|e| e.into_inner()) = Some((K, scratch));
    }

    fn cycle<const K: usize>(&self, l: usize, b: &[f64], x: &mut [f64], scratch: &mut [Scratch]) {
        if l == self.levels.len() {
            let mut rhs = Mat::<f64>::from_fn(self.coarsest_dim, K, |i, c| b[i * K + c]);
            self.coarsest.solve_in_place(rhs.as_mut());
            for i in 0..self.coarsest_dim {
                for c in 0..K {
                    x[i * K + c] = rhs[(i, c)];
                }
            }
            return;
        }
        let level = &self.levels[l];
        let (here, below) = scratch.split_first_mut().expect("a level's scratch");
        level.chebyshev::<K>(b, x, true, here);
        gather_fixed::<K>(&level.a, x, &mut here.r);
        here.r.par_iter_mut().zip(b).for_each(|(r, b)| *r = b - *r);
        gather_fixed::<K>(&level.p, &here.r, &mut here.coarse_b);
        self.cycle::<K>(l + 1, &here.coarse_b, &mut here.coarse_x, below);
        gather_fixed::<K>(&level.pt, &here.coarse_x, &mut here.r);
        x.par_iter_mut().zip(&here.r).for_each(|(x, e)| *x += e);
        level.chebyshev::<K>(b, x, false, here);
    }
}

/// One level's work vectors for a V-cycle of some width.
struct Scratch {
    r: Vec<f64>,
    d: Vec<f64>,
    z: Vec<f64>,
    coarse_b: Vec<f64>,
    coarse_x: Vec<f64>,
}

impl Scratch {
    fn new(fine: usize, coarse: usize) -> Self {
        Self {
            r: vec![0.0; fine],
            d: vec![0.0; fine],
            z: vec![0.0; fine],
            coarse_b: vec![0.0; coarse],
            coarse_x: vec![0.0; coarse],
        }
    }
}

impl Level {
    /// Chebyshev iteration on D⁻¹A x = D⁻¹b over [λmax/ratio, λmax], from
    /// x (from zero when `zero_start`, whatever x holds).
    fn chebyshev<const K: usize>(&self, b: &[f64], x: &mut [f64], zero_start: bool, s: &mut Scratch) {
        let hi = self.lambda_max;
        let lo = hi / CHEBYSHEV_RATIO;
        let theta = 0.5 * (hi + lo);
        let delta = 0.5 * (hi - lo);
        let sigma = theta / delta;
        let mut rho = 1.0 / sigma;
        let (r, d, z) = (&mut s.r, &mut s.d, &mut s.z);
        if zero_start {
            x.par_iter_mut().for_each(|v| *v = 0.0);
            r.copy_from_slice(b);
        } else {
            gather_fixed::<K>(&self.a, x, r);
            r.par_iter_mut().zip(b).for_each(|(r, b)| *r = b - *r);
        }
        self.smoother.apply::<K>(r, d);
        d.par_iter_mut().for_each(|d| *d /= theta);
        for step in 0..CHEBYSHEV_DEGREE {
            x.par_iter_mut().zip(&*d).for_each(|(x, d)| *x += d);
            if step + 1 == CHEBYSHEV_DEGREE {
                break;
            }
            gather_fixed::<K>(&self.a, d, z);
            r.par_iter_mut().zip(&*z).for_each(|(r, z)| *r -= z);
            self.smoother.apply::<K>(r, z);
            let rho_next = 1.0 / (2.0 * sigma - rho);
            let (keep, add) = (rho_next * rho, 2.0 * rho_next / delta);
            d.par_iter_mut().zip(&*z).for_each(|(d, z)| *d = keep * *d + add * z);
            rho = rho_next;
        }
    }
}

/// Column j's row indices and values.
fn column(m: &SparseColMat<usize, f64>, j: usize) -> (&[usize], &[f64]) {
    let range = m.symbolic().col_range(j);
    (&m.symbolic().row_idx()[range.clone()], &m.val()[range])
}

/// y = Mᵀ x for k interleaved columns: one gather per column of `m`
/// (the widths the solvers use compiled for their width: the inner loop
/// then runs in registers, 3-4x the runtime-width loop's speed).
pub fn gather(m: &SparseColMat<usize, f64>, x: &[f64], k: usize, y: &mut [f64]) {
    match k {
        1 => gather_fixed::<1>(m, x, y),
        2 => gather_fixed::<2>(m, x, y),
        4 => gather_fixed::<4>(m, x, y),
        6 => gather_fixed::<6>(m, x, y),
        8 => gather_fixed::<8>(m, x, y),
        _ => {
            // in slabs of 8 columns, then the rest one by one
            let n = x.len() / k;
            let mut xs = vec![0.0; n * 8];
            let mut ys = vec![0.0; m.ncols() * 8];
            let mut c0 = 0;
            while c0 < k {
                let w = if k - c0 >= 8 {
                    8
                } else if k - c0 >= 4 {
                    4
                } else {
                    1
                };
                xs.par_chunks_mut(w)
                    .zip(x.par_chunks(k))
                    .for_each(|(a, b)| a.copy_from_slice(&b[c0..c0 + w]));
                match w {
                    8 => gather_fixed::<8>(m, &xs[..n * 8], &mut ys),
                    4 => gather_fixed::<4>(m, &xs[..n * 4], &mut ys[..m.ncols() * 4]),
                    _ => gather_fixed::<1>(m, &xs[..n], &mut ys[..m.ncols()]),
                }
                y.par_chunks_mut(k)
                    .zip(ys.par_chunks(w))
                    .for_each(|(a, b)| a[c0..c0 + w].copy_from_slice(b));
                c0 += w;
            }
        }
    }
}

fn gather_fixed<const K: usize>(m: &SparseColMat<usize, f64>, x: &[f64], y: &mut [f64]) {
    const CHUNK: usize = 256;
    let (col_ptr, row_idx, val) = (m.symbolic().col_ptr(), m.symbolic().row_idx(), m.val());
    assert!(m.symbolic().col_nnz().is_none() && x.len() == m.nrows() * K && y.len() == m.ncols() * K);
    y.par_chunks_mut(CHUNK * K).enumerate().for_each(|(chunk, ys)| {
        for (local, yc) in ys.chunks_exact_mut(K).enumerate() {
            let c = chunk * CHUNK + local;
            let mut acc = [0.0f64; K];
            for e in col_ptr[c]..col_ptr[c + 1] {
                let (r, v) = (row_idx[e], val[e]);
                let xr: &[f64; K] = x[r * K..r * K + K].try_into().expect("width");
                for t in 0..K {
                    acc[t] += v * xr[t];
                }
            }
            yc.copy_from_slice(&acc);
        }
    });
}

impl BlockInverse {
    fn new(a: &SymmetricSparse, start: &[usize]) -> Result<Self, MultigridError> {
        let nb = start.len() - 1;
        let mut offset = Vec::with_capacity(nb + 1);
        let mut total = 0;
        for b in 0..nb {
            offset.push(total);
            let s = start[b + 1] - start[b];
            total += s * s;
        }
        offset.push(total);
        let blocks: Vec<Result<Vec<f64>, MultigridError>> = (0..nb)
            .into_par_iter()
            .map(|b| {
                let (lo, hi) = (start[b], start[b + 1]);
                let s = hi - lo;
                let mut m = nalgebra::DMatrix::<f64>::zeros(s, s);
                for j in lo..hi {
                    let (rows, vals) = column(a, j);
                    for (&i, &v) in rows.iter().zip(vals) {
                        if (lo..hi).contains(&i) {
                            m[(i - lo, j - lo)] = v;
                        }
                    }
                }
                let inv = m
                    .cholesky()
                    .ok_or_else(|| MultigridError::Setup(format!("diagonal block {b} is not positive definite")))?
                    .inverse();
                Ok(inv.transpose().as_slice().to_vec())
            })
            .collect();
        let mut inv = Vec::with_capacity(total);
        for block in blocks {
            inv.extend(block?);
        }
        Ok(Self {
            start: start.to_vec(),
            offset,
            inv,
        })
    }

    /// z = D⁻¹ r on K interleaved columns.
    fn apply<const K: usize>(&self, r: &[f64], z: &mut [f64]) {
        let nb = self.start.len() - 1;
        // chunks of 256 blocks, each writing its own rows of z
        let mut pieces: Vec<(usize, &mut [f64])> = Vec::with_capacity(nb / 256 + 1);
        let mut rest = z;
        for first in (0..nb).step_by(256) {
            let last = (first + 256).min(nb);
            let (head, tail) = rest.split_at_mut((self.start[last] - self.start[first]) * K);
            pieces.push((first, head));
            rest = tail;
        }
        pieces.into_par_iter().for_each(|(first, zs)| {
            let base = self.start[first];
            let last = (first + 256).min(nb);
            for b in first..last {
                let (lo, hi) = (self.start[b], self.start[b + 1]);
                let s = hi - lo;
                let m = &self.inv[self.offset[b]..self.offset[b] + s * s];
                for i in 0..s {
                    let mut acc = [0.0f64; K];
                    for j in 0..s {
                        let mij = m[i * s + j];
                        let rj: &[f64; K] = r[(lo + j) * K..(lo + j + 1) * K].try_into().expect("width");
                        for t in 0..K {
                            acc[t] += mij * rj[t];
                        }
                    }
                    zs[(lo + i - base) * K..(lo + i - base + 1) * K].copy_from_slice(&acc);
                }
            }
        });
    }
}

/// The six rigid motions at the nodes (three translations, three rotations
/// about the centroid, scaled to the extent), row i*3+d of a n x 6 matrix.
fn rigid_motions(coords: &[[f64; 3]]) -> Vec<[f64; 6]> {
    let nv = coords.len().max(1) as f64;
    let mut c = [0.0; 3];
    coords.iter().for_each(|p| (0..3).for_each(|d| c[d] += p[d] / nv));
    let extent = coords
        .iter()
        .flat_map(|p| (0..3).map(move |d| (p[d] - c[d]).abs()))
        .fold(0.0f64, f64::max)
        .max(f64::MIN_POSITIVE);
    let mut out = Vec::with_capacity(3 * coords.len());
    for p in coords {
        let (x, y, z) = ((p[0] - c[0]) / extent, (p[1] - c[1]) / extent, (p[2] - c[2]) / extent);
        out.push([1.0, 0.0, 0.0, 0.0, z, -y]);
        out.push([0.0, 1.0, 0.0, -z, 0.0, x]);
        out.push([0.0, 0.0, 1.0, y, -x, 0.0]);
    }
    out
}

/// Power iteration for the largest eigenvalue of D⁻¹A (12 steps from a
/// fixed pseudo-random start: an estimate from below, hence the caller's 1.1).
fn largest_eigenvalue(a: &SymmetricSparse, d: &BlockInverse) -> f64 {
    let n = a.nrows();
    let mut x: Vec<f64> = (0..n)
        .map(|i| (((i * 7919 + 13) % 1009) as f64 / 1009.0) - 0.5)
        .collect();
    let mut y = vec![0.0; n];
    let mut z = vec![0.0; n];
    let mut lambda = 0.0;
    for _ in 0..12 {
        let norm = crate::linalg::norm(&x);
        x.iter_mut().for_each(|v| *v /= norm);
        gather(a, &x, 1, &mut y);
        d.apply::<1>(&y, &mut z);
        lambda = crate::linalg::norm(&z);
        std::mem::swap(&mut x, &mut z);
    }
    lambda
}

/// Aggregates of the node blocks of `start`: `agg[b]` is block b's aggregate.
fn aggregate(a: &SymmetricSparse, start: &[usize]) -> Vec<u32> {
    let nb = start.len() - 1;
    let mut block_of = vec![0u32; a.nrows()];
    for b in 0..nb {
        block_of[start[b]..start[b + 1]].iter_mut().for_each(|v| *v = b as u32);
    }
    // strong neighbours of each block (squared Frobenius norms of blocks)
    let neighbours: Vec<Vec<(u32, f64)>> = (0..nb)
        .into_par_iter()
        .map(|b| {
            let mut sums: Vec<(u32, f64)> = Vec::new();
            for j in start[b]..start[b + 1] {
                let (rows, vals) = column(a, j);
                for (&i, &v) in rows.iter().zip(vals) {
                    let bi = block_of[i];
                    match sums.iter_mut().find(|(x, _)| *x == bi) {
                        Some(e) => e.1 += v * v,
                        None => sums.push((bi, v * v)),
                    }
                }
            }
            sums
        })
        .collect();
    let diag: Vec<f64> = neighbours
        .iter()
        .enumerate()
        .map(|(b, s)| s.iter().find(|(x, _)| *x as usize == b).map_or(0.0, |e| e.1.sqrt()))
        .collect();
    let strong: Vec<Vec<(u32, f64)>> = neighbours
        .into_iter()
        .enumerate()
        .map(|(b, s)| {
            s.into_iter()
                .filter(|&(j, w)| j as usize != b && w.sqrt() >= STRENGTH * (diag[b] * diag[j as usize]).sqrt())
                .collect()
        })
        .collect();
    let mut agg = vec![NONE; nb];
    let mut count = 0u32;
    // pass 1: a node whose strong neighbours are all free roots an aggregate
    for b in 0..nb {
        if agg[b] == NONE && strong[b].iter().all(|&(j, _)| agg[j as usize] == NONE) {
            agg[b] = count;
            strong[b].iter().for_each(|&(j, _)| agg[j as usize] = count);
            count += 1;
        }
    }
    // pass 2: the rest join their strongest aggregated neighbour's aggregate
    let first = agg.clone();
    for b in 0..nb {
        if agg[b] == NONE {
            let best = strong[b]
                .iter()
                .filter(|&&(j, _)| first[j as usize] != NONE)
                .max_by(|x, y| x.1.total_cmp(&y.1));
            if let Some(&(j, _)) = best {
                agg[b] = first[j as usize];
            }
        }
    }
    // pass 3: whatever is left (no strong neighbour aggregated) on its own
    for b in 0..nb {
        if agg[b] == NONE {
            agg[b] = count;
            for &(j, _) in &strong[b] {
                if agg[j as usize] == NONE {
                    agg[j as usize] = count;
                }
            }
            count += 1;
        }
    }
    agg
}

/// An aggregate's unknowns, its orthonormal columns and their coefficients R.
type AggregateBasis = (Vec<usize>, Vec<Vec<f64>>, Vec<[f64; 6]>);

/// The tentative prolongator: per aggregate, its rows of the near-null
/// space orthonormalised (Gram-Schmidt twice, dependent columns dropped),
/// the coarse unknowns' blocks and the coarse near-null space (the
/// Gram-Schmidt coefficients R, so that P_tent R = B).
fn tentative_prolongator(
    start: &[usize],
    agg: &[u32],
    nullspace: &[[f64; 6]],
) -> (SparseColMat<usize, f64>, Vec<usize>, Vec<[f64; 6]>) {
    let n = *start.last().expect("blocks");
    let count = agg.iter().map(|&a| a as usize + 1).max().unwrap_or(0);
    let mut members: Vec<Vec<usize>> = vec![Vec::new(); count];
    for (b, &a) in agg.iter().enumerate() {
        members[a as usize].push(b);
    }
    let per_aggregate: Vec<AggregateBasis> = members
        .par_iter()
        .map(|blocks| {
            let rows: Vec<usize> = blocks.iter().flat_map(|&b| start[b]..start[b + 1]).collect();
            let mut q: Vec<Vec<f64>> = Vec::new();
            let mut r: Vec<[f64; 6]> = Vec::new();
            for col in 0..6 {
                let original: Vec<f64> = rows.iter().map(|&i| nullspace[i][col]).collect();
                let norm0 = crate::linalg::norm(&original);
                let mut v = original;
                let mut coeff = vec![0.0; q.len()];
                for _ in 0..2 {
                    for (l, ql) in q.iter().enumerate() {
                        let h = crate::linalg::dot(ql, &v);
                        coeff[l] += h;
                        v.iter_mut().zip(ql).for_each(|(v, q)| *v -= h * q);
                    }
                }
                let norm = crate::linalg::norm(&v);
                coeff.iter().enumerate().for_each(|(l, &h)| r[l][col] = h);
                if norm > 1e-8 * norm0 && norm0 > 0.0 {
                    v.iter_mut().for_each(|x| *x /= norm);
                    q.push(v);
                    let mut row = [0.0; 6];
                    row[col] = norm;
                    r.push(row);
                }
            }
            (rows, q, r)
        })
        .collect();
    let mut coarse_start = vec![0];
    let mut coarse_nullspace = Vec::new();
    let mut triplets = Vec::new();
    for (rows, q, r) in per_aggregate {
        let base = *coarse_start.last().expect("start");
        for (l, ql) in q.iter().enumerate() {
            for (&i, &v) in rows.iter().zip(ql) {
                triplets.push(faer::sparse::Triplet::new(i, base + l, v));
            }
        }
        coarse_nullspace.extend(r);
        coarse_start.push(base + q.len());
    }
    let nc = *coarse_start.last().expect("start");
    let p = SparseColMat::try_new_from_triplets(n, nc, &triplets).expect("tentative prolongator");
    (p, coarse_start, coarse_nullspace)
}

/// P = (I − ω D⁻¹A) P_tent with D A's diagonal and ω = 4 / (3 λmax(D⁻¹A)).
fn smooth_prolongator(
    a: &SymmetricSparse,
    tentative: &SparseColMat<usize, f64>,
) -> Result<SparseColMat<usize, f64>, MultigridError> {
    let n = a.nrows();
    // 1x1 blocks: `inv[i]` is 1 / A_ii (a non-positive A_ii is refused)
    let point = BlockInverse::new(a, &(0..=n).collect::<Vec<_>>())?;
    let omega = 4.0 / (3.0 * largest_eigenvalue(a, &point));
    let mut s = a.clone();
    {
        let (symbolic, values) = s.parts_mut();
        for j in 0..n {
            let range = symbolic.col_range(j);
            for (idx, &i) in range.clone().zip(&symbolic.row_idx()[range]) {
                values[idx] *= -omega * point.inv[i];
                if i == j {
                    values[idx] += 1.0;
                }
            }
        }
    }
    faer::sparse::linalg::matmul::sparse_sparse_matmul(s.as_ref(), tentative.as_ref(), 1.0, Par::rayon(0))
        .map_err(|e| MultigridError::Setup(format!("{e:?}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// P_tent R = B: the tentative prolongator and the coarse near-null
    /// space reproduce the fine one (every rigid motion is exactly in the
    /// coarse space), and P_tent's columns are orthonormal.
    #[test]
    fn the_tentative_prolongator_carries_the_rigid_motions() {
        // a 4x3x2 lattice of nodes, aggregated in blocks of 2x3x2 and one
        // single node (rank 3: its rotations are dependent)
        let mut coords = Vec::new();
        for i in 0..4 {
            for j in 0..3 {
                for k in 0..2 {
                    coords.push([i as f64 * 0.1, j as f64 * 0.2 + 0.05 * i as f64, k as f64 * 0.3]);
                }
            }
        }
        coords.push([1.0, 1.0, 1.0]);
        let nodes = coords.len();
        let start: Vec<usize> = (0..=nodes).map(|i| 3 * i).collect();
        let agg: Vec<u32> = (0..nodes)
            .map(|v| if v == nodes - 1 { 2 } else { (v / 12) as u32 })
            .collect();
        let b = rigid_motions(&coords);
        let (p, coarse_start, coarse_b) = tentative_prolongator(&start, &agg, &b);
        assert_eq!(coarse_start, vec![0, 6, 12, 15], "6 + 6 + 3 coarse unknowns");
        let dense = p.to_dense();
        for col in 0..6 {
            for row in 0..3 * nodes {
                let got: f64 = (0..p.ncols()).map(|c| dense[(row, c)] * coarse_b[c][col]).sum();
                assert!(
                    (got - b[row][col]).abs() <= 1e-12,
                    "row {row} column {col}: {got} vs {}",
                    b[row][col]
                );
            }
        }
        for a in 0..p.ncols() {
            for c in 0..p.ncols() {
                let dot: f64 = (0..3 * nodes).map(|r| dense[(r, a)] * dense[(r, c)]).sum();
                let want = if a == c { 1.0 } else { 0.0 };
                assert!((dot - want).abs() <= 1e-12, "columns {a}, {c}: {dot}");
            }
        }
    }

    /// Uncoupled nodes (a diagonal matrix: no strong connection) leave
    /// every aggregate one node: coarsening stalls, and the setup says so
    /// instead of factoring a dense matrix of the fine size.
    #[test]
    fn a_stalled_coarsening_is_an_error() {
        let n = 3 * 4000;
        let triplets: Vec<faer::sparse::Triplet<usize, usize, f64>> = (0..n)
            .map(|i| faer::sparse::Triplet::new(i, i, 1.0 + (i % 7) as f64))
            .collect();
        let a = SparseColMat::try_new_from_triplets(n, n, &triplets).expect("matrix");
        let coords: Vec<[f64; 3]> = (0..n / 3).map(|v| [v as f64, 0.5 * v as f64, 0.0]).collect();
        match Multigrid::new(&a, &coords) {
            Err(MultigridError::Setup(reason)) => assert!(reason.contains("stalled at 12000"), "{reason}"),
            other => panic!("expected a stalled coarsening, got {:?}", other.map(|m| m.dims)),
        }
    }

    /// The block product of every width equals the one-column product
    /// column by column, to the last bit (the same terms in the same order).
    #[test]
    fn the_block_product_is_the_column_products() {
        let triplets: Vec<faer::sparse::Triplet<usize, usize, f64>> = (0..40)
            .flat_map(|j| {
                (0..40)
                    .filter(move |i| (i * 7 + j * 3) % 5 == 0 || *i == j)
                    .map(move |i| faer::sparse::Triplet::new(i, j, ((i * 13 + j * 29) % 17) as f64 - 8.0))
            })
            .collect();
        let m = SparseColMat::try_new_from_triplets(40, 40, &triplets).expect("matrix");
        for k in [1usize, 2, 3, 4, 5, 6, 8, 11, 16] {
            let x: Vec<f64> = (0..40 * k).map(|e| ((e * 7919) % 101) as f64 / 50.0 - 1.0).collect();
            let mut y = vec![0.0; 40 * k];
            gather(&m, &x, k, &mut y);
            for c in 0..k {
                let xc: Vec<f64> = (0..40).map(|i| x[i * k + c]).collect();
                let mut yc = vec![0.0; 40];
                gather(&m, &xc, 1, &mut yc);
                for i in 0..40 {
                    assert_eq!(y[i * k + c], yc[i], "width {k}, column {c}, row {i}");
                }
            }
        }
    }
}
