//! The fine model's linear static response to unit gravity along each axis:
//! K0 u = M g. Loads every user brings (self-weight in any direction) that
//! the modes alone do not pin down (an axial stretch is a high mode of a
//! slender bar); the global correction matches the coarse model's
//! compliance and energy on them. One block solve with the factorisation of
//! the modal stage; none for free-floating bodies (gravity accelerates them).

use serde::{Deserialize, Serialize};

use super::analysis::{FineSystem, ModalBasis};
use crate::fem::{BlockSolve, sym_matvec};
use crate::linalg::dot;

/// The responses u_a to f_a = M g_a for unit gravity g_a along axis a.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GravityResponses {
    /// u_x, u_y, u_z: full DOF vectors (zeros at fixed DOFs).
    pub displacements: Vec<Vec<f64>>,
    /// G_ab = f_aᵀ u_b (symmetric, SPD): the compliance of the body to
    /// uniform gravity in any direction g is gᵀ G g. Its frame-independent
    /// content is what the correction matches.
    pub compliance: [[f64; 3]; 3],
}

/// The unit-gravity responses, or none when the system has rigid motions
/// (or its factorisation is shifted).
pub fn gravity_responses(system: &FineSystem, basis: &ModalBasis, factor: &dyn BlockSolve) -> Option<GravityResponses> {
    if !basis.rigid.is_empty() || basis.shift != 0.0 {
        return None;
    }
    let n = system.dofs.num_free();
    let loads: Vec<Vec<f64>> = (0..3)
        .map(|axis| {
            let mut g = vec![0.0; system.model.num_dofs()];
            g.iter_mut().skip(axis).step_by(3).for_each(|x| *x = 1.0);
            let mut f = vec![0.0; n];
            sym_matvec(&system.mass, &system.dofs.restrict(&g), &mut f);
            f
        })
        .collect();
    let mut block: Vec<f64> = loads.iter().flatten().copied().collect();
    factor.solve_block_in_place(&mut block, 3);
    let u: Vec<&[f64]> = block.chunks(n).collect();
    let compliance = std::array::from_fn(|a| std::array::from_fn(|b| dot(&loads[a], u[b])));
    let ok = (0..3).all(|a| compliance[a][a] > 0.0) && compliance.iter().flatten().all(|x: &f64| x.is_finite());
    ok.then(|| GravityResponses {
        displacements: u.iter().map(|x| system.dofs.extend(x)).collect(),
        compliance,
    })
}
