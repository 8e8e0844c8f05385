//! One fine factorisation for the clamped body's K0 (modes, modal
//! derivatives) and the free body's harmonic fields.
//!
//! The harmonic fields solve the free body (every DOF), the modes the
//! clamped one (the fixed DOFs C removed): two matrices, formerly two
//! factorisations as expensive as each other (at 352k fine tets 46 s for
//! K0 and 61 s for the free body, measured; at 1M 160 s and 170 s). The
//! free body's `A = K + τ M_CC` (τ times the mass of C alone, on the C × C
//! block) ordered with K0's own elimination order first and C last has
//! K0's factor as the leading block of its factor (`crate::fem`'s
//! `leading` module), so one factorisation gives both: K0's solves with
//! the leading block, and `A⁻¹` as the preconditioner of the harmonic
//! fields' projected CG (as `K + |σ|M` was). A is positive definite
//! because every rigid motion moves C (C holds the clamp, which removed
//! every rigid motion: K0 is definite).

//!
//! Memory: the factor is most of the modes stage's peak (at 1M fine tets
//! 7.0 GiB of 11.3 before this module kept it lean), so nothing of the
//! free body is alive while it is computed but its stiffness and the
//! regularised matrix's permuted lower triangle (half a matrix): no copy
//! of the model, its pattern and mass are dropped once the rigid motions'
//! `M r` are kept ([`FreeBody::with_rigid_products`]), `τ M_CC` is added
//! to the stiffness only while that triangle is made, and the stiffness
//! itself is kept as K0's reference and its clamped rows and columns
//! ([`FreeStiffness::bordered`]) before the factor is allocated.

use std::time::Instant;

use super::analysis::{FineSystem, ModalError, eigenvalue_scale};
use super::free_body::{FreeBody, FreeStiffness, regularise, restore};
use super::rigid::expected_rigid_modes;
use crate::fem::{CholeskyError, CholeskySymbolic, DofMap, NarrowSparse, SparseCholesky, memory_note};

/// From this many free DOFs of the clamped body on, the fine stage shares
/// the factorisation (below it keeps two, the harmonic one beside the
/// modal analysis: bar-swing's 8262 unknowns, its result unchanged).
pub const SHARED_FACTOR_MIN_DOFS: usize = 20_000;

/// The factorisation and what was built for it.
pub struct SharedFactor<'a> {
    /// The free body, as its harmonic fields need it (its K as the
    /// clamped body's K0 and the clamped rows and columns).
    pub free: FreeBody<'a>,
    /// The factor of the free body's `K + τ M_CC`.
    pub factor: SparseCholesky,
    /// K0's factor: a view of `factor`'s leading block (the values shared;
    /// [`SparseCholesky::compacted`] once `factor` is dropped).
    pub k0: SparseCholesky,
    /// The clamped body (borrowed from the call's `&mut`).
    pub system: &'a FineSystem,
    /// Seconds of the free body's assembly and analysis, and of the numeric factorisation.
    pub setup_s: f64,
    pub numeric_s: f64,
}

/// The shared factorisation of `system` (the clamped body), whose K0 the
/// caller holds with `u32` indices (`k0`, [`crate::fem::narrow`]: 88 MiB
/// fewer beside the factor at 1M fine tets; `system.stiffness` is not
/// read). `Ok(None)` where it does not apply (K0 singular, a simplicial
/// factor, or `A` not definite after all): the caller then factors K0
/// alone. Leaves the model's shape gradients and the pattern released
/// ([`crate::fem::FemModel::restore_shape`], `SparsePattern::restore`).
pub fn shared_factor<'a>(
    system: &'a mut FineSystem,
    k0: &'a NarrowSparse,
    cancelled: &dyn Fn() -> bool,
) -> Result<Option<SharedFactor<'a>>, ModalError> {
    let model = &system.model;
    if expected_rigid_modes(&model.mesh, &system.dofs) > 0 || !system.symbolic.profile().supernodal {
        return Ok(None);
    }
    let t = Instant::now();
    let poll = || {
        if cancelled() {
            Err(ModalError::Cancelled)
        } else {
            Ok(())
        }
    };
    memory_note("shared factorisation: start");
    let dofs = DofMap::for_mesh(&model.mesh, &[]);
    // K0's unknown i is the free body's map[i]
    let Some(map) = (0..system.dofs.num_free())
        .map(|i| dofs.free_index(system.dofs.full_index(i)))
        .collect::<Option<Vec<usize>>>()
    else {
        return Ok(None);
    };
    let pattern = model.pattern(&dofs);
    poll()?;
    let mut stiffness = model.tangent_stiffness(&pattern, &vec![0.0; model.num_dofs()]);
    let mass = model.mass_matrix(&pattern);
    drop(pattern);
    // nothing is assembled until the Lanczos run is done: the clamped
    // body's shape gradients and colouring go before the factor is
    // allocated (the caller restores them, bit for bit)
    system.model.release_shape();
    system.pattern.release();
    let system: &'a FineSystem = system;
    let model = &system.model;
    poll()?;
    let order: Vec<usize> = system.symbolic.elimination_order().iter().map(|&i| map[i]).collect();
    let fail = |e: CholeskyError| ModalError::Factorization {
        stage: "shared factorisation",
        shift: 0.0,
        reason: e.to_string(),
    };
    let symbolic =
        CholeskySymbolic::analyse_bordered(&stiffness, &order, &system.symbolic.profile().ordering).map_err(fail)?;
    symbolic.keep_faer_solves();
    memory_note(&format!(
        "shared factorisation: free body assembled and analysed (index arrays of K0's analysis {:.0} MiB, of the bordered one {:.0} MiB)",
        system.symbolic.index_mib(),
        symbolic.index_mib()
    ));
    let lower = {
        let scale = eigenvalue_scale(&stiffness, &mass);
        // C: the clamped unknowns, those not in `map`
        let mut clamped = vec![true; stiffness.nrows()];
        map.iter().for_each(|&i| clamped[i] = false);
        let saved = regularise(&mut stiffness, &mass, &clamped, scale);
        let lower = symbolic.permuted_lower(&stiffness);
        restore(&mut stiffness, saved);
        lower
    };
    let Some(lower) = lower else {
        return Ok(None);
    };
    // K goes before the factor is allocated: K0 and K's clamped rows and
    // columns multiply as it did
    let stiffness = FreeStiffness::bordered(stiffness, k0, &map);
    memory_note(match &stiffness {
        FreeStiffness::Bordered(_) => "shared factorisation: the free body's K kept as K0 and its border",
        FreeStiffness::Whole(_) => "shared factorisation: the free body's K kept whole",
    });
    let free = FreeBody::with_rigid_products(&model.mesh, dofs, stiffness, &mass);
    drop(mass);
    crate::fem::release_free_memory();
    let setup_s = t.elapsed().as_secs_f64();
    memory_note("shared factorisation: before the numeric factorisation");
    let t = Instant::now();
    let factor = match SparseCholesky::factor_lower_cancellable(&symbolic, lower, cancelled) {
        Ok(Some(f)) => f,
        Ok(None) => return Err(ModalError::Cancelled),
        Err(CholeskyError::NotPositiveDefinite { .. }) => return Ok(None),
        Err(e) => return Err(fail(e)),
    };
    let numeric_s = t.elapsed().as_secs_f64();
    memory_note("shared factorisation: done");
    let Ok(k0) = factor.leading(map) else {
        return Ok(None);
    };
    Ok(Some(SharedFactor {
        free,
        factor,
        k0,
        system,
        setup_s,
        numeric_s,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::fem::FemModel;
    use crate::material::{IsotropicMaterial, StvkLaw};
    use crate::mesh::{BoundingBox, grid};
    use crate::modal::{ModalOptions, modal_basis, modal_basis_with_k0};
    use nalgebra::Vector3;

    /// A bar clamped at z = 0, two materials (so the fields are not trivial).
    fn clamped_bar() -> FineSystem {
        let bbox = BoundingBox {
            min: Vector3::zeros(),
            max: Vector3::new(0.05, 0.05, 0.2),
        };
        let mesh = grid(&bbox, [5, 5, 20]);
        let law = |e: f64| {
            StvkLaw::Isotropic(
                IsotropicMaterial {
                    youngs_modulus: e,
                    poisson_ratio: 0.3,
                    density: 1000.0,
                }
                .lame(),
            )
        };
        let laws = (0..mesh.num_tets())
            .map(|q| law(if q % 7 < 3 { 1e6 } else { 2e7 }))
            .collect();
        let densities = vec![1000.0; mesh.num_tets()];
        let model = FemModel::new(mesh, laws, densities).expect("model");
        let clamped: Vec<usize> = (0..model.mesh.num_vertices())
            .filter(|&v| model.mesh.vertices[v].z.abs() < 1e-12)
            .collect();
        FineSystem::new(model, &clamped).expect("system")
    }

    fn max_relative(a: &[f64], b: &[f64]) -> f64 {
        let scale = a.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        a.iter().zip(b).fold(0.0f64, |m, (x, y)| m.max((x - y).abs())) / scale
    }

    /// The shared factorisation gives the modes of K0's own factorisation
    /// (with its leading block compacted) and the harmonic fields of the
    /// free body's own.
    #[test]
    fn shared_factor_gives_the_modes_and_harmonic_fields_of_two_factorisations() {
        let mut system = clamped_bar();
        let options = ModalOptions {
            modes: 8,
            ..ModalOptions::default()
        };
        let (own, _) = modal_basis(&system, &options).expect("modes");
        let k0 = crate::fem::narrow(&mut system.stiffness).expect("fits u32");
        let shared = shared_factor(&mut system, &k0, &|| false)
            .expect("no error")
            .expect("applies to a clamped bar");
        let clamped = shared.system;
        assert!(shared.free.dofs.num_free() > clamped.dofs.num_free());
        let fields =
            crate::fit::harmonic_displacements_with(&clamped.model.mesh, &shared.free, &shared.factor, &|| false);
        // the modes with K0's factor compacted out of the bordered one, as the fine stage does
        let stored = shared.factor.stored_values();
        drop(shared.factor);
        let factor = shared.k0.compacted();
        assert!(factor.stored_values() < stored, "compacted");
        let (got, _) =
            modal_basis_with_k0(k0.as_ref(), clamped, &options, (0.0, factor), (1, 0.0), &|| false).expect("modes");
        for (a, b) in own.eigenvalues.iter().zip(&got.eigenvalues) {
            assert!((a - b).abs() <= 1e-10 * a, "{a} vs {b}");
        }
        for (a, b) in own.modes.iter().zip(&got.modes) {
            let flip: Vec<f64> = b.iter().map(|x| -x).collect();
            assert!(max_relative(a, b).min(max_relative(a, &flip)) <= 1e-7, "mode differs");
        }
        system.model.restore_shape();
        let fields = fields.expect("harmonic fields");
        let reference = crate::fit::harmonic_displacements(&system.model, &|| false).expect("harmonic fields");
        for (a, b) in reference.iter().zip(&fields) {
            assert!(
                max_relative(a, b) <= 1e-8,
                "harmonic field differs by {}",
                max_relative(a, b)
            );
        }
    }

    /// The free body's K kept as K0 and its clamped rows and columns
    /// multiplies as K itself, to the last bit.
    #[test]
    fn the_bordered_stiffness_multiplies_as_the_free_bodys_k() {
        use super::super::free_body::Stiffness;
        let system = clamped_bar();
        let model = &system.model;
        let dofs = DofMap::for_mesh(&model.mesh, &[]);
        let map: Vec<usize> = (0..system.dofs.num_free())
            .map(|i| dofs.free_index(system.dofs.full_index(i)).expect("free"))
            .collect();
        let k = model.tangent_stiffness(&model.pattern(&dofs), &vec![0.0; model.num_dofs()]);
        let n = k.nrows();
        let x: Vec<f64> = (0..n).map(|i| ((i * 7919) % 1000) as f64 / 500.0 - 1.0).collect();
        let mut want = vec![0.0; n];
        crate::fem::sym_matvec(&k, &x, &mut want);
        let k0 = crate::fem::narrow(&mut system.stiffness.clone()).expect("fits u32");
        let bordered = FreeStiffness::bordered(k, &k0, &map);
        assert!(matches!(bordered, FreeStiffness::Bordered(_)));
        let mut got = vec![1.0; n];
        bordered.apply(&x, &mut got);
        assert_eq!(want, got);
    }

    /// A free body (K0 singular) does not share: the caller factors K0 − σM.
    #[test]
    fn a_free_body_is_refused() {
        let system = clamped_bar();
        let mut free = FineSystem::new(system.model.clone(), &[]).expect("system");
        let k0 = crate::fem::narrow(&mut free.stiffness.clone()).expect("fits u32");
        assert!(shared_factor(&mut free, &k0, &|| false).expect("no error").is_none());
    }
}
