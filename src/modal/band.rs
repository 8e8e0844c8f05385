//! A frequency band instead of a mode count (`method.max_frequency_hz`):
//! every elastic mode up to the band's top, found in blocks because the
//! count is known only once a computed mode lies above the band.

use super::analysis::{FineSystem, ModalBasis, ModalError, ModalOptions, modal_basis_cancellable};
use crate::fem::SparseCholesky;

/// The most modes a band may hold (the job validation's bound): beyond it
/// the derivatives (quadratic in the count) and the correction cost more
/// than a user asking for a band expects; give a count instead.
pub const MAX_BAND_MODES: usize = 64;

/// The first block: the default count, so a band as wide as the default
/// basis costs one modal analysis.
const FIRST_BLOCK: usize = super::analysis::DEFAULT_MODES;

/// ω² of a frequency in Hz.
pub fn eigenvalue_of_hz(hz: f64) -> f64 {
    (2.0 * std::f64::consts::PI * hz).powi(2)
}

/// Every elastic mode with frequency <= `max_hz`, at most `MAX_BAND_MODES`.
/// Each block asks for twice the modes of the last (bounded by the free
/// DOFs) until the highest lies above the band, then keeps those inside.
pub fn modal_basis_in_band(
    system: &FineSystem,
    max_hz: f64,
    tol: f64,
    cancelled: &dyn Fn() -> bool,
) -> Result<(ModalBasis, SparseCholesky), ModalError> {
    let top = eigenvalue_of_hz(max_hz);
    let available = system
        .dofs
        .num_free()
        .saturating_sub(super::expected_rigid_modes(&system.model.mesh, &system.dofs));
    let mut count = FIRST_BLOCK.min(available).max(1);
    loop {
        let (mut basis, factor) = modal_basis_cancellable(system, &ModalOptions { modes: count, tol }, cancelled)?;
        let mut inside = basis.eigenvalues.iter().take_while(|&&l| l <= top).count();
        // a degenerate eigenspace is kept whole (the result must not depend
        // on the basis a solver picks in it), even where it pokes above
        while inside > 0
            && inside < basis.eigenvalues.len()
            && basis.eigenvalues[inside] - basis.eigenvalues[inside - 1]
                <= super::DEGENERATE_RELATIVE * basis.eigenvalues[inside]
        {
            inside += 1;
        }
        if inside == 0 {
            return Err(ModalError::EmptyBand {
                max_hz,
                lowest_hz: basis.frequencies_hz()[0],
            });
        }
        let complete = inside < basis.eigenvalues.len() || count >= available;
        if complete || count > MAX_BAND_MODES {
            if inside > MAX_BAND_MODES {
                return Err(ModalError::BandTooWide {
                    max_hz,
                    limit: MAX_BAND_MODES,
                    limit_hz: basis.frequencies_hz()[MAX_BAND_MODES - 1],
                });
            }
            basis.eigenvalues.truncate(inside);
            basis.modes.truncate(inside);
            basis.residuals.truncate(inside);
            return Ok((basis, factor));
        }
        // one past the bound, so a band of exactly MAX_BAND_MODES is complete
        count = (2 * count).min(MAX_BAND_MODES + 1).min(available);
    }
}
