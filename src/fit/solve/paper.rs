//! `paper`: entries >= 0 and det(C/||prior||) >= PAPER_DET_FLOOR, by
//! NLopt SLSQP and a primal active-set polish of the bounds (see
//! `super::solve`).

use std::cell::Cell;

use nalgebra::{Cholesky, Matrix6, SymmetricEigen};
use nlopt::{Algorithm, FailState, Nlopt, Target};

use super::coordinates::{tensor_from_vector, vector_from_tensor};
use super::scaling::Scaled;
use super::{FitError, Vec21, infeasible, non_finite, not_converged};

/// `det(T(x))` and the gradient `vft(adj T(x))` (exact for singular matrices, via eigendecomposition).
pub(super) fn det_adj(x: &Vec21) -> (f64, Vec21) {
    let e = SymmetricEigen::new(tensor_from_vector(x));
    let l = e.eigenvalues;
    let det = l.iter().product::<f64>();
    let mut adj = Matrix6::zeros();
    for i in 0..6 {
        let cof: f64 = (0..6).filter(|&j| j != i).map(|j| l[j]).product();
        let v = e.eigenvectors.column(i);
        adj += v * v.transpose() * cof;
    }
    (det, vector_from_tensor(&adj))
}

fn paper_kkt(sc: &Scaled, x: &Vec21, det_active: bool) -> f64 {
    let gf = sc.grad(x);
    let tol = 1e-12 * x.amax().max(1e-300);
    let free: Vec<usize> = (0..21).filter(|&i| x[i] > tol).collect();
    let mut r = gf;
    if det_active {
        let dg = det_adj(x).1;
        let (num, den) = free
            .iter()
            .fold((0.0, 0.0), |(n, d), &i| (n + gf[i] * dg[i], d + dg[i] * dg[i]));
        if den > 0.0 {
            r -= dg * (num / den).max(0.0);
        }
    }
    let res: f64 = (0..21)
        .map(|i| if free.contains(&i) { r[i] } else { r[i].min(0.0) }.powi(2))
        .sum();
    res.sqrt() / (sc.g.norm() + (sc.h * x).norm()).max(f64::MIN_POSITIVE)
}

/// One SLSQP run from `start` (bounds `x >= 0`, `det(T(x)) >= delta`); returns the point and the evaluation count.
fn run_slsqp(sc: &Scaled, delta: f64, start: &Vec21) -> Result<(Vec21, usize), FitError> {
    let evals = Cell::new(0usize);
    let (h, g) = (&sc.h, &sc.g);
    let objective = |x: &[f64], grad: Option<&mut [f64]>, _: &mut ()| -> f64 {
        evals.set(evals.get() + 1);
        let v = Vec21::from_column_slice(x);
        let hv = h * v;
        if let Some(gr) = grad {
            for i in 0..21 {
                gr[i] = hv[i] - g[i];
            }
        }
        0.5 * v.dot(&hv) - g.dot(&v)
    };
    // delta - det(C) <= 0: a polynomial, smooth everywhere. NLopt leaks the boxed constraint closure, so it
    // captures nothing.
    let det_constraint = move |x: &[f64], grad: Option<&mut [f64]>, _: &mut ()| -> f64 {
        let (det, dg) = det_adj(&Vec21::from_column_slice(x));
        if let Some(gr) = grad {
            for i in 0..21 {
                gr[i] = -dg[i];
            }
        }
        delta - det
    };
    let mut opt = Nlopt::new(Algorithm::Slsqp, 21, objective, Target::Minimize, ());
    let setup_err = |e: FailState| not_converged("slsqp", 0, &format!("NLopt setup failed: {e:?}"));
    opt.set_lower_bounds(&[0.0; 21]).map_err(setup_err)?;
    opt.add_inequality_constraint(det_constraint, (), 0.0)
        .map_err(setup_err)?;
    opt.set_ftol_rel(1e-15).map_err(setup_err)?;
    opt.set_xtol_rel(1e-13).map_err(setup_err)?;
    opt.set_maxeval(3000).map_err(setup_err)?;
    let mut xs: Vec<f64> = start.iter().copied().collect();
    let outcome = opt.optimize(&mut xs);
    drop(opt);
    let iterations = evals.get();
    // RoundoffLimited / ForcedStop may still end at a good point: the caller checks it.
    if let Err((state, _)) = outcome
        && !matches!(state, FailState::RoundoffLimited | FailState::ForcedStop)
    {
        return Err(not_converged("slsqp", iterations, &format!("NLopt: {state:?}")));
    }
    let x = Vec21::from_column_slice(&xs);
    if !x.iter().all(|v| v.is_finite()) {
        return Err(non_finite("SLSQP result"));
    }
    if x.iter().any(|&v| v < -1e-12 * x.amax()) {
        return Err(infeasible("SLSQP result violates the bounds".into()));
    }
    Ok((x.map(|v| v.max(0.0)), iterations))
}

/// Feasibility with a 1e-6 relative tolerance on the det constraint (SLSQP satisfies it to roundoff).
fn paper_feasible(x: &Vec21, delta: f64) -> bool {
    x.iter().all(|v| v.is_finite() && *v >= 0.0) && det_adj(x).0 >= delta * (1.0 - 1e-6)
}

/// Primal active-set method for the bound constraints, started from SLSQP's point; every accepted point keeps
/// `det >= delta` and does not increase the objective. Makes the bound-KKT conditions hold to roundoff.
fn polish_bounds(sc: &Scaled, delta: f64, x0: Vec21) -> Vec21 {
    let mut x = x0;
    let mut bound: [bool; 21] = std::array::from_fn(|i| x[i] <= 1e-9 * x0.amax());
    (0..21).filter(|&i| bound[i]).for_each(|i| x[i] = 0.0);
    if !paper_feasible(&x, delta) || sc.phi(&x) > sc.phi(&x0) {
        return x0;
    }
    for _ in 0..60 {
        let free: Vec<usize> = (0..21).filter(|&i| !bound[i]).collect();
        let n = free.len();
        let hf = nalgebra::DMatrix::from_fn(n, n, |i, j| sc.h[(free[i], free[j])]);
        let gf = nalgebra::DVector::from_fn(n, |i, _| sc.g[free[i]]);
        let sol = Cholesky::new(hf).map(|ch| ch.solve(&gf));
        let Some(sol) = sol.filter(|_| n > 0) else { break };
        let mut y = Vec21::zeros();
        for (k, &i) in free.iter().enumerate() {
            y[i] = sol[k];
        }
        let p = y - x;
        let (mut alpha, mut block) = (1.0, None);
        for &i in &free {
            if p[i] < 0.0 && x[i] + alpha * p[i] < 0.0 {
                alpha = x[i] / -p[i];
                block = Some(i);
            }
        }
        let mut xn = x + p * alpha;
        if let Some(i) = block {
            xn[i] = 0.0;
            bound[i] = true;
        }
        xn.iter_mut().for_each(|v| *v = v.max(0.0));
        if !paper_feasible(&xn, delta) || sc.phi(&xn) > sc.phi(&x) + 1e-15 * sc.magnitude(&x) {
            break;
        }
        x = xn;
        if block.is_none() {
            // subspace minimiser: release the bound with the most negative multiplier, or stop (optimal)
            let grad = sc.grad(&x);
            let gtol = 1e-13 * (sc.g.norm() + (sc.h * x).norm());
            let release = (0..21).filter(|&i| bound[i] && grad[i] < -gtol);
            let Some(j) = release.min_by(|&a, &b| grad[a].total_cmp(&grad[b])) else {
                break;
            };
            bound[j] = false;
        }
    }
    x
}

pub(super) fn solve_paper(sc: &Scaled, delta: f64) -> Result<(Vec21, usize, bool, f64), FitError> {
    let mut x = sc.prior.map(|v| v.max(0.0));
    let mut iterations = 0;
    let mut kkt = f64::INFINITY;
    // SLSQP may stop (RoundoffLimited) short of the optimum: polish, and restart it from there if needed.
    for _ in 0..3 {
        let (xs, it) = run_slsqp(sc, delta, &x)?;
        iterations += it;
        if !paper_feasible(&xs, delta) {
            continue;
        }
        let xs = polish_bounds(sc, delta, xs);
        if paper_feasible(&x, delta) && sc.phi(&xs) > sc.phi(&x) {
            continue;
        }
        x = xs;
        let det_active = det_adj(&x).0 <= delta * (1.0 + 1e-6);
        kkt = paper_kkt(sc, &x, det_active);
        if kkt <= 1e-9 {
            break;
        }
    }
    if !paper_feasible(&x, delta) {
        return Err(not_converged("slsqp", iterations, "det(C) constraint violated"));
    }
    let det_active = det_adj(&x).0 <= delta * (1.0 + 1e-6);
    if !kkt.is_finite() {
        // No SLSQP run improved on the (feasible) start: polish the start on
        // the bounds and report its own KKT residual.
        let polished = polish_bounds(sc, delta, x);
        if paper_feasible(&polished, delta) && sc.phi(&polished) <= sc.phi(&x) {
            x = polished;
        }
        kkt = paper_kkt(sc, &x, det_adj(&x).0 <= delta * (1.0 + 1e-6));
    }
    let active = det_active || x.iter().any(|&v| v <= 1e-12 * x.amax());
    Ok((x, iterations, active, kkt))
}
