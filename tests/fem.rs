//! Finite-difference, symmetry, invariance and patch tests of the StVK
//! finite elements (isotropic and anisotropic).

mod common;

use common::*;
use homogenizer::fd::{directional_derivative, directional_derivative_scalar, relative_error};
use homogenizer::fem::{DofMap, FemModel, sym_matvec};
use homogenizer::material::{IsotropicMaterial, StvkLaw};
use homogenizer::mesh::grid;
use nalgebra::{Matrix3, Rotation3, Vector3};

const TOL: f64 = 1e-6;

fn models(seed: u64) -> Vec<(&'static str, FemModel)> {
    let mut rng = Rng::new(seed);
    let iso = random_isotropic_model(jittered_grid([2, 1, 2], [1.0, 0.7, 1.3], 0.2, &mut rng), &mut rng);
    let aniso = random_anisotropic_model(jittered_grid([1, 2, 1], [0.5, 1.0, 0.8], 0.2, &mut rng), &mut rng);
    vec![("isotropic", iso), ("anisotropic", aniso)]
}

/// Displacements from small to large (strains up to ~100 %).
const AMPLITUDES: [f64; 3] = [1e-3, 0.1, 0.6];

#[test]
fn forces_are_the_gradient_of_the_energy() {
    for seed in 0..3 {
        for (kind, model) in models(seed) {
            let mut rng = Rng::new(100 + seed);
            let pattern = model.pattern(&DofMap::all_free(model.mesh.num_vertices()));
            for amp in AMPLITUDES {
                let u = rng.vector(model.num_dofs(), amp);
                let f = model.internal_forces(&pattern, &u);
                // full gradient, one DOF at a time
                let fd: Vec<f64> = (0..model.num_dofs())
                    .map(|i| {
                        let mut e = vec![0.0; model.num_dofs()];
                        e[i] = 1.0;
                        directional_derivative_scalar(|x| model.energy(x), &u, &e, 0.05)
                    })
                    .collect();
                let err = relative_error(&f, &fd);
                assert!(err <= TOL, "{kind} seed {seed} amp {amp}: |f - dW/du| rel {err:e}");
            }
        }
    }
}

#[test]
fn tangent_is_the_derivative_of_the_forces() {
    for seed in 0..3 {
        for (kind, model) in models(seed) {
            let mut rng = Rng::new(200 + seed);
            let pattern = model.pattern(&DofMap::all_free(model.mesh.num_vertices()));
            for amp in AMPLITUDES {
                let u = rng.vector(model.num_dofs(), amp);
                let k = model.tangent_stiffness(&pattern, &u);
                for _ in 0..3 {
                    let d = rng.vector(model.num_dofs(), 1.0);
                    let mut kd = vec![0.0; d.len()];
                    sym_matvec(&k, &d, &mut kd);
                    let fd = directional_derivative(|x| model.internal_forces(&pattern, x), &u, &d, 0.05);
                    let err = relative_error(&kd, &fd);
                    assert!(err <= TOL, "{kind} seed {seed} amp {amp}: |K d - df[d]| rel {err:e}");
                }
            }
        }
    }
}

#[test]
fn second_derivative_is_the_derivative_of_the_tangent() {
    for seed in 0..3 {
        for (kind, model) in models(seed) {
            let mut rng = Rng::new(300 + seed);
            let pattern = model.pattern(&DofMap::all_free(model.mesh.num_vertices()));
            for amp in [0.0, 0.1, 0.6] {
                let u = rng.vector(model.num_dofs(), amp);
                let a = rng.vector(model.num_dofs(), 1.0);
                let b = rng.vector(model.num_dofs(), 1.0);
                let d2f = model.second_derivative_forces(&pattern, &u, &a, &b);
                let k_along_a_times_b = |x: &[f64]| {
                    let k = model.tangent_stiffness(&pattern, x);
                    let mut y = vec![0.0; b.len()];
                    sym_matvec(&k, &b, &mut y);
                    y
                };
                let fd = directional_derivative(k_along_a_times_b, &u, &a, 0.05);
                let err = relative_error(&d2f, &fd);
                assert!(err <= TOL, "{kind} seed {seed} amp {amp}: d2f rel {err:e}");
                // symmetric in its two directions
                let swapped = model.second_derivative_forces(&pattern, &u, &b, &a);
                assert!(relative_error(&d2f, &swapped) <= 1e-12);
            }
        }
    }
}

/// The at-rest pass over many pairs gives each pair's own
/// `second_derivative_forces` at u = 0 to the last bit (F = I exactly),
/// isotropic and anisotropic, with a field used by several pairs and a
/// pair of one field with itself.
#[test]
fn second_derivatives_at_rest_of_many_pairs_are_each_pairs_own() {
    for seed in 0..2 {
        for (kind, model) in models(seed) {
            let mut rng = Rng::new(900 + seed);
            let pattern = model.pattern(&DofMap::all_free(model.mesh.num_vertices()));
            let fields: Vec<Vec<f64>> = (0..4).map(|_| rng.vector(model.num_dofs(), 1.0)).collect();
            let pairs = [(0, 0), (0, 1), (1, 3), (2, 3), (3, 3), (0, 2)];
            let zero = vec![0.0; model.num_dofs()];
            let together = model
                .second_derivative_forces_at_rest(&pattern, &fields, &pairs, &|| false)
                .expect("not cancelled");
            assert_eq!(together.len(), pairs.len());
            for (&(j, k), got) in pairs.iter().zip(&together) {
                let want = model.second_derivative_forces(&pattern, &zero, &fields[j], &fields[k]);
                // +0.0 and -0.0 may differ where a sum of zeros is zero
                let same = want.iter().zip(got).all(|(a, b)| a == b);
                assert!(same, "{kind} seed {seed} pair ({j}, {k}): not the pair's own forces");
            }
        }
    }
}

#[test]
fn tangent_is_symmetric() {
    for (kind, model) in models(7) {
        let mut rng = Rng::new(7);
        let pattern = model.pattern(&DofMap::all_free(model.mesh.num_vertices()));
        let u = rng.vector(model.num_dofs(), 0.5);
        let k = model.tangent_stiffness(&pattern, &u).to_dense();
        let asym = (&k - k.transpose()).norm_max();
        assert!(asym <= 1e-10 * k.norm_max(), "{kind}: asymmetry {asym:e}");
    }
}

#[test]
fn rigid_motions_cost_no_energy_and_no_force() {
    for (kind, model) in models(11) {
        let pattern = model.pattern(&DofMap::all_free(model.mesh.num_vertices()));
        let n = model.mesh.num_vertices();
        // force scale: a 10 % stretch
        let stretch: Vec<f64> = model.mesh.vertices.iter().flat_map(|x| [0.1 * x.x, 0.0, 0.0]).collect();
        let f_scale = homogenizer::fd::norm(&model.internal_forces(&pattern, &stretch));
        let e_scale = model.energy(&stretch);
        let translation: Vec<f64> = (0..n).flat_map(|_| [0.3, -1.2, 2.5]).collect();
        let rotation = Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(Vector3::new(1.0, 2.0, -0.5)), 2.1);
        let rotated: Vec<f64> = model
            .mesh
            .vertices
            .iter()
            .flat_map(|x| {
                let d = rotation * x - x;
                [d.x, d.y, d.z]
            })
            .collect();
        for (motion, u) in [("translation", translation), ("rotation by 2.1 rad", rotated)] {
            let energy = model.energy(&u);
            let force = homogenizer::fd::norm(&model.internal_forces(&pattern, &u));
            assert!(energy.abs() <= 1e-12 * e_scale, "{kind} {motion}: energy {energy:e}");
            assert!(force <= 1e-10 * f_scale, "{kind} {motion}: force {force:e}");
        }
    }
}

/// Homogeneous isotropic patch under an affine deformation F: energy is
/// V_total Ψ(E(F)) in closed form and interior nodes feel no force.
#[test]
#[allow(non_snake_case)]
fn patch_tests_uniform_stretch_and_pure_shear() {
    let mut rng = Rng::new(5);
    let mesh = jittered_grid([3, 3, 3], [1.0, 1.0, 1.0], 0.25, &mut rng);
    let mat = IsotropicMaterial {
        youngs_modulus: 2e6,
        poisson_ratio: 0.3,
        density: 1000.0,
    };
    let lame = mat.lame();
    let n = mesh.num_tets();
    let volume = mesh.total_volume();
    let model = FemModel::new(mesh.clone(), vec![StvkLaw::Isotropic(lame); n], vec![1000.0; n]).unwrap();
    let pattern = model.pattern(&DofMap::all_free(mesh.num_vertices()));
    let (s, g) = (0.2, 0.35);
    let cases = [
        // uniform stretch along x: E = diag(s + s²/2, 0, 0)
        (
            "stretch",
            Matrix3::new(1.0 + s, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),
            {
                let e11 = s + 0.5 * s * s;
                lame.mu * e11 * e11 + 0.5 * lame.lambda * e11 * e11
            },
        ),
        // simple shear F = I + g e1⊗e2: E12 = g/2, E22 = g²/2
        ("shear", Matrix3::new(1.0, g, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0), {
            lame.mu * (g * g / 2.0 + g.powi(4) / 4.0) + 0.5 * lame.lambda * (g * g / 2.0).powi(2)
        }),
    ];
    for (name, F, psi) in cases {
        let u: Vec<f64> = mesh
            .vertices
            .iter()
            .flat_map(|x| {
                let d = F * x - x;
                [d.x, d.y, d.z]
            })
            .collect();
        let energy = model.energy(&u);
        assert!(
            (energy - volume * psi).abs() <= 1e-12 * volume * psi,
            "{name}: {energy} vs {}",
            volume * psi
        );
        let f = model.internal_forces(&pattern, &u);
        let fmax = f.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        // interior vertex (1, 1, 1) of the 4x4x4 vertex grid
        let interior = 1 + 4 * (1 + 4);
        let fi = Vector3::new(f[3 * interior], f[3 * interior + 1], f[3 * interior + 2]);
        assert!(fi.norm() <= 1e-10 * fmax, "{name}: interior force {fi:?}");
        // total force vanishes (equilibrium of internal forces)
        let total: Vector3<f64> = (0..mesh.num_vertices())
            .map(|v| Vector3::new(f[3 * v], f[3 * v + 1], f[3 * v + 2]))
            .sum();
        assert!(total.norm() <= 1e-10 * fmax);
    }
}

#[test]
fn anisotropic_model_with_the_isotropic_tensor_equals_the_isotropic_model() {
    let mut rng = Rng::new(9);
    let mesh = jittered_grid([2, 2, 1], [1.0, 1.0, 0.5], 0.2, &mut rng);
    let iso = random_isotropic_model(mesh.clone(), &mut rng);
    let aniso_laws = iso.laws().map(|l| StvkLaw::Anisotropic(l.tensor())).collect();
    let aniso = FemModel::new(mesh.clone(), aniso_laws, iso.densities.clone()).unwrap();
    let pattern = iso.pattern(&DofMap::all_free(mesh.num_vertices()));
    let u = rng.vector(iso.num_dofs(), 0.3);
    let (a, b) = (rng.vector(iso.num_dofs(), 1.0), rng.vector(iso.num_dofs(), 1.0));
    assert!((iso.energy(&u) - aniso.energy(&u)).abs() <= 1e-12 * iso.energy(&u));
    assert!(relative_error(&iso.internal_forces(&pattern, &u), &aniso.internal_forces(&pattern, &u)) <= 1e-12);
    let (ki, ka) = (
        iso.tangent_stiffness(&pattern, &u),
        aniso.tangent_stiffness(&pattern, &u),
    );
    assert!(relative_error(ki.val(), ka.val()) <= 1e-12);
    assert!(
        relative_error(
            &iso.second_derivative_forces(&pattern, &u, &a, &b),
            &aniso.second_derivative_forces(&pattern, &u, &a, &b)
        ) <= 1e-12
    );
}

#[test]
fn mass_matrix_is_vega_consistent_mass_and_integrates_total_mass() {
    let mut rng = Rng::new(13);
    let mesh = jittered_grid([2, 2, 2], [1.0, 2.0, 0.5], 0.2, &mut rng);
    let model = random_isotropic_model(mesh.clone(), &mut rng);
    let pattern = model.pattern(&DofMap::all_free(mesh.num_vertices()));
    let m = model.mass_matrix(&pattern).to_dense();
    // reference: Σ_e (ρV/20)(1 + δ_ab) I₃ built entry by entry
    let mut reference = faer::Mat::<f64>::zeros(mesh.num_dofs(), mesh.num_dofs());
    for (e, tet) in mesh.tets.iter().enumerate() {
        let scale = model.densities[e] * mesh.tet_volume(e) / 20.0;
        for (a, &va) in tet.iter().enumerate() {
            for (b, &vb) in tet.iter().enumerate() {
                for i in 0..3 {
                    reference[(3 * va + i, 3 * vb + i)] += if a == b { 2.0 * scale } else { scale };
                }
            }
        }
    }
    assert!((&m - &reference).norm_max() <= 1e-14 * reference.norm_max());
    // the pattern-free product is the same matrix
    let u: Vec<f64> = (0..mesh.num_dofs()).map(|_| rng.range(-1.0, 1.0)).collect();
    let mu = model.mass_times(&u);
    for (i, got) in mu.iter().enumerate() {
        let want: f64 = (0..mesh.num_dofs()).map(|j| reference[(i, j)] * u[j]).sum();
        assert!(
            (got - want).abs() <= 1e-13 * reference.norm_max(),
            "dof {i}: {got} vs {want}"
        );
    }
    // 1ᵀ M 1 along one axis = total mass
    let ones_x: Vec<f64> = (0..mesh.num_vertices()).flat_map(|_| [1.0, 0.0, 0.0]).collect();
    let total: f64 = (0..mesh.num_dofs())
        .map(|i| {
            (0..mesh.num_dofs())
                .map(|j| ones_x[i] * m[(i, j)] * ones_x[j])
                .sum::<f64>()
        })
        .sum();
    assert!((total - model.total_mass()).abs() <= 1e-12 * model.total_mass());
}

#[test]
fn reduced_matrices_are_the_free_block_of_the_full_ones() {
    let mut rng = Rng::new(17);
    let mesh = grid(&unit_box([1.0, 1.0, 1.0]), [2, 2, 2]);
    let model = random_isotropic_model(mesh.clone(), &mut rng);
    let fixed = [0usize, 1, 2, 5];
    let dofs = DofMap::with_fixed_vertices(mesh.num_vertices(), &fixed);
    let u = rng.vector(model.num_dofs(), 0.2);
    let full = model
        .tangent_stiffness(&model.pattern(&DofMap::all_free(mesh.num_vertices())), &u)
        .to_dense();
    let reduced = model.tangent_stiffness(&model.pattern(&dofs), &u).to_dense();
    assert_eq!(reduced.nrows(), dofs.num_free());
    for i in 0..dofs.num_free() {
        for j in 0..dofs.num_free() {
            assert_eq!(reduced[(i, j)], full[(dofs.full_index(i), dofs.full_index(j))]);
        }
    }
}

#[test]
fn parallel_assembly_is_bit_identical_to_serial() {
    let mut rng = Rng::new(19);
    let mesh = jittered_grid([4, 3, 5], [1.0, 1.0, 1.0], 0.2, &mut rng);
    let model = random_isotropic_model(mesh.clone(), &mut rng);
    let pattern = model.pattern(&DofMap::all_free(mesh.num_vertices()));
    let u = rng.vector(model.num_dofs(), 0.3);
    let run = |threads: usize| {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(|| {
                (
                    model.tangent_stiffness(&pattern, &u).val().to_vec(),
                    model.internal_forces(&pattern, &u),
                    model.energy(&u),
                )
            })
    };
    assert_eq!(run(1), run(2));
    assert_eq!(run(1), run(3));
}

/// Issue 14: N copies of one tet share all four vertices, so each needs a
/// colour of its own; the colouring searched every vertex's list colour by
/// colour (O(N³): 37 s at 20k copies). Each copy must still land in its
/// own colour, and the assembled matrix must be N times one element's.
#[test]
fn many_elements_on_one_vertex_are_coloured_and_assembled() {
    let vertices = vec![
        Vector3::new(0.0, 0.0, 0.0),
        Vector3::new(1.0, 0.0, 0.0),
        Vector3::new(0.0, 1.0, 0.0),
        Vector3::new(0.0, 0.0, 1.0),
    ];
    let law = StvkLaw::Isotropic(
        IsotropicMaterial {
            youngs_modulus: 1e6,
            poisson_ratio: 0.3,
            density: 1000.0,
        }
        .lame(),
    );
    let model = |n: usize| {
        let mesh = homogenizer::mesh::TetMesh::new(vertices.clone(), vec![[0, 1, 2, 3]; n]);
        FemModel::new(mesh, vec![law; n], vec![1000.0; n]).unwrap()
    };
    let n = 20_000;
    let (one, many) = (model(1), model(n));
    let dofs = DofMap::all_free(4);
    let u = vec![0.0; 12];
    let k1 = one.tangent_stiffness(&one.pattern(&dofs), &u);
    let kn = many.tangent_stiffness(&many.pattern(&dofs), &u);
    for (a, b) in k1.val().iter().zip(kn.val()) {
        assert!(
            (b - n as f64 * a).abs() <= 1e-9 * (n as f64 * a).abs().max(1.0),
            "{b} vs {n} x {a}"
        );
    }
}
