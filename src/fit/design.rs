//! The fit is linear in C: the coarse energy density ½ eᵀ C e of a strain e
//! is a dot product a(e) · c with the 21 unknowns c in Frobenius-isometric
//! coordinates (see `solve::vector_from_tensor`). The fit passes Mandel
//! strains and solves for the Mandel form of C; the algebra is the same.

use nalgebra::{SVector, Vector6};

use super::solve::UNKNOWN_ENTRIES;

/// a(e) with ½ eᵀ C e = a(e) · c: ½ e_k² for the six diagonal entries,
/// e_k e_l / √2 for the off-diagonal ones (c holds √2 C_kl).
pub fn energy_row(e: &Vector6<f64>) -> SVector<f64, 21> {
    let mut a = SVector::<f64, 21>::zeros();
    for k in 0..6 {
        a[k] = 0.5 * e[k] * e[k];
    }
    for (i, &(k, l)) in UNKNOWN_ENTRIES.iter().enumerate().skip(6) {
        a[i] = e[k] * e[l] * std::f64::consts::FRAC_1_SQRT_2;
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fit::solve::vector_from_tensor;
    use nalgebra::Matrix6;

    #[test]
    fn energy_row_dotted_with_c_is_the_energy_density() {
        let a = Matrix6::from_fn(|i, j| ((i * 7 + j * 3) % 5) as f64 - 1.5);
        let c = a * a.transpose() + Matrix6::identity();
        let e = Vector6::new(0.1, -0.2, 0.05, 0.3, -0.12, 0.07);
        let psi = 0.5 * e.dot(&(c * e));
        let via_row = energy_row(&e).dot(&vector_from_tensor(&c));
        assert!((psi - via_row).abs() < 1e-14 * psi.abs());
    }
}
