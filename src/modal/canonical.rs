//! A canonical basis inside exactly degenerate eigenspaces.
//!
//! A square bar's bending pairs (and any symmetric body's) are degenerate:
//! the solver returns an arbitrary orthonormal basis of the pair, and the
//! modal derivatives and the nonlinear energy samples of the fit depend on
//! it. Every downstream stage becomes independent of the solver's choice
//! when the modes of such a cluster are first rotated to a basis fixed by
//! the problem: the eigenvectors of the mass of their x components (then
//! y, then z, where x is itself degenerate on the cluster), each signed so
//! that a fixed generic weighted sum of its entries is positive. No frame-independent form can split
//! a degeneracy that a symmetry of the body causes (the symmetry maps such
//! a form onto itself), so the choice is tied to the axes.

use nalgebra::DMatrix;

use super::analysis::{FineSystem, ModalBasis};
use crate::fem::sym_matvec;

/// Eigenvalues closer than this (relative) are exactly degenerate: a
/// solver's basis inside them is arbitrary. (Near-degenerate pairs, split
/// by more, have well-defined eigenvectors and are left alone.)
pub const DEGENERATE_RELATIVE: f64 = 1e-6;

/// Index ranges of the exactly degenerate clusters (size >= 2).
pub fn degenerate_clusters(eigenvalues: &[f64]) -> Vec<std::ops::Range<usize>> {
    let mut out = Vec::new();
    let mut start = 0;
    while start < eigenvalues.len() {
        let mut end = start + 1;
        while end < eigenvalues.len()
            && (eigenvalues[end] - eigenvalues[start]).abs() <= DEGENERATE_RELATIVE * eigenvalues[end].abs()
        {
            end += 1;
        }
        if end - start > 1 {
            out.push(start..end);
        }
        start = end;
    }
    out
}

/// Rotates the modes of every exactly degenerate cluster of `basis` to the
/// canonical basis (M-orthonormality is kept: the rotation is orthogonal).
/// Returns how many clusters were rotated.
pub fn canonicalize_clusters(system: &FineSystem, basis: &mut ModalBasis) -> usize {
    let clusters = degenerate_clusters(&basis.eigenvalues);
    for range in &clusters {
        let modes: Vec<Vec<f64>> = basis.modes[range.clone()].to_vec();
        let m = modes.len();
        // mass of the axis-a components: Q_ij = (P_a ψ_i)ᵀ M (P_a ψ_j)
        let form = |axis: usize| {
            let parts: Vec<Vec<f64>> = modes
                .iter()
                .map(|u| {
                    let mut p = vec![0.0; u.len()];
                    p.iter_mut().zip(u).skip(axis).step_by(3).for_each(|(pi, ui)| *pi = *ui);
                    system.dofs.restrict(&p)
                })
                .collect();
            let mp: Vec<Vec<f64>> = parts
                .iter()
                .map(|p| {
                    let mut y = vec![0.0; p.len()];
                    sym_matvec(&system.mass, p, &mut y);
                    y
                })
                .collect();
            DMatrix::from_fn(m, m, |i, j| {
                parts[i].iter().zip(&mp[j]).map(|(a, b)| a * b).sum::<f64>()
            })
        };
        let mut rotation = DMatrix::<f64>::identity(m, m);
        for axis in 0..3 {
            let q = form(axis);
            let eig = nalgebra::SymmetricEigen::new((&q + q.transpose()) * 0.5);
            let mut order: Vec<usize> = (0..m).collect();
            order.sort_by(|&a, &b| eig.eigenvalues[b].total_cmp(&eig.eigenvalues[a]));
            let sorted: Vec<f64> = order.iter().map(|&k| eig.eigenvalues[k]).collect();
            let distinct = sorted
                .windows(2)
                .all(|w| (w[0] - w[1]).abs() > 1e-8 * sorted[0].abs().max(1e-300));
            rotation = DMatrix::from_fn(m, m, |i, j| eig.eigenvectors[(i, order[j])]);
            if distinct {
                break;
            }
        }
        for j in 0..m {
            let mut v = vec![0.0; modes[0].len()];
            for (i, u) in modes.iter().enumerate() {
                let c = rotation[(i, j)];
                v.iter_mut().zip(u).for_each(|(vi, ui)| *vi += c * ui);
            }
            // sign: a generic weighted sum is positive (robust to roundoff,
            // unlike "the largest entry", which ties on symmetric meshes)
            let s: f64 = v
                .iter()
                .enumerate()
                .map(|(k, x)| x * (1.0 + (k as f64 * 0.618_034).fract()))
                .sum();
            if s < 0.0 {
                v.iter_mut().for_each(|x| *x = -*x);
            }
            basis.modes[range.start + j] = v;
        }
    }
    clusters.len()
}
