//! The least-norm unconstrained minimiser of the normalised problem (the
//! `none` constraint, and every mode's first candidate).

use super::Vec21;
use super::scaling::Scaled;

impl Scaled {
    /// Least-norm unconstrained minimiser (pseudo-inverse, relative cutoff 1e-12).
    pub(super) fn unconstrained(&self) -> Vec21 {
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
