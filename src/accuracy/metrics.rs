//! The accuracy metrics of BENCHMARKS.md, as pure functions of recorded
//! data, so they can be tested on synthetic inputs with known answers.

/// Relative error |f_c − f_f| / f_f of paired frequencies: (mean, max).
pub fn frequency_error(fine_hz: &[f64], coarse_hz: &[f64]) -> (f64, f64) {
    assert_eq!(fine_hz.len(), coarse_hz.len());
    let errs: Vec<f64> = fine_hz.iter().zip(coarse_hz).map(|(f, c)| (c - f).abs() / f).collect();
    let mean = errs.iter().sum::<f64>() / errs.len().max(1) as f64;
    (mean, errs.iter().copied().fold(0.0, f64::max))
}

/// sqrt(Σ ‖u_c − u_f‖²) / sqrt(Σ ‖u_f‖²) over any set of probe
/// displacements (`static_err` over probes; `traj_err` over probes × time
/// steps: pass them flattened in the same order).
pub fn displacement_error(fine: &[[f64; 3]], coarse: &[[f64; 3]]) -> f64 {
    assert_eq!(fine.len(), coarse.len());
    let (mut num, mut den) = (0.0, 0.0);
    for (f, c) in fine.iter().zip(coarse) {
        num += (0..3).map(|i| (c[i] - f[i]).powi(2)).sum::<f64>();
        den += (0..3).map(|i| f[i].powi(2)).sum::<f64>();
    }
    if den == 0.0 {
        if num == 0.0 { 0.0 } else { f64::INFINITY }
    } else {
        (num / den).sqrt()
    }
}

/// Pairs each fine mode with a distinct coarse mode by the modal assurance
/// criterion: `mac[i][j]` for fine mode i and coarse mode j; greedily takes
/// the globally best remaining pair (so a degenerate pair of fine modes maps
/// onto the matching pair of coarse modes, whatever basis either solver
/// picked). Returns, per fine mode, the coarse index and its MAC.
pub fn mac_pairing(mac: &[Vec<f64>]) -> Vec<(usize, f64)> {
    let nc = mac.first().map_or(0, |r| r.len());
    assert!(nc >= mac.len(), "need at least as many coarse modes as fine modes");
    crate::fit::pair_by_mac(mac)
}

/// The size of the main deflection of `u` (one displacement per probe):
/// sqrt(Σ_p (u(p)·e(p))²), with `e(p)` the main direction at probe p
/// (a unit vector, or zero where there is none).
pub fn main_deflection(u: &[[f64; 3]], directions: &[[f64; 3]]) -> f64 {
    assert_eq!(u.len(), directions.len());
    let dot = |a: &[f64; 3], b: &[f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
    u.iter()
        .zip(directions)
        .map(|(x, e)| dot(x, e).powi(2))
        .sum::<f64>()
        .sqrt()
}

/// The spurious off-axis response: sqrt(Σ_p ‖u(p) − (u(p)·e(p)) e(p)‖²)
/// (the part of `u` orthogonal to the main direction at each probe)
/// divided by `reference`, the fine model's main deflection
/// (`main_deflection` of the fine response). Infinite for a zero
/// reference with a nonzero off-axis part, 0 when both are zero.
pub fn off_axis_response(u: &[[f64; 3]], directions: &[[f64; 3]], reference: f64) -> f64 {
    assert_eq!(u.len(), directions.len());
    let off: f64 = u
        .iter()
        .zip(directions)
        .map(|(x, e)| {
            let along = x[0] * e[0] + x[1] * e[1] + x[2] * e[2];
            (0..3).map(|i| (x[i] - along * e[i]).powi(2)).sum::<f64>()
        })
        .sum::<f64>()
        .sqrt();
    if reference == 0.0 {
        if off == 0.0 { 0.0 } else { f64::INFINITY }
    } else {
        off / reference
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frequency_error_on_known_values() {
        let (mean, max) = frequency_error(&[1.0, 2.0, 4.0], &[1.1, 2.0, 3.0]);
        assert!((mean - (0.1 + 0.0 + 0.25) / 3.0).abs() < 1e-15);
        assert!((max - 0.25).abs() < 1e-15);
    }

    #[test]
    fn displacement_error_on_known_values() {
        let fine = [[3.0, 0.0, 0.0], [0.0, 4.0, 0.0]];
        let coarse = [[3.0, 0.0, 1.0], [0.0, 4.0, 0.0]];
        assert!((displacement_error(&fine, &coarse) - 0.2).abs() < 1e-15);
        assert_eq!(displacement_error(&fine, &fine), 0.0);
    }

    #[test]
    fn mac_pairing_resolves_swapped_modes() {
        // coarse modes 0 and 1 are fine modes 1 and 0; coarse 2 is a mix
        let mac = vec![vec![0.1, 0.95, 0.3], vec![0.9, 0.05, 0.4], vec![0.0, 0.1, 0.8]];
        assert_eq!(mac_pairing(&mac).iter().map(|p| p.0).collect::<Vec<_>>(), vec![1, 0, 2]);
        // a fine mode that matches an already taken coarse mode best gets the next best
        let mac = vec![vec![0.99, 0.2], vec![0.98, 0.6]];
        assert_eq!(mac_pairing(&mac).iter().map(|p| p.0).collect::<Vec<_>>(), vec![0, 1]);
    }
}
