//! Conjugate gradients on k right-hand sides side by side, preconditioned
//! by a multigrid V-cycle ([`super::Multigrid`]): each column keeps its
//! own α, β and stopping rule; the products and V-cycles run on the whole
//! interleaved block, so every matrix is streamed once per iteration.

use rayon::prelude::*;

use super::SymmetricSparse;
use super::multigrid::{Multigrid, gather};

/// How a block solve ended, per column.
#[derive(Clone, Debug)]
pub struct BlockPcgReport {
    /// Iterations until each column met the tolerance (or the cap).
    pub iterations: Vec<usize>,
    /// ‖b − A x‖ / ‖b‖ at the end, per column (recomputed, not recursed).
    pub residuals: Vec<f64>,
}

/// Solves A X = B for the k interleaved columns of `b` (entry i*k + c),
/// to relative residual `tol` per column, at most `max_iter` iterations.
pub fn block_pcg(
    a: &SymmetricSparse,
    mg: &Multigrid,
    b: &[f64],
    k: usize,
    tol: f64,
    max_iter: usize,
    cancelled: &(dyn Fn() -> bool + Sync),
) -> Option<(Vec<f64>, BlockPcgReport)> {
    let len = b.len();
    let col_dot = |x: &[f64], y: &[f64]| -> Vec<f64> {
        x.par_chunks(k * 1024)
            .zip(y.par_chunks(k * 1024))
            .map(|(xs, ys)| {
                let mut s = vec![0.0; k];
                for (xr, yr) in xs.chunks(k).zip(ys.chunks(k)) {
                    for c in 0..k {
                        s[c] += xr[c] * yr[c];
                    }
                }
                s
            })
            .reduce(
                || vec![0.0; k],
                |mut s, t| {
                    s.iter_mut().zip(&t).for_each(|(s, t)| *s += t);
                    s
                },
            )
    };
    let bnorm: Vec<f64> = col_dot(b, b).iter().map(|v| v.sqrt()).collect();
    let mut x = vec![0.0; len];
    let mut r = b.to_vec();
    let mut z = vec![0.0; len];
    mg.apply_block(&r, k, &mut z);
    let mut p = z.clone();
    let mut rz = col_dot(&r, &z);
    let mut q = vec![0.0; len];
    let mut done: Vec<bool> = bnorm.iter().map(|&n| n == 0.0).collect();
    let mut iterations = vec![0; k];
    for it in 0..max_iter {
        if done.iter().all(|&d| d) {
            break;
        }
        if cancelled() {
            return None;
        }
        gather(a, &p, k, &mut q);
        let pq = col_dot(&p, &q);
        let alpha: Vec<f64> = (0..k)
            .map(|c| if done[c] || !(pq[c] > 0.0) { 0.0 } else { rz[c] / pq[c] })
            .collect();
        x.par_chunks_mut(k)
            .zip(r.par_chunks_mut(k))
            .zip(p.par_chunks(k).zip(q.par_chunks(k)))
            .for_each(|((xr, rr), (pr, qr))| {
                for c in 0..k {
                    xr[c] += alpha[c] * pr[c];
                    rr[c] -= alpha[c] * qr[c];
                }
            });
        let rr = col_dot(&r, &r);
        for c in 0..k {
            if !done[c] {
                iterations[c] = it + 1;
                if rr[c].sqrt() <= tol * bnorm[c] || !(pq[c] > 0.0) {
                    done[c] = true;
                }
            }
        }
        mg.apply_block(&r, k, &mut z);
        let rz_next = col_dot(&r, &z);
        let beta: Vec<f64> = (0..k)
            .map(|c| {
                if done[c] || rz[c] == 0.0 {
                    0.0
                } else {
                    rz_next[c] / rz[c]
                }
            })
            .collect();
        p.par_chunks_mut(k).zip(z.par_chunks(k)).for_each(|(pr, zr)| {
            for c in 0..k {
                pr[c] = zr[c] + beta[c] * pr[c];
            }
        });
        rz = rz_next;
    }
    // the true residuals
    gather(a, &x, k, &mut q);
    q.par_iter_mut().zip(b).for_each(|(q, b)| *q = b - *q);
    let residuals = col_dot(&q, &q)
        .iter()
        .zip(&bnorm)
        .map(|(r, n)| if *n > 0.0 { r.sqrt() / n } else { 0.0 })
        .collect();
    Some((x, BlockPcgReport { iterations, residuals }))
}
