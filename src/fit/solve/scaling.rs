//! The normalised problem every mode solves (see the parent module), the
//! checks of the input, and the record of a solution in problem units.

use nalgebra::{SymmetricEigen, U21};

use super::coordinates::{min_eig6, tensor_from_vector};
use super::{FitError, FitSolution, Mat21, QuadraticProblem, Vec21, infeasible, non_finite};

/// The normalised problem `phi(x) = 1/2 x^T h x - g^T x`, `c = s x`, `f(c) = sigma phi(x) + const`.
pub(super) struct Scaled {
    pub(super) h: Mat21,
    pub(super) g: Vec21,
    pub(super) prior: Vec21,
    pub(super) s: f64,
    pub(super) eig: SymmetricEigen<f64, U21>,
    pub(super) cond: f64,
}

impl Scaled {
    pub(super) fn phi(&self, x: &Vec21) -> f64 {
        0.5 * x.dot(&(self.h * x)) - self.g.dot(x)
    }
    pub(super) fn grad(&self, x: &Vec21) -> Vec21 {
        self.h * x - self.g
    }
    /// Magnitude of the objective's terms at `x`, used to make tolerances relative.
    pub(super) fn magnitude(&self, x: &Vec21) -> f64 {
        (0.5 * x.dot(&(self.h * x))).abs() + self.g.dot(x).abs() + self.phi(x).abs()
    }
}

/// Overflow-safe Euclidean / Frobenius norm.
fn safe_norm<'a>(v: impl Iterator<Item = &'a f64> + Clone) -> f64 {
    let m = v.clone().fold(0.0f64, |m, x| m.max(x.abs()));
    if m == 0.0 {
        0.0
    } else {
        m * v.map(|x| (x / m).powi(2)).sum::<f64>().sqrt()
    }
}

pub(super) fn prepare(p: &QuadraticProblem) -> Result<Scaled, FitError> {
    let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
    for (what, ok) in [
        ("H", finite(p.h.as_slice())),
        ("g", finite(p.g.as_slice())),
        ("prior", finite(p.prior.as_slice())),
    ] {
        if !ok {
            return Err(non_finite(what));
        }
    }
    if !p.tikhonov.is_finite() {
        return Err(non_finite("tikhonov"));
    }
    if p.tikhonov < 0.0 {
        return Err(infeasible(format!("tikhonov = {} < 0", p.tikhonov)));
    }
    let s = safe_norm(p.prior.iter());
    if !(s > 0.0 && s.is_finite()) {
        return Err(infeasible(format!("||prior|| = {s} must be positive and finite")));
    }
    let ht = (p.h + p.h.transpose()) * 0.5 + Mat21::identity() * p.tikhonov;
    let gt = p.g + p.prior * p.tikhonov;
    let hn = safe_norm(ht.iter());
    // Normalise: h = s^2 Ht / sigma, g = s gt / sigma with sigma = s^2 ||Ht|| (or s ||gt|| for linear f).
    let (h, g) = if hn > 0.0 {
        (ht / hn, gt / hn / s)
    } else {
        let gn = safe_norm(gt.iter());
        (Mat21::zeros(), if gn > 0.0 { gt / gn } else { gt })
    };
    if !(h.iter().chain(g.iter()).all(|v| v.is_finite())) {
        return Err(non_finite("normalised problem (overflow)"));
    }
    let mut eig = SymmetricEigen::new(h);
    let (lmin, lmax) = (eig.eigenvalues.min(), eig.eigenvalues.max());
    if lmin < -1e-9 * lmax.max(0.0) || (lmax <= 0.0 && lmin < 0.0) {
        return Err(infeasible(format!("H not PSD (eigenvalue ratio {})", lmin / lmax)));
    }
    let mut h = h;
    if lmin < 0.0 {
        eig.eigenvalues.iter_mut().for_each(|v| *v = v.max(0.0));
        h = eig.recompose();
    }
    let lmin = lmin.max(0.0);
    let cond = if lmax <= 0.0 {
        1.0 / f64::EPSILON
    } else {
        (lmax / lmin).min(1.0 / f64::EPSILON)
    };
    Ok(Scaled {
        h,
        g,
        prior: p.prior / s,
        s,
        eig,
        cond,
    })
}

/// Problem-units solution record from a normalised iterate.
/// (normalised solution, method, constraint active, iterations, kkt residual)
pub(super) type Raw = (Vec21, &'static str, bool, usize, f64);

pub(super) fn finish(
    p: &QuadraticProblem,
    sc: &Scaled,
    (x, method, active, iterations, kkt): Raw,
) -> Result<FitSolution, FitError> {
    let c = x * sc.s;
    let tensor = tensor_from_vector(&c);
    let objective = 0.5 * c.dot(&(p.h * c)) - p.g.dot(&c) + 0.5 * p.tikhonov * (c - p.prior).norm_squared();
    let min_eigenvalue = min_eig6(&tensor);
    if !(c.iter().all(|v| v.is_finite()) && objective.is_finite() && min_eigenvalue.is_finite() && kkt.is_finite()) {
        return Err(non_finite(&format!("{method} solution")));
    }
    let (constraint_active, condition_number, kkt_residual) = (active, sc.cond, kkt);
    #[rustfmt::skip]
    let sol = FitSolution { c, tensor, objective, constraint_active, iterations, min_eigenvalue, condition_number, method, kkt_residual };
    Ok(sol)
}

pub(super) fn stationarity(sc: &Scaled, x: &Vec21) -> f64 {
    let r = sc.grad(x).norm();
    r / (sc.g.norm() + (sc.h * x).norm()).max(f64::MIN_POSITIVE)
}
