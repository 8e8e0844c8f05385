//! Finite-difference checks, shared by every test that verifies a derivative.
//!
//! The stencil is the fourth-order central difference
//! f'(x) ≈ [f(x−2h) − 8 f(x−h) + 8 f(x+h) − f(x+2h)] / (12h),
//! which is exact for polynomials of degree ≤ 4. StVK energy is quartic in
//! the displacement along any line (forces cubic, tangent quadratic), so on
//! these models the only error left is roundoff, and a tolerance of 1e-6
//! tests the analytic formula rather than the step size.

pub use crate::linalg::norm;

/// Derivative of a vector-valued `f` at `x` along `dir`.
pub fn directional_derivative<F>(f: F, x: &[f64], dir: &[f64], h: f64) -> Vec<f64>
where
    F: Fn(&[f64]) -> Vec<f64>,
{
    let at = |t: f64| -> Vec<f64> {
        let y: Vec<f64> = x.iter().zip(dir).map(|(xi, di)| xi + t * di).collect();
        f(&y)
    };
    let (m2, m1, p1, p2) = (at(-2.0 * h), at(-h), at(h), at(2.0 * h));
    (0..m1.len())
        .map(|i| (m2[i] - 8.0 * m1[i] + 8.0 * p1[i] - p2[i]) / (12.0 * h))
        .collect()
}

/// Derivative of a scalar `f` at `x` along `dir`.
pub fn directional_derivative_scalar<F>(f: F, x: &[f64], dir: &[f64], h: f64) -> f64
where
    F: Fn(&[f64]) -> f64,
{
    directional_derivative(|y| vec![f(y)], x, dir, h)[0]
}

/// ‖a − b‖ / max(‖a‖, ‖b‖), 0 when both vanish.
pub fn relative_error(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    let diff = a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum::<f64>().sqrt();
    let scale = norm(a).max(norm(b));
    if scale == 0.0 { 0.0 } else { diff / scale }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stencil_is_exact_for_quartics() {
        let f = |x: &[f64]| x[0].powi(4) - 3.0 * x[0] * x[1].powi(3) + x[1];
        let x = [0.7, -1.3];
        let d = [0.4, 1.1];
        let fd = directional_derivative_scalar(f, &x, &d, 0.37);
        let exact = (4.0 * x[0].powi(3) - 3.0 * x[1].powi(3)) * d[0] + (-9.0 * x[0] * x[1].powi(2) + 1.0) * d[1];
        assert!((fd - exact).abs() < 1e-12 * exact.abs());
    }

    #[test]
    fn relative_error_detects_a_difference() {
        assert_eq!(relative_error(&[0.0, 0.0], &[0.0, 0.0]), 0.0);
        assert!((relative_error(&[1.0, 0.0], &[1.0, 0.1]) - 0.1 / (1.01f64).sqrt()).abs() < 1e-15);
    }
}
