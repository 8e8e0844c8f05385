//! The training deformations of the fit: modes and modal derivatives with
//! the weights of paper eq. 3, each scaled to given strain levels and used
//! at +α and −α (DESIGN.md, "Amplitude").

use nalgebra::Matrix3;
use rayon::prelude::*;

use crate::fem::{FemModel, element};

/// Default `method.derivative_cutoff`: derivative pairs whose eq.-3 weight
/// λ1²/(λj λk) falls below it are skipped. At 1e-6 the bar scenes keep all
/// 55 pairs of 10 modes; raise it to model less.
pub const DEFAULT_DERIVATIVE_CUTOFF: f64 = 1e-6;

/// Eigenvalues closer than this (relative) form one cluster: a degenerate
/// eigenspace is treated as a whole, so weights and skips do not depend on
/// the basis a solver picked inside it.
const CLUSTER_RELATIVE: f64 = 1e-3;

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Source {
    Mode(usize),
    Derivative(usize, usize),
}

#[derive(Clone, Debug, PartialEq)]
pub struct Deformation {
    pub source: Source,
    /// Paper eq. 3 (cluster-averaged eigenvalues).
    pub weight: f64,
    pub strain_level: f64,
    /// Signed scale α of the unscaled field: its largest element strain is
    /// `strain_level`.
    pub amplitude: f64,
}

#[derive(Clone, Debug)]
pub struct DeformationOptions {
    pub strain_levels: Vec<f64>,
    pub derivative_cutoff: f64,
}

/// Index ranges of the clusters of ascending eigenvalues (neighbours closer
/// than `CLUSTER_RELATIVE`): such modes are treated as one subspace.
pub fn cluster_ranges(eigenvalues: &[f64]) -> Vec<std::ops::Range<usize>> {
    let mut out = Vec::new();
    let mut start = 0;
    while start < eigenvalues.len() {
        let mut end = start + 1;
        while end < eigenvalues.len()
            && eigenvalues[end] - eigenvalues[end - 1] <= CLUSTER_RELATIVE * eigenvalues[end].abs()
        {
            end += 1;
        }
        out.push(start..end);
        start = end;
    }
    out
}

/// Cluster representative eigenvalue of each mode: the mean over its cluster.
pub fn eigenvalue_clusters(eigenvalues: &[f64]) -> Vec<f64> {
    let mut rep = eigenvalues.to_vec();
    for range in cluster_ranges(eigenvalues) {
        let mean = eigenvalues[range.clone()].iter().sum::<f64>() / range.len() as f64;
        rep[range].iter_mut().for_each(|r| *r = mean);
    }
    rep
}

fn mode_weight(rep: &[f64], j: usize) -> f64 {
    rep[0] / rep[j]
}

fn derivative_weight(rep: &[f64], j: usize, k: usize) -> f64 {
    rep[0] * rep[0] / (rep[j] * rep[k])
}

/// Pairs (j, k), j <= k, whose eq.-3 weight is at least `cutoff`.
pub fn derivative_pairs(eigenvalues: &[f64], cutoff: f64) -> Vec<(usize, usize)> {
    let rep = eigenvalue_clusters(eigenvalues);
    let r = eigenvalues.len();
    (0..r)
        .flat_map(|j| (j..r).map(move |k| (j, k)))
        .filter(|&(j, k)| derivative_weight(&rep, j, k) >= cutoff)
        .collect()
}

/// Largest element strain of a displacement field: max over tets of the
/// largest absolute principal value of the small strain sym(∇u). Linear in
/// u, so scaling a field by α scales it by |α|.
pub fn max_element_strain(model: &FemModel, u: &[f64]) -> f64 {
    (0..model.mesh.num_tets())
        .into_par_iter()
        .map(|e| {
            let h = element::displacement_gradient(&model.shape[e], &element::gather(u, &model.mesh.tets[e]));
            spectral_radius_sym(&((h + h.transpose()) * 0.5))
        })
        .reduce(|| 0.0, f64::max)
}

/// Largest |eigenvalue| of a symmetric 3x3 matrix, closed form (Smith 1961).
fn spectral_radius_sym(a: &Matrix3<f64>) -> f64 {
    let q = a.trace() / 3.0;
    let p1 = a[(0, 1)].powi(2) + a[(0, 2)].powi(2) + a[(1, 2)].powi(2);
    let p2 = (a[(0, 0)] - q).powi(2) + (a[(1, 1)] - q).powi(2) + (a[(2, 2)] - q).powi(2) + 2.0 * p1;
    let p = (p2 / 6.0).sqrt();
    if p == 0.0 {
        return q.abs();
    }
    let b = (a - Matrix3::identity() * q) / p;
    let r = (b.determinant() / 2.0).clamp(-1.0, 1.0);
    let phi = r.acos() / 3.0;
    let e1 = q + 2.0 * p * phi.cos();
    let e3 = q + 2.0 * p * (phi + 2.0 * std::f64::consts::PI / 3.0).cos();
    e1.abs().max(e3.abs())
}

/// The training set: every mode (and every derivative in `derivative_pairs`,
/// given as (pair, field)) at every strain level, at +α and −α.
pub fn deformation_set(
    model: &FemModel,
    eigenvalues: &[f64],
    modes: &[Vec<f64>],
    derivatives: &[((usize, usize), &[f64])],
    options: &DeformationOptions,
) -> Vec<Deformation> {
    let rep = eigenvalue_clusters(eigenvalues);
    let mut fields: Vec<(Source, f64, &[f64])> = modes
        .iter()
        .enumerate()
        .map(|(j, m)| (Source::Mode(j), mode_weight(&rep, j), m.as_slice()))
        .collect();
    fields.extend(
        derivatives
            .iter()
            .map(|&((j, k), f)| (Source::Derivative(j, k), derivative_weight(&rep, j, k), f)),
    );
    let strains: Vec<f64> = fields
        .par_iter()
        .map(|(_, _, f)| max_element_strain(model, f))
        .collect();
    let mut out = Vec::new();
    for ((source, weight, _), strain) in fields.iter().zip(strains) {
        if !(strain > 0.0 && strain.is_finite()) {
            continue; // a zero field (e.g. a vanishing derivative) trains nothing
        }
        for &level in &options.strain_levels {
            for sign in [1.0, -1.0] {
                out.push(Deformation {
                    source: *source,
                    weight: *weight,
                    strain_level: level,
                    amplitude: sign * level / strain,
                });
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spectral_radius_matches_a_diagonal_rotation() {
        let rot = nalgebra::Rotation3::from_euler_angles(0.3, -1.1, 2.0);
        let d = Matrix3::from_diagonal(&nalgebra::Vector3::new(0.2, -0.7, 0.5));
        let a = rot * d * rot.transpose();
        assert!((spectral_radius_sym(&a) - 0.7).abs() < 1e-12);
        assert!((spectral_radius_sym(&(Matrix3::identity() * -0.3)) - 0.3).abs() < 1e-15);
    }

    #[test]
    fn clusters_share_weights_and_cutoff_treats_them_alike() {
        let ev = [1.0, 1.0000001, 4.0, 9.0, 9.0000002];
        let rep = eigenvalue_clusters(&ev);
        assert_eq!(rep[0], rep[1]);
        assert_eq!(rep[3], rep[4]);
        assert_ne!(rep[2], rep[3]);
        // cutoff between λ1²/(λ4 λ4) = 1/81 and λ1²/(λ3 λ4) = 1/36
        let pairs = derivative_pairs(&ev, 0.02);
        assert!(pairs.contains(&(2, 3)) == pairs.contains(&(2, 4)));
        assert!(!pairs.contains(&(3, 4)) && !pairs.contains(&(3, 3)) && !pairs.contains(&(4, 4)));
        assert_eq!(derivative_pairs(&ev, 0.0).len(), 15);
    }
}
