//! The fine model's linear static response to a scene's load case
//! (gravity, and held vertices at a prescribed displacement): the field a
//! scene actually excites, to train on and to pick modes by.

use super::analysis::{FineSystem, ModalBasis};
use crate::fem::{CholeskySymbolic, DofMap, SparseCholesky, sym_matvec};

/// A scene's load: uniform gravity and held vertices (not in the fixed
/// set) at prescribed displacements.
#[derive(Clone, Debug, Default)]
pub struct SceneLoad {
    pub gravity: [f64; 3],
    pub held_vertices: Vec<usize>,
    pub held_displacements: Vec<[f64; 3]>,
}

/// K0 u = M g on the free DOFs with u = ū at the held vertices: the
/// linearised equilibrium the scene starts from (or rests in). Without
/// held vertices it is one solve with the modal factorisation; with them
/// the held DOFs are eliminated (K_rr u_r = M_r g − K_rh ū), which needs
/// a factorisation of the reduced K0. `None` when the load leaves rigid
/// motions free (gravity on a free-floating body accelerates it) or moves
/// nothing. `basis` and `factor` are the modal stage's (the factor is K0
/// itself only when the basis has no rigid motion and no shift).
pub fn scene_response(
    system: &FineSystem,
    basis: &ModalBasis,
    factor: &SparseCholesky,
    load: &SceneLoad,
) -> Option<Vec<f64>> {
    let k0 = (basis.rigid.is_empty() && basis.shift == 0.0).then_some(factor);
    static_response(system, k0, load)
}

/// [`scene_response`] given the factorisation of K0 itself, if K0 is
/// regular (`None`: the system has rigid motions).
pub fn static_response(system: &FineSystem, k0: Option<&SparseCholesky>, load: &SceneLoad) -> Option<Vec<f64>> {
    let model = &system.model;
    let mut gravity = vec![0.0; model.num_dofs()];
    for (i, g) in gravity.iter_mut().enumerate() {
        *g = load.gravity[i % 3];
    }
    let n = system.dofs.num_free();
    let mut force = vec![0.0; n];
    sym_matvec(&system.mass, &system.dofs.restrict(&gravity), &mut force);
    let u = if load.held_vertices.is_empty() {
        k0?.solve_in_place(&mut force);
        system.dofs.extend(&force)
    } else {
        let mut prescribed = vec![0.0; model.num_dofs()];
        for (&v, d) in load.held_vertices.iter().zip(&load.held_displacements) {
            prescribed[3 * v..3 * v + 3].copy_from_slice(d);
        }
        // f − K ū on the system's DOFs (held ones included), then restricted
        let mut k_u = vec![0.0; n];
        sym_matvec(&system.stiffness, &system.dofs.restrict(&prescribed), &mut k_u);
        force.iter_mut().zip(&k_u).for_each(|(f, k)| *f -= k);
        let rhs_full = system.dofs.extend(&force);
        let mut constrained: Vec<usize> = (0..model.mesh.num_vertices())
            .filter(|&v| system.dofs.is_fixed_vertex(v))
            .chain(load.held_vertices.iter().copied())
            .collect();
        constrained.sort_unstable();
        constrained.dedup();
        let reduced = DofMap::for_mesh(&model.mesh, &constrained);
        if reduced.num_free() == 0 {
            return Some(prescribed).filter(|p| p.iter().any(|&x| x != 0.0));
        }
        let pattern = model.pattern(&reduced);
        let k = model.tangent_stiffness(&pattern, &vec![0.0; model.num_dofs()]);
        let symbolic = CholeskySymbolic::analyse(&k).ok()?;
        // singular: the held vertices leave a rigid motion free
        let reduced_factor = SparseCholesky::factor(&symbolic, &k).ok()?;
        let mut rhs = reduced.restrict(&rhs_full);
        reduced_factor.solve_in_place(&mut rhs);
        let mut u = reduced.extend(&rhs);
        u.iter_mut().zip(&prescribed).for_each(|(x, p)| *x += p);
        u
    };
    (u.iter().all(|x| x.is_finite()) && u.iter().any(|&x| x != 0.0)).then_some(u)
}

/// The share of each mode in `u`: (ψ_jᵀ M u)² / (uᵀ M u), modes
/// M-orthonormal, so the shares of a complete basis sum to 1.
pub fn participation(system: &FineSystem, modes: &[Vec<f64>], u: &[f64]) -> Vec<f64> {
    let ur = system.dofs.restrict(u);
    let mut mu = vec![0.0; ur.len()];
    sym_matvec(&system.mass, &ur, &mut mu);
    let norm2: f64 = crate::linalg::dot(&ur, &mu);
    modes
        .iter()
        .map(|m| {
            let c = crate::linalg::dot(&system.dofs.restrict(m), &mu);
            if norm2 > 0.0 { c * c / norm2 } else { 0.0 }
        })
        .collect()
}

/// Share under which a mode does not count as excited by the scene. At
/// 1e-3 bar-swing swapped its 10th mode (share 5e-7) for the 13th (1.1e-3):
/// traj_err the same to 3 digits, freq_err max 0.5 -> 1.5 % (the dropped
/// mode is no longer trained); a mode must carry 1 % of the response to
/// displace one of the lowest.
pub const PARTICIPATION_THRESHOLD: f64 = 1e-2;

/// `count` of the modes (indices, ascending), by their participation:
/// clusters of (nearly) equal eigenvalues are taken whole, so the choice
/// does not depend on the basis a solver picked inside one; first every
/// cluster with a share of at least `PARTICIPATION_THRESHOLD`, largest
/// share first, while they fit; then the lowest remaining clusters (the
/// low modes the scene does not excite still carry its free motion after
/// the release). At most one cluster's size above `count`.
pub fn select_by_participation(eigenvalues: &[f64], shares: &[f64], count: usize) -> Vec<usize> {
    let clusters = super::cluster_ranges(eigenvalues);
    let share = |c: &std::ops::Range<usize>| shares[c.clone()].iter().sum::<f64>();
    let mut by_share: Vec<usize> = (0..clusters.len())
        .filter(|&c| share(&clusters[c]) >= PARTICIPATION_THRESHOLD)
        .collect();
    by_share.sort_by(|&a, &b| share(&clusters[b]).total_cmp(&share(&clusters[a])).then(a.cmp(&b)));
    let mut taken = vec![false; clusters.len()];
    let mut chosen = 0;
    for c in by_share.into_iter().chain(0..clusters.len()) {
        if chosen >= count {
            break;
        }
        if !taken[c] {
            taken[c] = true;
            chosen += clusters[c].len();
        }
    }
    (0..clusters.len())
        .filter(|&c| taken[c])
        .flat_map(|c| clusters[c].clone())
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn participating_clusters_come_first_then_the_lowest() {
        // modes 0/1 a degenerate pair, mode 5 dominant, mode 3 tiny
        let ev = [1.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let shares = [0.0, 0.3, 0.0, 1e-5, 0.0, 0.6, 0.05];
        assert_eq!(select_by_participation(&ev, &shares, 4), vec![0, 1, 5, 6]);
        assert_eq!(select_by_participation(&ev, &shares, 5), vec![0, 1, 2, 5, 6]);
        // nothing participates: the lowest
        assert_eq!(select_by_participation(&ev, &[0.0; 7], 3), vec![0, 1, 2]);
    }
}
