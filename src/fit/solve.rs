//! Constrained least-squares solvers for the per-element elasticity-tensor fit.
//!
//! The symmetric 6x6 Voigt tensor `C` is parameterised by the 21-vector `c` in Frobenius-isometric
//! coordinates (`c = [C00..C55, sqrt(2) C_kl for k<l row-major]`, see [`UNKNOWN_ENTRIES`]), so that
//! `||c||_2 = ||C||_F` and the basis matrices `E_a` (with `C = sum_a c_a E_a`) are orthonormal.
//!
//! All modes minimise `f(c) = 1/2 c^T H c - g^T c + tikhonov/2 ||c - prior||^2` on an internally
//! normalised copy of the problem (`c = s x` with `s = ||prior||`, `f = sigma * phi` with
//! `sigma = s^2 ||H + t I||_F`), so every tolerance is relative and the result scales exactly with
//! the units of `H`, `g`, `prior` and `floor`.

use nalgebra::{Cholesky, Matrix6, SMatrix, SVector, SymmetricEigen, U21};
use nlopt::{Algorithm, FailState, Nlopt, Target};
use std::cell::Cell;

pub type Vec21 = SVector<f64, 21>;
pub type Mat21 = SMatrix<f64, 21, 21>;

const SQRT2: f64 = std::f64::consts::SQRT_2;

/// Index map of the parameterisation: entry `a` of `c` is `C[UNKNOWN_ENTRIES[a]]` (times sqrt(2) off the diagonal).
#[rustfmt::skip]
pub const UNKNOWN_ENTRIES: [(usize, usize); 21] = [
    (0, 0), (1, 1), (2, 2), (3, 3), (4, 4), (5, 5), (0, 1), (0, 2), (0, 3), (0, 4), (0, 5),
    (1, 2), (1, 3), (1, 4), (1, 5), (2, 3), (2, 4), (2, 5), (3, 4), (3, 5), (4, 5),
];

/// Paper mode: invertibility is imposed as `det(C / ||prior||) >= PAPER_DET_FLOOR`. Since every eigenvalue of
/// `C / ||prior||` is at most `||C|| / ||prior||` (about 1), this keeps `min eig(C) >~ 1e-12 ||prior||`, i.e. `C`
/// numerically invertible; a much smaller floor (e.g. `(1e-8)^6`) admits tensors that are singular to working
/// precision, because one tiny eigenvalue times five O(1) ones still exceeds it.
pub const PAPER_DET_FLOOR: f64 = 1e-12;

/// The quadratic fit problem (see module docs for the objective).
#[derive(Debug, Clone)]
pub struct QuadraticProblem {
    /// Symmetric PSD 21x21 Hessian (symmetrised internally; tiny negative eigenvalues are clipped).
    pub h: Mat21,
    pub g: Vec21,
    /// The volume-averaged fine tensor (SPD): feasible start and normalisation scale.
    pub prior: Vec21,
    /// `>= 0`: adds `tikhonov/2 ||c - prior||^2` to `f`.
    pub tikhonov: f64,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Constraint {
    /// `C - floor I` positive semi-definite; `floor > 0` is absolute (same units as `C`).
    Spd {
        floor: f64,
    },
    /// The paper's constraints: every entry of `C` `>= 0` and `det(C) > 0` (invertible).
    Paper,
    None,
}

#[derive(Debug, Clone)]
pub struct FitSolution {
    pub c: Vec21,
    pub tensor: Matrix6<f64>,
    /// `f(c)` including the Tikhonov term and its constant.
    pub objective: f64,
    pub constraint_active: bool,
    /// Newton steps (Spd), objective evaluations (Paper), 0 for direct solves.
    pub iterations: usize,
    pub min_eigenvalue: f64,
    /// Condition number of `H + tikhonov I`, capped at `1/f64::EPSILON` (numerically singular).
    pub condition_number: f64,
    pub method: &'static str,
    /// Relative KKT residual (stationarity, dual feasibility and complementarity; see each mode).
    pub kkt_residual: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum FitError {
    #[error("{method} did not converge after {iterations} iterations: {reason}")]
    NotConverged {
        method: &'static str,
        iterations: usize,
        reason: String,
    },
    #[error("infeasible or invalid problem: {reason}")]
    Infeasible { reason: String },
    #[error("non-finite {what}")]
    NonFinite { what: String },
}

/// Symmetric 6x6 tensor from Frobenius-isometric coordinates.
pub fn tensor_from_vector(c: &Vec21) -> Matrix6<f64> {
    let mut m = Matrix6::zeros();
    for (a, &(k, l)) in UNKNOWN_ENTRIES.iter().enumerate() {
        if k == l {
            m[(k, k)] = c[a];
        } else {
            m[(k, l)] = c[a] / SQRT2;
            m[(l, k)] = c[a] / SQRT2;
        }
    }
    m
}

/// Frobenius-isometric coordinates of (the symmetric part of) a 6x6 tensor; `v_a = <T, E_a>_F`.
pub fn vector_from_tensor(t: &Matrix6<f64>) -> Vec21 {
    let mut c = Vec21::zeros();
    for (a, &(k, l)) in UNKNOWN_ENTRIES.iter().enumerate() {
        c[a] = if k == l {
            t[(k, k)]
        } else {
            (t[(k, l)] + t[(l, k)]) / SQRT2
        };
    }
    c
}

fn min_eig6(m: &Matrix6<f64>) -> f64 {
    SymmetricEigen::new(*m).eigenvalues.min()
}

fn shifted(x: &Vec21, floor: f64) -> Matrix6<f64> {
    let mut m = tensor_from_vector(x);
    for i in 0..6 {
        m[(i, i)] -= floor;
    }
    m
}

fn strictly_feasible(x: &Vec21, floor: f64) -> bool {
    x.iter().all(|v| v.is_finite()) && Cholesky::new(shifted(x, floor)).is_some()
}

/// `-log det(X)`, `X = T(x) - floor I`, with gradient `-vft(X^-1)` and Hessian
/// `tr(X^-1 E_a X^-1 E_b) = vft(X^-1 E_a X^-1)_b`; `None` unless X is PD.
fn barrier(x: &Vec21, floor: f64) -> Option<(f64, Vec21, Mat21, Matrix6<f64>)> {
    let chol = Cholesky::new(shifted(x, floor))?;
    let logdet = 2.0 * (0..6).map(|i| chol.l_dirty()[(i, i)].ln()).sum::<f64>();
    let w = chol.inverse();
    let mut hess = Mat21::zeros();
    for (a, &(k, l)) in UNKNOWN_ENTRIES.iter().enumerate() {
        let m = if k == l {
            w.column(k) * w.column(k).transpose()
        } else {
            (w.column(k) * w.column(l).transpose() + w.column(l) * w.column(k).transpose()) / SQRT2
        };
        hess.set_column(a, &vector_from_tensor(&m));
    }
    Some((-logdet, -vector_from_tensor(&w), hess, w))
}

/// Solve `a d = b` for SPD `a`, with a small ridge as fallback against roundoff.
fn solve_spd(a: &Mat21, b: &Vec21) -> Option<Vec21> {
    let scale = a.diagonal().amax().max(f64::MIN_POSITIVE);
    let mut ridge = 0.0;
    for _ in 0..6 {
        let mut m = *a;
        for i in 0..21 {
            m[(i, i)] += ridge;
        }
        if let Some(ch) = Cholesky::new(m) {
            let d = ch.solve(b);
            if d.iter().all(|v| v.is_finite()) {
                return Some(d);
            }
        }
        ridge = if ridge == 0.0 { 1e-15 * scale } else { ridge * 100.0 };
    }
    None
}

/// The normalised problem `phi(x) = 1/2 x^T h x - g^T x`, `c = s x`, `f(c) = sigma phi(x) + const`.
struct Scaled {
    h: Mat21,
    g: Vec21,
    prior: Vec21,
    s: f64,
    eig: SymmetricEigen<f64, U21>,
    cond: f64,
}

impl Scaled {
    fn phi(&self, x: &Vec21) -> f64 {
        0.5 * x.dot(&(self.h * x)) - self.g.dot(x)
    }
    fn grad(&self, x: &Vec21) -> Vec21 {
        self.h * x - self.g
    }
    /// Magnitude of the objective's terms at `x`, used to make tolerances relative.
    fn magnitude(&self, x: &Vec21) -> f64 {
        (0.5 * x.dot(&(self.h * x))).abs() + self.g.dot(x).abs() + self.phi(x).abs()
    }
    /// Least-norm unconstrained minimiser (pseudo-inverse, relative cutoff 1e-12).
    fn unconstrained(&self) -> Vec21 {
        let lmax = self.eig.eigenvalues.max();
        let mut x = Vec21::zeros();
        for i in 0..21 {
            let lam = self.eig.eigenvalues[i];
            if lam > 1e-12 * lmax {
                let v = self.eig.eigenvectors.column(i);
                x += v * (v.dot(&self.g) / lam);
            }
        }
        x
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

fn non_finite(what: &str) -> FitError {
    FitError::NonFinite { what: what.into() }
}

fn infeasible(reason: String) -> FitError {
    FitError::Infeasible { reason }
}

fn not_converged(method: &'static str, iterations: usize, reason: &str) -> FitError {
    FitError::NotConverged {
        method,
        iterations,
        reason: reason.into(),
    }
}

fn prepare(p: &QuadraticProblem) -> Result<Scaled, FitError> {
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
type Raw = (Vec21, &'static str, bool, usize, f64);

fn finish(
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

fn stationarity(sc: &Scaled, x: &Vec21) -> f64 {
    let r = sc.grad(x).norm();
    r / (sc.g.norm() + (sc.h * x).norm()).max(f64::MIN_POSITIVE)
}

/// Minimise `f` (see module docs) subject to `constraint`.
///
/// * `None`: least-norm unconstrained minimiser (symmetric eigendecomposition / pseudo-inverse with a
///   relative cutoff of 1e-12), `method = "pseudo-inverse"`.
/// * `Spd { floor }`: the unconstrained minimiser if `C >= floor I` already (`method = "unconstrained"`,
///   inactive); otherwise a primal log-barrier interior-point method, `method = "log-barrier"`.
///   NLopt is not used here on purpose: it has no semidefinite constraints, expressing the constraint as
///   `min eig(C) >= floor` is nonsmooth where the smallest eigenvalue is multiple (the typical situation at
///   the solution, e.g. eigenvalue clipping), and SLSQP gives no optimality guarantee. The barrier problem
///   `phi(x) - mu log det(C - floor I)` is self-concordant, so damped Newton on the 21 variables converges
///   globally and quadratically; each `mu` stage (decreased by 10) takes a few steps of a 21x21 Cholesky,
///   about 30-100 steps overall, and the duality gap `6 mu` certifies optimality.
///   `kkt_residual` = max(relative dual infeasibility `max(0, -min eig Z) / ||Z||`, relative complementarity
///   `|<Z, X>| / (||Z|| ||X||)`) with the dual `Z = mat(grad f(c))` (the exact multiplier at the optimum; the
///   barrier's `mu X^-1` converges to it) and `X = C - floor I`; primal feasibility holds strictly.
/// * `Paper`: entries `>= 0` (bounds) and `det(C/||prior||) >= PAPER_DET_FLOOR`, by NLopt SLSQP from `prior`
///   clipped to `>= 0`, followed by an exact solve on the free set; `method = "slsqp"` (or
///   `"unconstrained"` when the unconstrained minimiser is feasible). The det constraint makes the feasible
///   set non-convex, so in the rare case where it is active the result is a local optimum; `C` is not
///   guaranteed positive definite (see `min_eigenvalue`). `kkt_residual` is the relative bound-constrained
///   KKT residual (with a least-squares multiplier for the det constraint when it is active).
pub fn solve(problem: &QuadraticProblem, constraint: &Constraint) -> Result<FitSolution, FitError> {
    let sc = prepare(problem)?;
    let x_unc = sc.unconstrained();
    let unc = |method| finish(problem, &sc, (x_unc, method, false, 0, stationarity(&sc, &x_unc)));
    match *constraint {
        Constraint::None => unc("pseudo-inverse"),
        Constraint::Spd { floor } => {
            if !floor.is_finite() {
                return Err(non_finite("floor"));
            }
            if floor <= 0.0 {
                return Err(infeasible(format!("Spd floor = {floor} must be > 0")));
            }
            let fl = floor / sc.s;
            if min_eig6(&tensor_from_vector(&x_unc)) >= fl {
                return unc("unconstrained");
            }
            let (x, iters, kkt) = solve_barrier(&sc, fl, &x_unc)?;
            let active = min_eig6(&tensor_from_vector(&x)) - fl <= 1e-6 * fl.max(x.norm());
            finish(problem, &sc, (x, "log-barrier", active, iters, kkt))
        }
        Constraint::Paper => {
            if x_unc.iter().all(|&v| v >= 0.0) && det_adj(&x_unc).0 >= PAPER_DET_FLOOR {
                return unc("unconstrained");
            }
            let (x, iters, active, kkt) = solve_paper(&sc, PAPER_DET_FLOOR)?;
            finish(problem, &sc, (x, "slsqp", active, iters, kkt))
        }
    }
}

const MAX_NEWTON: usize = 500;

fn solve_barrier(sc: &Scaled, fl: f64, x_unc: &Vec21) -> Result<(Vec21, usize, f64), FitError> {
    let not_conv = |iterations, reason: &str| not_converged("log-barrier", iterations, reason);
    // Strictly feasible start: the prior, shifted by a multiple of I if needed.
    let mut x = sc.prior;
    let lam0 = min_eig6(&tensor_from_vector(&x));
    let margin = fl.max(1e-3 * x.norm());
    if lam0 < fl + margin {
        for i in 0..6 {
            x[i] += fl + margin - lam0;
        }
    }
    let (_, bg0, _, _) = barrier(&x, fl).ok_or_else(|| not_conv(0, "could not build a strictly feasible start"))?;
    // mu0: best central-path fit of the gradient at the start, at least the suboptimality bound / 6.
    let g0 = sc.grad(&x);
    let mu_fit = -g0.dot(&bg0) / bg0.norm_squared();
    let sub = (sc.phi(&x) - sc.phi(x_unc)).max(0.0) / 6.0;
    let mut mu = mu_fit.max(sub).max(1e-10 * sc.magnitude(&x)).max(f64::MIN_POSITIVE);
    let mut iters = 0;
    loop {
        let (mut stage, mut prev) = (0, f64::INFINITY);
        let w = loop {
            let (_, bg, bh, w) = barrier(&x, fl).ok_or_else(|| not_conv(iters, "iterate left the interior"))?;
            let grad = sc.grad(&x) + bg * mu;
            let hess = sc.h + bh * mu;
            let d = solve_spd(&hess, &(-grad)).ok_or_else(|| not_conv(iters, "singular Newton system"))?;
            let lam2 = (-grad.dot(&d) / mu).max(0.0);
            // Quadratic convergence: stop when tiny, or when roundoff stalls the decrease.
            if lam2 <= 1e-20 || (lam2 <= 1e-8 && lam2 > 0.25 * prev) || (stage >= 50 && lam2 <= 1e-4) {
                break w;
            }
            prev = lam2;
            if stage >= 50 || iters >= MAX_NEWTON {
                return Err(not_conv(iters, &format!("Newton decrement^2 {lam2:.1e}, mu {mu:.1e}")));
            }
            // Damped Newton (self-concordant): the step stays inside the Dikin ellipsoid.
            let lam = lam2.sqrt();
            let mut t = if lam > 0.25 { 1.0 / (1.0 + lam) } else { 1.0 };
            while !strictly_feasible(&(x + d * t), fl) {
                t *= 0.5;
                if t < 1e-12 {
                    return Err(not_conv(iters, "line search failed"));
                }
            }
            x += d * t;
            iters += 1;
            stage += 1;
            if x.norm() > 1e12 {
                return Err(infeasible("objective unbounded below on the SPD cone".into()));
            }
        };
        // Duality gap 6 mu, small relative to the objective and to ||Z|| ||X|| (so the solution's distance
        // to the boundary is converged too), or at roundoff level.
        let (z, xs) = (w * mu, shifted(&x, fl));
        let mag = sc.magnitude(&x);
        if (6.0 * mu <= 1e-10 * mag && 6.0 * mu <= 1e-10 * z.norm() * xs.norm()) || 6.0 * mu <= 1e-16 * mag {
            return Ok((x, iters, sdp_kkt(sc, &x, fl)));
        }
        mu /= 10.0;
    }
}

/// Optimality certificate with the dual `Z = mat(grad f)`: relative dual infeasibility `max(0, -min eig Z)/||Z||`
/// and complementarity `|<Z, X>| / (||Z|| ||X||)`, `X = C - floor I` (primal feasibility holds strictly).
fn sdp_kkt(sc: &Scaled, x: &Vec21, fl: f64) -> f64 {
    let z = tensor_from_vector(&sc.grad(x));
    let xs = shifted(x, fl);
    let zn = z.norm();
    if zn == 0.0 {
        return 0.0;
    }
    let dual = (-min_eig6(&z)).max(0.0) / zn;
    dual.max((z * xs).trace().abs() / (zn * xs.norm()).max(f64::MIN_POSITIVE))
}

/// `det(T(x))` and the gradient `vft(adj T(x))` (exact for singular matrices, via eigendecomposition).
fn det_adj(x: &Vec21) -> (f64, Vec21) {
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

fn solve_paper(sc: &Scaled, delta: f64) -> Result<(Vec21, usize, bool, f64), FitError> {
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

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;

    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> f64 {
            self.0 ^= self.0 << 13;
            self.0 ^= self.0 >> 7;
            self.0 ^= self.0 << 17;
            (self.0 >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
        }
        fn orth6(&mut self) -> Matrix6<f64> {
            Matrix6::from_fn(|_, _| self.next()).qr().q()
        }
        fn orth21(&mut self) -> Mat21 {
            Mat21::from_fn(|_, _| self.next()).qr().q()
        }
        fn vec(&mut self) -> Vec21 {
            Vec21::from_fn(|_, _| self.next())
        }
    }

    /// Q diag(eigs) Q^T with a random orthogonal Q.
    fn tensor_with_eigs(rng: &mut Rng, eigs: [f64; 6]) -> Matrix6<f64> {
        let q = rng.orth6();
        q * Matrix6::from_diagonal(&eigs.into()) * q.transpose()
    }

    /// SPD 21x21 with log-spaced eigenvalues from 1 down to 1/cond (rank `rank`).
    fn hessian(rng: &mut Rng, cond: f64, rank: usize) -> Mat21 {
        let q = rng.orth21();
        let d = Vec21::from_fn(|i, _| if i < rank { cond.powf(-(i as f64) / 20.0) } else { 0.0 });
        let h = q * Mat21::from_diagonal(&d) * q.transpose();
        (h + h.transpose()) * 0.5
    }

    fn qp(h: Mat21, g: Vec21) -> QuadraticProblem {
        QuadraticProblem {
            h,
            g,
            prior: iso_prior(),
            tikhonov: 0.0,
        }
    }

    fn iso_prior() -> Vec21 {
        vector_from_tensor(&(Matrix6::identity() * 2.0))
    }

    fn rel(a: &Vec21, b: &Vec21) -> f64 {
        (a - b).norm() / b.norm()
    }

    fn obj(p: &QuadraticProblem, c: &Vec21) -> f64 {
        0.5 * c.dot(&(p.h * c)) - p.g.dot(c) + 0.5 * p.tikhonov * (c - p.prior).norm_squared()
    }

    #[test]
    fn round_trip_and_isometry() {
        let mut rng = Rng(7);
        let c = rng.vec();
        let t = tensor_from_vector(&c);
        assert_eq!(t, t.transpose());
        assert!((vector_from_tensor(&t) - c).norm() < 1e-15);
        assert!((c.norm() - t.norm()).abs() < 1e-14);
        assert_eq!(t[(1, 3)], c[12] / SQRT2);
        for (a, &(k, l)) in UNKNOWN_ENTRIES.iter().enumerate() {
            assert!(k <= l && (a < 6) == (k == l));
        }
    }

    #[test]
    fn barrier_gradient_and_hessian_match_finite_differences() {
        let mut rng = Rng(11);
        let floor = 0.3;
        let x = vector_from_tensor(&tensor_with_eigs(&mut rng, [0.5, 0.8, 1.0, 1.5, 2.0, 3.0]));
        let (_, grad, hess, _) = barrier(&x, floor).unwrap();
        let eps = 1e-6;
        let mut fd_g = Vec21::zeros();
        let mut fd_h = Mat21::zeros();
        for a in 0..21 {
            let mut e = Vec21::zeros();
            e[a] = eps;
            let (vp, gp, _, _) = barrier(&(x + e), floor).unwrap();
            let (vm, gm, _, _) = barrier(&(x - e), floor).unwrap();
            fd_g[a] = (vp - vm) / (2.0 * eps);
            fd_h.set_column(a, &((gp - gm) / (2.0 * eps)));
        }
        assert!((fd_g - grad).norm() / grad.norm() < 1e-6, "{}", (fd_g - grad).norm());
        assert!((fd_h - hess).norm() / hess.norm() < 1e-6, "{}", (fd_h - hess).norm());
        // and the det gradient used by the Paper mode
        let (_, dg) = det_adj(&x);
        let fd = Vec21::from_fn(|a, _| {
            let mut e = Vec21::zeros();
            e[a] = eps;
            (det_adj(&(x + e)).0 - det_adj(&(x - e)).0) / (2.0 * eps)
        });
        assert!((fd - dg).norm() / dg.norm() < 1e-6);
    }

    #[test]
    fn none_matches_linear_system_and_least_norm() {
        let mut rng = Rng(3);
        let h = hessian(&mut rng, 1e4, 21);
        let p = qp(h, rng.vec());
        let s = solve(&p, &Constraint::None).unwrap();
        let exact = h.lu().solve(&p.g).unwrap();
        assert!(rel(&s.c, &exact) < 1e-10 && !s.constraint_active && s.kkt_residual < 1e-10);
        assert!((s.condition_number / 1e4 - 1.0).abs() < 1e-6);
        let mut pt = p.clone();
        pt.tikhonov = 0.5;
        let st = solve(&pt, &Constraint::None).unwrap();
        let exact = (h + Mat21::identity() * 0.5)
            .lu()
            .solve(&(p.g + p.prior * 0.5))
            .unwrap();
        assert!(rel(&st.c, &exact) < 1e-12);
        // rank-deficient H, consistent g: least-norm solution = pseudo-inverse
        let hs = hessian(&mut rng, 1e3, 15);
        let g = hs * rng.vec();
        let ps = qp(hs, g);
        let s = solve(&ps, &Constraint::None).unwrap();
        let pinv = DMatrix::from_column_slice(21, 21, hs.as_slice())
            .pseudo_inverse(1e-10)
            .unwrap();
        let reference = Vec21::from_column_slice((pinv * DMatrix::from_column_slice(21, 1, g.as_slice())).as_slice());
        assert!(rel(&s.c, &reference) < 1e-8, "{}", rel(&s.c, &reference));
        assert!(s.condition_number >= 1e15 && (hs * s.c - g).norm() < 1e-12 * g.norm());
    }

    #[test]
    fn spd_returns_feasible_unconstrained_minimiser() {
        let mut rng = Rng(5);
        let h = hessian(&mut rng, 1e3, 21);
        let target = vector_from_tensor(&tensor_with_eigs(&mut rng, [1.0, 1.2, 2.0, 3.0, 4.0, 5.0]));
        let p = qp(h, h * target);
        let s = solve(&p, &Constraint::Spd { floor: 0.1 }).unwrap();
        let n = solve(&p, &Constraint::None).unwrap();
        assert_eq!(s.c, n.c);
        assert!(!s.constraint_active && s.method == "unconstrained" && rel(&s.c, &target) < 1e-9);
    }

    fn clipping_problem(rng: &mut Rng) -> (QuadraticProblem, Matrix6<f64>, f64) {
        let floor = 0.1;
        let q = rng.orth6();
        let eigs = [-1.0, 0.5, 1.0, 2.0, 3.0, 4.0];
        let t = q * Matrix6::from_diagonal(&eigs.into()) * q.transpose();
        let clipped = eigs.map(|l: f64| l.max(floor));
        let expect = q * Matrix6::from_diagonal(&clipped.into()) * q.transpose();
        let p = qp(Mat21::identity(), vector_from_tensor(&t));
        (p, expect, floor)
    }

    #[test]
    fn spd_eigenvalue_clipping_is_exact() {
        let mut rng = Rng(9);
        let (p, expect, floor) = clipping_problem(&mut rng);
        let s = solve(&p, &Constraint::Spd { floor }).unwrap();
        let err = (s.tensor - expect).norm() / expect.norm();
        assert!(err < 1e-7, "err {err}");
        assert!(s.constraint_active && s.method == "log-barrier" && s.min_eigenvalue > floor);
        assert!((s.min_eigenvalue - floor) < 1e-8 && s.kkt_residual < 1e-6, "{s:?}");
        eprintln!(
            "clipping: {} Newton steps, err {err:.2e}, kkt {:.2e}",
            s.iterations, s.kkt_residual
        );
    }

    /// Accelerated projected gradient with restarts (projection = eigenvalue clipping in Frobenius norm).
    fn projected_gradient(p: &QuadraticProblem, floor: f64, iters: usize) -> Vec21 {
        let lip = SymmetricEigen::new(p.h).eigenvalues.max();
        let project = |v: &Vec21| {
            let e = SymmetricEigen::new(tensor_from_vector(v));
            let d = e.eigenvalues.map(|l| l.max(floor));
            vector_from_tensor(&(e.eigenvectors * Matrix6::from_diagonal(&d) * e.eigenvectors.transpose()))
        };
        let (mut x, mut y, mut t) = (project(&p.prior), project(&p.prior), 1.0f64);
        for _ in 0..iters {
            let xn = project(&(y - (p.h * y - p.g) / lip));
            if obj(p, &xn) > obj(p, &x) {
                t = 1.0;
                y = x;
                continue;
            }
            let tn = 0.5 * (1.0 + (1.0 + 4.0 * t * t).sqrt());
            y = xn + (xn - x) * ((t - 1.0) / tn);
            x = xn;
            t = tn;
        }
        x
    }

    fn ill_conditioned_problem(rng: &mut Rng) -> (QuadraticProblem, f64) {
        let h = hessian(rng, 1e8, 21);
        let target = vector_from_tensor(&tensor_with_eigs(rng, [-2.0, -0.5, 0.3, 1.0, 2.0, 3.0]));
        (qp(h, h * target), 0.05)
    }

    #[test]
    fn spd_ill_conditioned_is_optimal() {
        let mut rng = Rng(21);
        let (p, floor) = ill_conditioned_problem(&mut rng);
        let s = solve(&p, &Constraint::Spd { floor }).unwrap();
        assert!(s.min_eigenvalue >= floor && s.constraint_active);
        // Dual certificate: Z = mat(grad f) must be PSD and complementary to X = C - floor I.
        let z = tensor_from_vector(&(p.h * s.c - p.g));
        let x = s.tensor - Matrix6::identity() * floor;
        let zn = z.norm();
        eprintln!(
            "Z: min eig {:.3e} <Z,X> {:.3e} (rel)",
            min_eig6(&z) / zn,
            (z * x).trace() / zn / x.norm()
        );
        assert!(
            min_eig6(&z) > -1e-6 * zn && (z * x).trace().abs() < 1e-8 * zn * x.norm(),
            "{z}"
        );
        let reference = projected_gradient(&p, floor, 200_000);
        let (fr, fs) = (obj(&p, &reference), s.objective);
        let scale = fs.abs().max(0.5 * p.g.dot(&p.h.lu().solve(&p.g).unwrap()));
        eprintln!(
            "ill-conditioned: ours {fs:.15e} reference {fr:.15e}, {} steps",
            s.iterations
        );
        assert!((fr - fs).abs() < 1e-8 * scale && fr >= fs - 1e-12 * scale);
        assert!(s.kkt_residual < 1e-6, "{}", s.kkt_residual);
    }

    #[test]
    fn solutions_scale_exactly() {
        let mut rng = Rng(33);
        let (pc, floor_c) = ill_conditioned_problem(&mut rng);
        let (pb, _, floor_b) = clipping_problem(&mut rng);
        let mut pt = pc.clone();
        pt.tikhonov = 1e-3;
        let (_, pp, _) = paper_problems(&mut rng);
        for (p, cons, tol) in [
            (&pc, Constraint::Spd { floor: floor_c }, 1e-9),
            (&pb, Constraint::Spd { floor: floor_b }, 1e-9),
            (&pt, Constraint::Spd { floor: floor_c }, 1e-9),
            (&pp, Constraint::Paper, 1e-9),
            (&pb, Constraint::Paper, 1e-7), // det constraint active: limited by SLSQP's accuracy
            (&pc, Constraint::None, 1e-7),  // cond 1e8 amplifies the rounding of the scaled inputs
        ] {
            let base = solve(p, &cons).unwrap();
            for (beta, alpha) in [(1e-12, 1e-6), (1e12, 1e6), (1e12, 1e-6), (1e-12, 1e6)] {
                let q = QuadraticProblem {
                    h: p.h * beta,
                    g: p.g * (alpha * beta),
                    prior: p.prior * alpha,
                    tikhonov: p.tikhonov * beta,
                };
                let c = match cons {
                    Constraint::Spd { floor } => Constraint::Spd { floor: floor * alpha },
                    other => other,
                };
                let s = solve(&q, &c).unwrap();
                let r = rel(&(s.c / alpha), &base.c);
                assert!(
                    r < tol,
                    "{cons:?} {beta} {alpha} {tol} {r} {} {}",
                    s.kkt_residual,
                    base.kkt_residual
                );
                assert!((s.objective / (alpha * alpha * beta) - base.objective).abs() < tol * base.objective.abs());
                assert_eq!(s.constraint_active, base.constraint_active);
            }
        }
    }

    fn objective_of_naive_clipping(p: &QuadraticProblem) -> f64 {
        let unc = solve(p, &Constraint::None).unwrap().c;
        obj(p, &unc.map(|v| v.max(0.0)))
    }

    /// Target with a negative off-diagonal entry: (separable H, coupled H, indices of negative entries).
    fn paper_problems(rng: &mut Rng) -> (QuadraticProblem, QuadraticProblem, Vec<usize>) {
        let mut t = tensor_with_eigs(rng, [1.0, 1.5, 2.0, 2.5, 3.0, 4.0]);
        t[(0, 1)] = -0.3;
        t[(1, 0)] = -0.3;
        let target = vector_from_tensor(&t);
        let negative: Vec<usize> = (0..21).filter(|&i| target[i] < 0.0).collect();
        assert!(!negative.is_empty() && negative.iter().all(|&i| i >= 6));
        let hd = Mat21::from_diagonal(&Vec21::from_fn(|i, _| 1.0 + i as f64));
        let h = hessian(rng, 1e3, 21);
        let sep = qp(hd, hd * target);
        (sep, qp(h, h * target), negative)
    }

    #[test]
    fn paper_clips_negative_entries() {
        let mut rng = Rng(44);
        let (p, coupled, negative) = paper_problems(&mut rng);
        let target = p.h.lu().solve(&p.g).unwrap();
        // separable H: the exact solution is the clipped target
        let s = solve(&p, &Constraint::Paper).unwrap();
        assert!(s.method == "slsqp" && s.constraint_active && s.kkt_residual < 1e-9);
        assert!(negative.iter().all(|&i| s.c[i] == 0.0));
        assert!(rel(&s.c, &target.map(|v| v.max(0.0))) < 1e-10);
        assert!(s.objective <= objective_of_naive_clipping(&p) + 1e-12 * s.objective.abs());
        // coupled H: bounds respected, KKT holds, at least as good as naive clipping
        let p = coupled;
        let s = solve(&p, &Constraint::Paper).unwrap();
        let grad = p.h * s.c - p.g;
        let gs = p.g.norm();
        assert!(s.c.iter().all(|&v| v >= 0.0) && s.tensor.iter().all(|&v| v >= 0.0));
        assert!((0..21).all(|i| if s.c[i] > 0.0 {
            grad[i].abs() < 1e-8 * gs
        } else {
            grad[i] > -1e-8 * gs
        }));
        assert!(s.objective <= objective_of_naive_clipping(&p) + 1e-12 * s.objective.abs());
        eprintln!("paper: {} evaluations, kkt {:.2e}", s.iterations, s.kkt_residual);
    }

    #[test]
    fn paper_returns_feasible_unconstrained_minimiser() {
        let mut rng = Rng(55);
        let t = Matrix6::from_fn(|i, j| if i == j { 5.0 } else { 0.1 + 0.05 * (i + j) as f64 });
        let h = hessian(&mut rng, 1e2, 21);
        let p = qp(h, h * vector_from_tensor(&t));
        let s = solve(&p, &Constraint::Paper).unwrap();
        assert!(!s.constraint_active && s.method == "unconstrained" && (s.tensor - t).norm() < 1e-10 * t.norm());
    }

    #[test]
    fn paper_keeps_determinant_positive() {
        // nonnegative target with det < 0: the det constraint (or the bounds) must bind
        let mut t = Matrix6::identity();
        t[(0, 1)] = 2.0;
        t[(1, 0)] = 2.0;
        let p = qp(Mat21::identity(), vector_from_tensor(&t));
        let s = solve(&p, &Constraint::Paper).unwrap();
        assert!(s.constraint_active && s.c.iter().all(|&v| v >= 0.0));
        assert!(s.tensor.determinant() > 0.0, "{}", s.tensor);
        assert!(s.objective <= obj(&p, &p.prior));
    }

    #[test]
    fn non_finite_and_invalid_inputs_are_errors() {
        let base = qp(Mat21::identity(), iso_prior());
        let (mut p1, mut p2, mut p3, mut p4) = (base.clone(), base.clone(), base.clone(), base.clone());
        (p1.h[(3, 4)], p2.g[0], p3.prior[20], p4.tikhonov) = (f64::NAN, f64::INFINITY, f64::NAN, f64::NAN);
        for p in [&p1, &p2, &p3, &p4] {
            for c in [Constraint::None, Constraint::Paper, Constraint::Spd { floor: 0.1 }] {
                assert!(matches!(solve(p, &c), Err(FitError::NonFinite { .. })));
            }
        }
        let nan_floor = solve(&base, &Constraint::Spd { floor: f64::NAN });
        assert!(matches!(nan_floor, Err(FitError::NonFinite { .. })));
        let neg_floor = solve(&base, &Constraint::Spd { floor: -1.0 });
        assert!(matches!(neg_floor, Err(FitError::Infeasible { .. })));
        let indefinite = solve(&qp(-Mat21::identity(), iso_prior()), &Constraint::None);
        assert!(matches!(indefinite, Err(FitError::Infeasible { .. })));
        let huge = qp(Mat21::identity() * 1e300, iso_prior() * 1e300);
        assert!(solve(&huge, &Constraint::Spd { floor: 0.1 }).is_ok());
    }

    #[test]
    fn timing() {
        let mut rng = Rng(77);
        let problems: Vec<_> = (0..20).map(|_| ill_conditioned_problem(&mut rng)).collect();
        let n = 10;
        for (name, cons) in [("Spd", true), ("Paper", false)] {
            let start = std::time::Instant::now();
            for _ in 0..n {
                for (p, floor) in &problems {
                    let c = if cons {
                        Constraint::Spd { floor: *floor }
                    } else {
                        Constraint::Paper
                    };
                    std::hint::black_box(solve(p, &c).unwrap());
                }
            }
            let per = start.elapsed().as_secs_f64() / (n * problems.len()) as f64;
            eprintln!("{name}: {:.3} ms per solve (cond 1e8, indefinite target)", per * 1e3);
        }
    }
}
