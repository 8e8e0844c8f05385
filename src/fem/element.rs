//! Per-element StVK kernels on a linear tet.
//!
//! With the displacement gradient H = Σ_a u_a ⊗ ∇N_a (constant on the tet),
//! F = I + H, E = ½(FᵀF − I), S = C : E, P = F S, the element energy is
//! W_e = V Ψ(E) and the internal force of node a is f_a = V P ∇N_a.

#![allow(non_snake_case)]

use nalgebra::{Matrix3, SMatrix, Vector3};

use crate::material::{StvkLaw, strain_to_voigt, stress_to_voigt};
use crate::mesh::ShapeGradients;

/// Element stiffness, DOF order (node a, axis i) -> 3a + i.
pub type Matrix12 = SMatrix<f64, 12, 12>;

/// The four nodal vectors of a tet picked out of a full DOF vector.
pub fn gather(u: &[f64], tet: &[usize; 4]) -> [Vector3<f64>; 4] {
    tet.map(|v| Vector3::new(u[3 * v], u[3 * v + 1], u[3 * v + 2]))
}

/// H = Σ_a u_a ⊗ ∇N_a.
pub fn displacement_gradient(sg: &ShapeGradients, u: &[Vector3<f64>; 4]) -> Matrix3<f64> {
    let mut h = Matrix3::zeros();
    for a in 0..4 {
        h += u[a] * sg.grad[a].transpose();
    }
    h
}

/// Green strain E = ½(FᵀF − I) of F.
pub fn green_strain(F: &Matrix3<f64>) -> Matrix3<f64> {
    (F.transpose() * F - Matrix3::identity()) * 0.5
}

/// W_e = V Ψ(E).
pub fn energy(sg: &ShapeGradients, law: &StvkLaw, u: &[Vector3<f64>; 4]) -> f64 {
    let F = Matrix3::identity() + displacement_gradient(sg, u);
    sg.volume * law.energy_density(&green_strain(&F))
}

/// f_a = V F S ∇N_a.
pub fn forces(sg: &ShapeGradients, law: &StvkLaw, u: &[Vector3<f64>; 4]) -> [Vector3<f64>; 4] {
    let F = Matrix3::identity() + displacement_gradient(sg, u);
    let VP = F * law.stress(&green_strain(&F)) * sg.volume;
    sg.grad.map(|g| VP * g)
}

/// Tangent stiffness ∂f/∂u (12x12, symmetric).
///
/// Geometric part: K_ab += V (∇N_a · S ∇N_b) I. Material part, isotropic,
/// with g_a = F ∇N_a: K_ab += V [λ g_a g_bᵀ + μ g_b g_aᵀ + μ (∇N_a·∇N_b) F Fᵀ];
/// anisotropic: V Bᵀ C B with B = ∂e/∂u (engineering Voigt strain).
pub fn stiffness(sg: &ShapeGradients, law: &StvkLaw, u: &[Vector3<f64>; 4]) -> Matrix12 {
    let F = Matrix3::identity() + displacement_gradient(sg, u);
    let S = law.stress(&green_strain(&F));
    let V = sg.volume;
    let mut K = Matrix12::zeros();
    match law {
        StvkLaw::Isotropic(lame) => {
            let g = sg.grad.map(|n| F * n);
            let FFt = F * F.transpose();
            for a in 0..4 {
                for b in a..4 {
                    let na_nb = sg.grad[a].dot(&sg.grad[b]);
                    let geo = sg.grad[a].dot(&(S * sg.grad[b]));
                    let block = (g[a] * g[b].transpose()) * lame.lambda
                        + (g[b] * g[a].transpose()) * lame.mu
                        + FFt * (lame.mu * na_nb)
                        + Matrix3::identity() * geo;
                    let block = block * V;
                    K.fixed_view_mut::<3, 3>(3 * a, 3 * b).copy_from(&block);
                    if a != b {
                        K.fixed_view_mut::<3, 3>(3 * b, 3 * a).copy_from(&block.transpose());
                    }
                }
            }
        }
        StvkLaw::Anisotropic(C) => {
            let B = strain_displacement(sg, &F);
            K = B.transpose() * (C.0 * B) * V;
            for a in 0..4 {
                for b in 0..4 {
                    let geo = V * sg.grad[a].dot(&(S * sg.grad[b]));
                    for i in 0..3 {
                        K[(3 * a + i, 3 * b + i)] += geo;
                    }
                }
            }
        }
    }
    K
}

/// B = ∂e/∂u at F (6x12): the engineering Voigt Green strain's derivative
/// with respect to the nodal displacements. Column (a, i) is the Voigt form of
/// sym(Fᵀ (e_i ⊗ ∇N_a)) with doubled shear.
pub fn strain_displacement(sg: &ShapeGradients, F: &Matrix3<f64>) -> SMatrix<f64, 6, 12> {
    let mut B = SMatrix::<f64, 6, 12>::zeros();
    for a in 0..4 {
        let g = sg.grad[a];
        for i in 0..3 {
            let h = F.row(i).transpose(); // Fᵀ e_i
            let col = 3 * a + i;
            B[(0, col)] = h[0] * g[0];
            B[(1, col)] = h[1] * g[1];
            B[(2, col)] = h[2] * g[2];
            B[(3, col)] = h[1] * g[2] + h[2] * g[1];
            B[(4, col)] = h[0] * g[2] + h[2] * g[0];
            B[(5, col)] = h[0] * g[1] + h[1] * g[0];
        }
    }
    B
}

/// Second directional derivative of the nodal forces, d²f[a, b], at u.
///
/// With A = ∇a, B = ∇b and S'[X] = C : sym(FᵀX):
/// d²P[A, B] = A S'[B] + B S'[A] + F (C : sym(AᵀB)), nodal forces V d²P ∇N.
/// At rest (F = I, S = 0) this is the modal-derivative right-hand side of
/// DESIGN.md. f is cubic in u, so the formula is exact at any u.
pub fn second_derivative_forces(
    sg: &ShapeGradients,
    law: &StvkLaw,
    u: &[Vector3<f64>; 4],
    a: &[Vector3<f64>; 4],
    b: &[Vector3<f64>; 4],
) -> [Vector3<f64>; 4] {
    let F = Matrix3::identity() + displacement_gradient(sg, u);
    let A = displacement_gradient(sg, a);
    let B = displacement_gradient(sg, b);
    let sym = |X: Matrix3<f64>| (X + X.transpose()) * 0.5;
    let dS_A = law.stress(&sym(F.transpose() * A));
    let dS_B = law.stress(&sym(F.transpose() * B));
    let d2S = law.stress(&sym(A.transpose() * B));
    let d2P = (A * dS_B + B * dS_A + F * d2S) * sg.volume;
    sg.grad.map(|g| d2P * g)
}

/// [`second_derivative_forces`] at u = 0, from the two fields'
/// displacement gradients `a`, `b` and their stresses `sa = S(sym a)`,
/// `sb = S(sym b)` (computed once per element and field when many pairs
/// share the fields): F = I exactly, so the terms are the same to the last
/// bit (I·X adds exact zeros to X's entries).
pub fn second_derivative_forces_at_rest(
    sg: &ShapeGradients,
    law: &StvkLaw,
    (a, sa): (&Matrix3<f64>, &Matrix3<f64>),
    (b, sb): (&Matrix3<f64>, &Matrix3<f64>),
) -> [Vector3<f64>; 4] {
    let sym = |X: Matrix3<f64>| (X + X.transpose()) * 0.5;
    let d2S = law.stress(&sym(a.transpose() * b));
    let d2P = (a * sb + b * sa + d2S) * sg.volume;
    sg.grad.map(|g| d2P * g)
}

/// The displacement gradient of `a` on a tet and its stress `S(sym ∇a)`:
/// the per-field half of [`second_derivative_forces_at_rest`].
pub fn gradient_and_stress(sg: &ShapeGradients, law: &StvkLaw, a: &[Vector3<f64>; 4]) -> (Matrix3<f64>, Matrix3<f64>) {
    let A = displacement_gradient(sg, a);
    let sa = law.stress(&((A + A.transpose()) * 0.5));
    (A, sa)
}

/// The engineering Voigt Green strain of a tet under u (used by fits).
pub fn voigt_green_strain(sg: &ShapeGradients, u: &[Vector3<f64>; 4]) -> nalgebra::Vector6<f64> {
    let F = Matrix3::identity() + displacement_gradient(sg, u);
    strain_to_voigt(&green_strain(&F))
}

/// Forces via Bᵀ s (the anisotropic path), kept to cross-check `forces`.
pub fn forces_voigt(sg: &ShapeGradients, law: &StvkLaw, u: &[Vector3<f64>; 4]) -> SMatrix<f64, 12, 1> {
    let F = Matrix3::identity() + displacement_gradient(sg, u);
    let s = stress_to_voigt(&law.stress(&green_strain(&F)));
    strain_displacement(sg, &F).transpose() * s * sg.volume
}
