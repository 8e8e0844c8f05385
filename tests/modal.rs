//! Modal analysis and modal derivatives against dense oracles, beam theory,
//! finite differences and invariances.

mod common;

use common::*;
use homogenizer::fd::{norm, relative_error};
use homogenizer::fem::{FemModel, sym_matvec};
use homogenizer::material::{IsotropicMaterial, StvkLaw};
use homogenizer::mesh::{BoundingBox, TetMesh, grid};
use homogenizer::modal::{FineSystem, ModalError, ModalOptions, modal_basis, modal_derivatives};
use nalgebra::{DMatrix, Rotation3, SymmetricEigen, Vector3};

fn homogeneous(mesh: TetMesh, mat: IsotropicMaterial) -> FemModel {
    let n = mesh.num_tets();
    FemModel::new(mesh, vec![StvkLaw::Isotropic(mat.lame()); n], vec![mat.density; n]).unwrap()
}

fn dense(a: &homogenizer::fem::SymmetricSparse) -> DMatrix<f64> {
    let d = a.to_dense();
    DMatrix::from_fn(d.nrows(), d.ncols(), |i, j| d[(i, j)])
}

/// Dense generalized eigenvalues of (K, M), ascending.
fn dense_eigenvalues(system: &FineSystem) -> Vec<f64> {
    let (k, m) = (dense(&system.stiffness), dense(&system.mass));
    let l = m.cholesky().unwrap().l();
    let linv = l.clone().try_inverse().unwrap();
    let a = &linv * k * linv.transpose();
    let mut ev: Vec<f64> = SymmetricEigen::new((&a + a.transpose()) * 0.5)
        .eigenvalues
        .iter()
        .copied()
        .collect();
    ev.sort_by(f64::total_cmp);
    ev
}

fn fixed_face_z0(mesh: &TetMesh) -> Vec<usize> {
    (0..mesh.num_vertices())
        .filter(|&v| mesh.vertices[v].z.abs() < 1e-12)
        .collect()
}

fn check_against_dense(system: &FineSystem, modes: usize, rigid: usize) {
    let (basis, _) = modal_basis(
        system,
        &ModalOptions {
            modes,
            ..Default::default()
        },
    )
    .unwrap();
    let reference = dense_eigenvalues(system);
    let top = reference.last().copied().unwrap();
    assert!(
        reference[..rigid].iter().all(|l| l.abs() < 1e-9 * top),
        "dense oracle rigid modes {:?}",
        &reference[..rigid]
    );
    assert_eq!(basis.rigid.len(), rigid, "rigid modes detected");
    for (i, &l) in basis.eigenvalues.iter().enumerate() {
        let r = reference[rigid + i];
        assert!((l - r).abs() <= 1e-8 * r, "mode {i}: {l} vs dense {r}");
    }
    let (k, m) = (&system.stiffness, &system.mass);
    let free: Vec<Vec<f64>> = basis.modes.iter().map(|v| system.dofs.restrict(v)).collect();
    let n = system.dofs.num_free();
    let (mut kv, mut mv) = (vec![0.0; n], vec![0.0; n]);
    for (i, v) in free.iter().enumerate() {
        sym_matvec(k, v, &mut kv);
        sym_matvec(m, v, &mut mv);
        let r: Vec<f64> = kv.iter().zip(&mv).map(|(a, b)| a - basis.eigenvalues[i] * b).collect();
        let res = norm(&r) / norm(&kv);
        assert!(res <= 1e-8, "mode {i}: residual {res:e}");
        for (j, w) in free.iter().enumerate() {
            let mij: f64 = w.iter().zip(&mv).map(|(a, b)| a * b).sum();
            let expected = if i == j { 1.0 } else { 0.0 };
            assert!((mij - expected).abs() <= 1e-10, "M-orthonormality ({i}, {j}): {mij}");
        }
    }
}

#[test]
fn clamped_small_mesh_matches_a_dense_generalized_solve() {
    let mut rng = Rng::new(1);
    let mesh = jittered_grid([2, 2, 3], [0.3, 0.4, 1.0], 0.15, &mut rng);
    let fixed = bottom_layer([2, 2, 3]);
    let model = random_isotropic_model(mesh, &mut rng);
    check_against_dense(&FineSystem::new(model, &fixed).unwrap(), 8, 0);
}

#[test]
fn free_floating_mesh_skips_six_rigid_modes() {
    let mut rng = Rng::new(2);
    let mesh = jittered_grid([2, 2, 2], [0.5, 0.7, 1.0], 0.15, &mut rng);
    let model = random_isotropic_model(mesh, &mut rng);
    check_against_dense(&FineSystem::new(model, &[]).unwrap(), 8, 6);
}

#[test]
fn single_fixed_vertex_and_fixed_edge_leave_three_and_one_rigid_modes() {
    let mut rng = Rng::new(3);
    let mesh = jittered_grid([2, 1, 2], [0.5, 0.5, 1.0], 0.1, &mut rng);
    let model = random_isotropic_model(mesh, &mut rng);
    check_against_dense(&FineSystem::new(model.clone(), &[0]).unwrap(), 5, 3);
    check_against_dense(&FineSystem::new(model, &[0, 1]).unwrap(), 5, 1);
}

#[test]
fn free_component_beside_a_clamped_one_is_handled() {
    // two separate cubes, only the first one clamped: the second floats
    let a = grid(&unit_box([1.0, 1.0, 1.0]), [1, 1, 1]);
    let mut vertices = a.vertices.clone();
    let mut tets = a.tets.clone();
    let off = vertices.len();
    vertices.extend(a.vertices.iter().map(|v| v + Vector3::new(3.0, 0.0, 0.0)));
    tets.extend(a.tets.iter().map(|t| t.map(|v| v + off)));
    let mesh = TetMesh::new(vertices, tets);
    let fixed = fixed_face_z0(&mesh)
        .into_iter()
        .filter(|&v| v < off)
        .collect::<Vec<_>>();
    let model = homogeneous(
        mesh,
        IsotropicMaterial {
            youngs_modulus: 1e5,
            poisson_ratio: 0.3,
            density: 1000.0,
        },
    );
    check_against_dense(&FineSystem::new(model, &fixed).unwrap(), 6, 6);
}

#[test]
fn too_many_modes_is_a_clear_error() {
    let mesh = grid(&unit_box([1.0, 1.0, 1.0]), [1, 1, 1]);
    let fixed = fixed_face_z0(&mesh);
    let model = homogeneous(
        mesh,
        IsotropicMaterial {
            youngs_modulus: 1e5,
            poisson_ratio: 0.3,
            density: 1000.0,
        },
    );
    let system = FineSystem::new(model, &fixed).unwrap();
    match modal_basis(
        &system,
        &ModalOptions {
            modes: 13,
            ..Default::default()
        },
    ) {
        Err(ModalError::TooManyModes {
            requested: 13,
            available,
        }) => assert!(available <= 12),
        Err(e) => panic!("wrong error {e}"),
        Ok(_) => panic!("12 free DOFs cannot give 13 modes"),
    }
}

#[test]
fn results_are_deterministic_with_a_fixed_sign_convention() {
    let mut rng = Rng::new(4);
    let mesh = jittered_grid([2, 2, 3], [0.3, 0.4, 1.0], 0.15, &mut rng);
    let fixed = bottom_layer([2, 2, 3]);
    let model = random_isotropic_model(mesh, &mut rng);
    let system = FineSystem::new(model, &fixed).unwrap();
    let (a, _) = modal_basis(
        &system,
        &ModalOptions {
            modes: 6,
            ..Default::default()
        },
    )
    .unwrap();
    let (b, _) = modal_basis(
        &system,
        &ModalOptions {
            modes: 6,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(a.eigenvalues, b.eigenvalues);
    assert_eq!(a.modes, b.modes);
    for m in &a.modes {
        let (imax, _) = m.iter().enumerate().fold((0, 0.0f64), |(bi, bv), (i, &v)| {
            if v.abs() > bv.abs() + 1e-12 * bv.abs() {
                (i, v)
            } else {
                (bi, bv)
            }
        });
        assert!(m[imax] > 0.0, "largest entry must be positive");
    }
}

/// Euler–Bernoulli first bending and Saint-Venant first torsion frequencies of
/// a clamped-free square bar, side a, length L.
fn beam_reference(mat: &IsotropicMaterial, a: f64, l: f64) -> (f64, f64) {
    let (e, rho) = (mat.youngs_modulus, mat.density);
    let g = e / (2.0 * (1.0 + mat.poisson_ratio));
    let (area, inertia) = (a * a, a.powi(4) / 12.0);
    let bending = 1.875104f64.powi(2) / (2.0 * std::f64::consts::PI * l * l) * (e * inertia / (rho * area)).sqrt();
    let (j_torsion, polar) = (0.1406 * a.powi(4), a.powi(4) / 6.0);
    let torsion = 1.0 / (4.0 * l) * (g * j_torsion / (rho * polar)).sqrt();
    (bending, torsion)
}

#[test]
fn slender_beam_frequencies_decrease_toward_beam_theory_under_refinement() {
    let (a, l) = (0.1, 1.0); // L/a = 10
    let mat = IsotropicMaterial {
        youngs_modulus: 1e6,
        poisson_ratio: 0.0,
        density: 1000.0,
    };
    let (fb_ref, ft_ref) = beam_reference(&mat, a, l);
    let mut last = (f64::INFINITY, f64::INFINITY);
    for n in [1usize, 2, 3] {
        let mesh = grid(
            &BoundingBox {
                min: Vector3::zeros(),
                max: Vector3::new(a, a, l),
            },
            [n, n, 10 * n],
        );
        let fixed = fixed_face_z0(&mesh);
        let model = homogeneous(mesh.clone(), mat);
        let system = FineSystem::new(model, &fixed).unwrap();
        let (basis, _) = modal_basis(
            &system,
            &ModalOptions {
                modes: 6,
                ..Default::default()
            },
        )
        .unwrap();
        let f = basis.frequencies_hz();
        // bending: the lowest mode; torsion: the mode closest to a rigid twist field
        let twist: Vec<f64> = mesh
            .vertices
            .iter()
            .flat_map(|x| [-(x.y - a / 2.0) * x.z, (x.x - a / 2.0) * x.z, 0.0])
            .collect();
        let mut m_twist = vec![0.0; system.dofs.num_free()];
        sym_matvec(&system.mass, &system.dofs.restrict(&twist), &mut m_twist);
        let torsion_index = (0..f.len())
            .max_by(|&i, &j| {
                let c = |k: usize| {
                    system
                        .dofs
                        .restrict(&basis.modes[k])
                        .iter()
                        .zip(&m_twist)
                        .map(|(p, q)| p * q)
                        .sum::<f64>()
                        .abs()
                };
                c(i).total_cmp(&c(j))
            })
            .unwrap();
        let (fb, ft) = (f[0], f[torsion_index]);
        eprintln!("n = {n}: bending {fb:.4} Hz (EB {fb_ref:.4}), torsion {ft:.4} Hz (SV {ft_ref:.4})");
        assert!(fb < last.0 && ft < last.1, "frequencies must decrease under refinement");
        // stiff linear tets converge from above; Timoshenko shear lowers the
        // exact bending frequency ~1 % below Euler–Bernoulli at L/a = 10
        assert!(fb > 0.97 * fb_ref && ft > 0.97 * ft_ref);
        last = (fb, ft);
    }
    assert!(last.0 < 1.35 * fb_ref, "finest bending {} vs {fb_ref}", last.0);
    assert!(last.1 < 1.35 * ft_ref, "finest torsion {} vs {ft_ref}", last.1);
}

#[test]
fn modal_derivatives_solve_their_systems_and_match_finite_differences() {
    let mut rng = Rng::new(5);
    let mesh = jittered_grid([2, 2, 4], [0.3, 0.35, 1.0], 0.15, &mut rng);
    let fixed = bottom_layer([2, 2, 4]);
    let model = random_isotropic_model(mesh, &mut rng);
    let system = FineSystem::new(model, &fixed).unwrap();
    let (basis, factor) = modal_basis(
        &system,
        &ModalOptions {
            modes: 4,
            ..Default::default()
        },
    )
    .unwrap();
    let pairs = [(0, 0), (0, 2), (2, 0), (1, 3)];
    let derivs = modal_derivatives(&system, &basis, &factor, &pairs).unwrap();
    for d in &derivs {
        assert!(d.residual <= 1e-10, "{:?}: residual {:e}", d.pair, d.residual);
    }
    assert!(
        relative_error(&derivs[1].vector, &derivs[2].vector) <= 1e-12,
        "Φ_jk = Φ_kj"
    );
    // K0 Φ_jk + (K(ε ψ_j) − K(−ε ψ_j)) ψ_k / (2ε) ≈ 0 (exact: K is quadratic in u)
    let eps = 1e-3;
    let n = system.dofs.num_free();
    for d in &derivs {
        let (j, k) = d.pair;
        let scaled = |s: f64| basis.modes[j].iter().map(|x| s * eps * x).collect::<Vec<_>>();
        let psi_k = system.dofs.restrict(&basis.modes[k]);
        let (mut kp, mut km, mut k0) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        sym_matvec(
            &system.model.tangent_stiffness(&system.pattern, &scaled(1.0)),
            &psi_k,
            &mut kp,
        );
        sym_matvec(
            &system.model.tangent_stiffness(&system.pattern, &scaled(-1.0)),
            &psi_k,
            &mut km,
        );
        sym_matvec(&system.stiffness, &system.dofs.restrict(&d.vector), &mut k0);
        let fd: Vec<f64> = kp.iter().zip(&km).map(|(p, m)| (p - m) / (2.0 * eps)).collect();
        let sum: Vec<f64> = k0.iter().zip(&fd).map(|(a, b)| a + b).collect();
        let rel = norm(&sum) / norm(&fd);
        assert!(rel <= 1e-7, "{:?}: FD definition off by {rel:e}", d.pair);
    }
}

#[test]
fn free_floating_derivatives_have_no_rigid_component() {
    let mut rng = Rng::new(6);
    let mesh = jittered_grid([2, 2, 3], [0.4, 0.5, 1.0], 0.15, &mut rng);
    let model = random_isotropic_model(mesh, &mut rng);
    let system = FineSystem::new(model, &[]).unwrap();
    let (basis, factor) = modal_basis(
        &system,
        &ModalOptions {
            modes: 3,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(basis.rigid.len(), 6);
    let derivs = modal_derivatives(&system, &basis, &factor, &[(0, 0), (0, 1), (2, 2)]).unwrap();
    let n = system.dofs.num_free();
    for d in &derivs {
        assert!(d.residual <= 1e-10, "{:?}: residual {:e}", d.pair, d.residual);
        let mut m_phi = vec![0.0; n];
        sym_matvec(&system.mass, &d.vector, &mut m_phi);
        let phi_m_norm = d.vector.iter().zip(&m_phi).map(|(a, b)| a * b).sum::<f64>().sqrt();
        for r in &basis.rigid {
            let c: f64 = r.iter().zip(&m_phi).map(|(a, b)| a * b).sum();
            assert!(c.abs() <= 1e-10 * phi_m_norm, "{:?}: rigid component {c:e}", d.pair);
        }
    }
}

#[test]
fn translation_leaves_modes_unchanged_and_rotation_rotates_them() {
    let mut rng = Rng::new(7);
    let mesh = jittered_grid([2, 2, 3], [0.3, 0.45, 1.0], 0.15, &mut rng);
    let fixed = bottom_layer([2, 2, 3]);
    let model = random_isotropic_model(mesh.clone(), &mut rng);
    let opts = ModalOptions {
        modes: 5,
        ..Default::default()
    };
    let (base, _) = modal_basis(&FineSystem::new(model.clone(), &fixed).unwrap(), &opts).unwrap();
    let moved = |f: &dyn Fn(&Vector3<f64>) -> Vector3<f64>| {
        let mut m = model.clone();
        m.mesh.vertices = mesh.vertices.iter().map(f).collect();
        let laws = m.laws().copied().collect();
        FemModel::new(m.mesh, laws, m.densities).unwrap()
    };
    let (translated, _) = modal_basis(
        &FineSystem::new(moved(&|x| x + Vector3::new(10.0, -3.0, 7.0)), &fixed).unwrap(),
        &opts,
    )
    .unwrap();
    assert!(relative_error(&base.eigenvalues, &translated.eigenvalues) <= 1e-10);
    for (a, b) in base.modes.iter().zip(&translated.modes) {
        assert!(relative_error(a, b) <= 1e-7);
    }
    let rot = Rotation3::from_euler_angles(0.4, -0.9, 1.3);
    let (rotated, _) = modal_basis(&FineSystem::new(moved(&|x| rot * x), &fixed).unwrap(), &opts).unwrap();
    assert!(relative_error(&base.eigenvalues, &rotated.eigenvalues) <= 1e-10);
    for (a, b) in base.modes.iter().zip(&rotated.modes) {
        let turned: Vec<f64> = a
            .chunks(3)
            .flat_map(|c| {
                let v = rot * Vector3::new(c[0], c[1], c[2]);
                [v.x, v.y, v.z]
            })
            .collect();
        let err = relative_error(&turned, b).min(relative_error(&turned.iter().map(|x| -x).collect::<Vec<_>>(), b));
        assert!(err <= 1e-7, "rotated mode off by {err:e}");
    }
}

/// The k = 0 layer of a (possibly jittered) grid's vertices.
fn bottom_layer(cells: [usize; 3]) -> Vec<usize> {
    (0..(cells[0] + 1) * (cells[1] + 1)).collect()
}

/// `method.max_frequency_hz`: a band wider than the first block (10
/// modes) is found in blocks and holds exactly the dense solve's modes
/// below its top; a band under the lowest mode names the field.
#[test]
fn a_frequency_band_holds_every_mode_below_its_top() {
    use homogenizer::modal::{eigenvalue_of_hz, modal_basis_in_band};
    let mut rng = Rng::new(7);
    let mesh = jittered_grid([2, 2, 6], [0.3, 0.3, 1.2], 0.1, &mut rng);
    let fixed = bottom_layer([2, 2, 6]);
    let system = FineSystem::new(random_isotropic_model(mesh, &mut rng), &fixed).unwrap();
    let dense = dense_eigenvalues(&system);
    let hz = |l: f64| l.sqrt() / (2.0 * std::f64::consts::PI);
    // between the 13th and 14th mode: two blocks (10, then 20)
    let top = 0.5 * (hz(dense[12]) + hz(dense[13]));
    let (basis, _) = modal_basis_in_band(&system, top, 1e-8, &|| false).unwrap();
    assert_eq!(basis.eigenvalues.len(), 13, "{:?}", basis.frequencies_hz());
    for (l, d) in basis.eigenvalues.iter().zip(&dense) {
        assert!((l - d).abs() <= 1e-6 * d, "{l} vs dense {d}");
    }
    assert!(basis.eigenvalues.iter().all(|&l| l <= eigenvalue_of_hz(top)));
    let err = modal_basis_in_band(&system, 0.5 * hz(dense[0]), 1e-8, &|| false).unwrap_err();
    assert!(matches!(err, ModalError::EmptyBand { .. }) && err.is_input(), "{err}");
    assert!(err.to_string().starts_with("method.max_frequency_hz:"), "{err}");
}

/// The nested-dissection ordering of the factor changes nothing but the
/// rounding: modes and derivatives equal AMD's, clamped and free-floating.
#[test]
fn nested_dissection_and_amd_orderings_give_the_same_modes_and_derivatives() {
    use homogenizer::fem::FillOrdering;
    for (seed, clamped) in [(21, true), (22, false)] {
        let mut rng = Rng::new(seed);
        let cells = [5, 4, 14];
        let mesh = jittered_grid(cells, [0.25, 0.2, 1.0], 0.15, &mut rng);
        let fixed = if clamped { bottom_layer(cells) } else { Vec::new() };
        let model = random_isotropic_model(mesh, &mut rng);
        let solve = |ordering: FillOrdering| {
            let system = FineSystem::new_ordered(model.clone(), &fixed, ordering, &|| false).unwrap();
            assert_eq!(system.symbolic.profile().ordering, ordering.name());
            let (basis, factor) = modal_basis(
                &system,
                &ModalOptions {
                    modes: 6,
                    ..Default::default()
                },
            )
            .unwrap();
            let pairs = [(0, 0), (0, 1), (2, 5), (4, 4)];
            let derivs = modal_derivatives(&system, &basis, &factor, &pairs).unwrap();
            (basis, derivs, system.symbolic.profile().nnz_l)
        };
        let (amd, amd_d, amd_nnz) = solve(FillOrdering::Amd);
        let (nd, nd_d, nd_nnz) = solve(FillOrdering::NestedDissection);
        assert!(amd_nnz > 0 && nd_nnz > 0);
        for (a, b) in amd.eigenvalues.iter().zip(&nd.eigenvalues) {
            assert!(
                (a - b).abs() <= 1e-10 * a.abs(),
                "clamped {clamped}: eigenvalue {a} vs {b}"
            );
        }
        for (a, b) in amd.modes.iter().zip(&nd.modes) {
            assert!(
                relative_error(b, a) <= 1e-8,
                "clamped {clamped}: mode off by {:e}",
                relative_error(b, a)
            );
        }
        for (a, b) in amd_d.iter().zip(&nd_d) {
            let e = relative_error(&b.vector, &a.vector);
            assert!(e <= 1e-8, "clamped {clamped}: derivative {:?} off by {e:e}", a.pair);
        }
    }
}

/// nnz(L) of K0 on a bar-swing scaling mesh under both orderings (the
/// factor holds 8 bytes a value): `HOMOGENIZER_FILL_CELLS=34x34x144 cargo
/// test --release --test modal -- --ignored --nocapture fill_of` (default
/// 16x16x68). Symbolic analyses only: seconds where the factorisations take minutes.
#[test]
#[ignore]
fn fill_of_a_scaling_mesh_under_both_orderings() {
    use homogenizer::fem::FillOrdering;
    use homogenizer::scenes::Scene;
    let spec = std::env::var("HOMOGENIZER_FILL_CELLS").unwrap_or_else(|_| "16x16x68".into());
    let cells: Vec<usize> = spec.split('x').map(|s| s.parse().expect("NXxNYxNZ")).collect();
    let job = Scene::BarSwing.job_with_fine_cells([cells[0], cells[1], cells[2]]);
    let model = homogenizer::job::fine_model(&job).unwrap();
    let fixed = homogenizer::job::fixed_vertices(&job);
    let estimate = homogenizer::job::estimate_cost(&job);
    let mut nnz = Vec::new();
    for ordering in [FillOrdering::NestedDissection, FillOrdering::Amd] {
        let system = FineSystem::new_ordered(model.clone(), &fixed, ordering, &|| false).unwrap();
        let p = system.symbolic.profile();
        nnz.push(p.nnz_l as f64);
        eprintln!(
            "{spec}: {} tets, {} free DOFs, {}: nnz(L) {} ({:.2} GiB), {:.3e} multiply-adds, ordering {:.2} s, symbolic {:.2} s",
            model.mesh.num_tets(),
            p.dim,
            p.ordering,
            p.nnz_l,
            p.nnz_l as f64 * 8.0 / (1u64 << 30) as f64,
            p.flops,
            p.ordering_s,
            p.symbolic_s
        );
    }
    eprintln!(
        "{spec}: estimated factor {} entries, peak memory {} MiB",
        estimate.factor_entries,
        estimate.memory_bytes >> 20
    );
    // nested dissection fills less than AMD on these 3D grids
    assert!(nnz[0] < nnz[1], "ND {} vs AMD {}", nnz[0], nnz[1]);
    // the cost model's fill (the bordered factor, ~1.13x K0's) is K0's ND
    // fill to within the bordering and the fit's spread
    let ratio = estimate.factor_entries as f64 / nnz[0];
    assert!(
        (0.95..1.35).contains(&ratio),
        "estimated fill {ratio:.2}x the symbolic analysis'"
    );
}
