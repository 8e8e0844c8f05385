//! The Frobenius-isometric coordinates of a symmetric 6x6 tensor (see the
//! parent module).

use nalgebra::{Matrix6, SymmetricEigen};

use super::Vec21;

pub(super) const SQRT2: f64 = std::f64::consts::SQRT_2;

/// Index map of the parameterisation: entry `a` of `c` is `C[UNKNOWN_ENTRIES[a]]` (times sqrt(2) off the diagonal).
#[rustfmt::skip]
pub const UNKNOWN_ENTRIES: [(usize, usize); 21] = [
    (0, 0), (1, 1), (2, 2), (3, 3), (4, 4), (5, 5), (0, 1), (0, 2), (0, 3), (0, 4), (0, 5),
    (1, 2), (1, 3), (1, 4), (1, 5), (2, 3), (2, 4), (2, 5), (3, 4), (3, 5), (4, 5),
];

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

pub(super) fn min_eig6(m: &Matrix6<f64>) -> f64 {
    SymmetricEigen::new(*m).eigenvalues.min()
}
