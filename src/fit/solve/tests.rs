//! The solvers against dense oracles and known optima.

use super::barrier::barrier;
use super::coordinates::{SQRT2, min_eig6};
use super::paper::det_adj;
use super::*;
use nalgebra::{DMatrix, SymmetricEigen};

use crate::rng::Rng;

/// Random tensors and problems from the crate's one RNG.
impl Rng {
    fn next(&mut self) -> f64 {
        self.signed()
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
    let mut rng = Rng::new(7);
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
    let mut rng = Rng::new(11);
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
    let mut rng = Rng::new(3);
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
    let mut rng = Rng::new(5);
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
    let mut rng = Rng::new(9);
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
    let mut rng = Rng::new(21);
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
    let mut rng = Rng::new(33);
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
    let mut rng = Rng::new(44);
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
    let mut rng = Rng::new(55);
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
    let mut rng = Rng::new(77);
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
