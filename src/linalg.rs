//! Dense vector helpers on plain slices, shared by the iterative solvers
//! (Lanczos, projected CG, Newton) so every one sums in the same order.

/// aᵀb, summed left to right.
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// ‖a‖₂.
pub fn norm(a: &[f64]) -> f64 {
    dot(a, a).sqrt()
}
