//! `spd`: C - floor I positive semi-definite, by a primal log-barrier
//! interior-point method on the normalised problem (see `super::solve`).

use nalgebra::{Cholesky, Matrix6};

use super::coordinates::{SQRT2, UNKNOWN_ENTRIES, min_eig6, tensor_from_vector, vector_from_tensor};
use super::scaling::Scaled;
use super::{FitError, Mat21, Vec21, infeasible, not_converged};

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
pub(super) fn barrier(x: &Vec21, floor: f64) -> Option<(f64, Vec21, Mat21, Matrix6<f64>)> {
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

const MAX_NEWTON: usize = 500;

/// Duality gap (6 mu, relative to the objective's magnitude) at which a
/// centred point is good enough to stop at when the next stage fails:
/// the objective is then within 1e-8 of its optimum, far below what the
/// fit's data resolve.
const GAP_ACCEPTED: f64 = 1e-8;

pub(super) fn solve_barrier(sc: &Scaled, fl: f64, x_unc: &Vec21) -> Result<(Vec21, usize, f64), FitError> {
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
    // The last centred point and its mu: where a later stage cannot be
    // centred (roundoff at tiny mu on a nearly singular normal matrix,
    // turtle-4x4x4's element 36: decrement 7e-2 after 50 steps at mu
    // 1.5e-16), it is the answer if its duality gap is already negligible.
    let mut centred: Option<(Vec21, f64)> = None;
    loop {
        let (mut stage, mut prev) = (0, f64::INFINITY);
        let fallback = |reason: String, iters: usize| match centred {
            Some((xc, mu_c)) if 6.0 * mu_c <= GAP_ACCEPTED * sc.magnitude(&xc) => Ok((xc, iters, sdp_kkt(sc, &xc, fl))),
            _ => Err(not_conv(iters, &reason)),
        };
        let w = loop {
            let Some((_, bg, bh, w)) = barrier(&x, fl) else {
                return fallback("iterate left the interior".into(), iters);
            };
            let grad = sc.grad(&x) + bg * mu;
            let hess = sc.h + bh * mu;
            let Some(d) = solve_spd(&hess, &(-grad)) else {
                return fallback("singular Newton system".into(), iters);
            };
            let lam2 = (-grad.dot(&d) / mu).max(0.0);
            // Quadratic convergence: stop when tiny, or when roundoff stalls the decrease.
            if lam2 <= 1e-20 || (lam2 <= 1e-8 && lam2 > 0.25 * prev) || (stage >= 50 && lam2 <= 1e-4) {
                break w;
            }
            prev = lam2;
            if stage >= 50 || iters >= MAX_NEWTON {
                return fallback(format!("Newton decrement^2 {lam2:.1e}, mu {mu:.1e}"), iters);
            }
            // Damped Newton (self-concordant): the step stays inside the Dikin ellipsoid.
            let lam = lam2.sqrt();
            let mut t = if lam > 0.25 { 1.0 / (1.0 + lam) } else { 1.0 };
            while !strictly_feasible(&(x + d * t), fl) {
                t *= 0.5;
                if t < 1e-12 {
                    return fallback("line search failed".into(), iters);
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
        centred = Some((x, mu));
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
