//! Dense vector helpers on plain slices, shared by the iterative solvers
//! (Lanczos, projected CG, Newton) so every one sums in the same order.

/// aᵀb over the shorter length, in eight interleaved partial sums (lane
/// `i` takes the entries `i mod 8`) combined in a fixed tree, then the
/// tail: the order is fixed, so results do not depend on threads, and the
/// compiler can vectorise it (a single running sum cannot be reordered and
/// runs at one add per FP latency: the Lanczos' reorthogonalisation on a
/// coarse model spent most of its time there).
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f64 = ca.remainder().iter().zip(cb.remainder()).map(|(x, y)| x * y).sum();
    let mut lanes = [0.0f64; 8];
    for (x, y) in ca.zip(cb) {
        for ((l, xi), yi) in lanes.iter_mut().zip(x).zip(y) {
            *l += xi * yi;
        }
    }
    let l = lanes;
    (((l[0] + l[4]) + (l[2] + l[6])) + ((l[1] + l[5]) + (l[3] + l[7]))) + tail
}

/// ‖a‖₂.
pub fn norm(a: &[f64]) -> f64 {
    dot(a, a).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn dot_matches_the_plain_sum_at_every_length() {
        for n in [0, 1, 7, 8, 9, 16, 31, 100] {
            let a: Vec<f64> = (0..n).map(|i| (i as f64 * 0.37).sin()).collect();
            let b: Vec<f64> = (0..n).map(|i| (i as f64 * 1.3).cos() + 0.5).collect();
            let plain: f64 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
            let scale: f64 = a.iter().zip(&b).map(|(x, y)| (x * y).abs()).sum::<f64>().max(1.0);
            assert!((dot(&a, &b) - plain).abs() <= 1e-14 * scale, "n = {n}");
        }
        // the shorter length, like a zip
        assert_eq!(dot(&[1.0, 2.0, 3.0], &[4.0, 5.0]), 14.0);
        assert_eq!(norm(&[3.0, 4.0]), 5.0);
    }
}
