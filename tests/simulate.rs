//! The simulator against closed forms: the first-mode period, energy decay
//! with damping, the patch test at large strain, Timoshenko's cantilever,
//! failures reported as errors, indefinite tangents under compression.

mod common;

use common::*;
use homogenizer::fem::FemModel;
use homogenizer::material::{IsotropicMaterial, StvkLaw};
use homogenizer::mesh::{TetMesh, grid};
use homogenizer::modal::{FineSystem, ModalOptions, modal_basis};
use homogenizer::simulate::{Held, NewtonOptions, SimError, SimSettings, Simulator, StaticOptions};
use nalgebra::{Matrix3, Vector3};

const BAR: [f64; 3] = [0.02, 0.02, 0.08];

fn homogeneous(mesh: TetMesh, mat: IsotropicMaterial) -> FemModel {
    let n = mesh.num_tets();
    FemModel::new(mesh, vec![StvkLaw::Isotropic(mat.lame()); n], vec![mat.density; n]).unwrap()
}

fn material(e: f64, nu: f64) -> IsotropicMaterial {
    IsotropicMaterial {
        youngs_modulus: e,
        poisson_ratio: nu,
        density: 1000.0,
    }
}

fn face(mesh: &TetMesh, axis: usize, value: f64) -> Vec<usize> {
    (0..mesh.num_vertices())
        .filter(|&v| (mesh.vertices[v][axis] - value).abs() <= 1e-9)
        .collect()
}

fn settings(dt: f64, gravity: [f64; 3], b: f64) -> SimSettings {
    SimSettings {
        dt,
        gravity,
        damping_mass: 0.0,
        damping_stiffness: b,
        ..SimSettings::default()
    }
}

/// The 2x2x8 bar clamped at z = 0, with its first mode and eigenvalue.
fn clamped_bar() -> (FemModel, Vec<usize>, f64, Vec<f64>) {
    let model = homogeneous(grid(&unit_box(BAR), [2, 2, 8]), material(1e6, 0.3));
    let fixed = face(&model.mesh, 2, 0.0);
    let system = FineSystem::new(model.clone(), &fixed).unwrap();
    let (basis, _) = modal_basis(
        &system,
        &ModalOptions {
            modes: 1,
            ..ModalOptions::default()
        },
    )
    .unwrap();
    (model, fixed, basis.eigenvalues[0], basis.modes[0].clone())
}

fn scaled(v: &[f64], max: f64) -> Vec<f64> {
    let m = v.iter().fold(0.0f64, |a, x| a.max(x.abs()));
    v.iter().map(|x| x * max / m).collect()
}

#[test]
fn small_oscillation_has_the_first_mode_period() {
    let (model, fixed, lambda, mode) = clamped_bar();
    let period = 2.0 * std::f64::consts::PI / lambda.sqrt();
    let dt = period / 200.0;
    let u0 = scaled(&mode, 1e-6 * BAR[2]);
    let probe = (0..u0.len())
        .max_by(|&a, &b| u0[a].abs().total_cmp(&u0[b].abs()))
        .unwrap();
    let sim = Simulator::new(model, &fixed, settings(dt, [0.0; 3], 0.0)).unwrap();
    let mut samples = Vec::new();
    let steps = (3.3 * 200.0) as usize;
    let (_, stats) = sim
        .run(&u0, &vec![0.0; u0.len()], steps, |_, t, u, _| {
            samples.push((t, u[probe]))
        })
        .unwrap();
    assert_eq!(stats.steps, steps);
    // zero crossings, linearly interpolated
    let crossings: Vec<f64> = samples
        .windows(2)
        .filter(|w| w[0].1.signum() != w[1].1.signum())
        .map(|w| w[0].0 + (w[1].0 - w[0].0) * w[0].1 / (w[0].1 - w[1].1))
        .collect();
    assert!(crossings.len() >= 6, "{} crossings", crossings.len());
    let measured = 2.0 * (crossings[crossings.len() - 1] - crossings[0]) / (crossings.len() - 1) as f64;
    let err = (measured - period).abs() / period;
    println!("period {period:.6e} s, measured {measured:.6e} s, error {err:.2e}; {stats:?}");
    assert!(err < 0.01, "period error {err}");
}

#[test]
fn damped_oscillation_loses_energy_every_step() {
    let (model, fixed, _, mode) = clamped_bar();
    let u0 = scaled(&mode, 0.05 * BAR[2]);
    let sim = Simulator::new(model, &fixed, settings(1e-3, [0.0, 0.0, -9.81], 5e-3)).unwrap();
    let mut energies = Vec::new();
    sim.run(&u0, &vec![0.0; u0.len()], 200, |_, _, u, v| {
        energies.push(sim.total_energy(u, v))
    })
    .unwrap();
    for (k, w) in energies.windows(2).enumerate() {
        assert!(
            w[1] <= w[0] + 1e-12 * energies[0].abs(),
            "step {k}: energy {} -> {}",
            w[0],
            w[1]
        );
    }
    let (e0, e1) = (energies[0], *energies.last().unwrap());
    println!("energy {e0:e} -> {e1:e}");
    let w0 = sim.model().energy(&u0);
    assert!(
        e0 - e1 > 0.1 * w0,
        "damping removed only {} of the initial strain energy {w0}",
        e0 - e1
    );
}

fn grid_index(cells: [usize; 3], i: usize, j: usize, k: usize) -> usize {
    i + (cells[0] + 1) * (j + (cells[1] + 1) * k)
}

fn boundary_vertices(cells: [usize; 3]) -> Vec<usize> {
    let mut out = Vec::new();
    for k in 0..=cells[2] {
        for j in 0..=cells[1] {
            for i in 0..=cells[0] {
                if i == 0 || j == 0 || k == 0 || i == cells[0] || j == cells[1] || k == cells[2] {
                    out.push(grid_index(cells, i, j, k));
                }
            }
        }
    }
    out
}

fn patch_test(model: FemModel, cells: [usize; 3]) {
    let a = Matrix3::new(0.3, 0.1, 0.0, 0.05, -0.2, 0.1, 0.0, 0.15, 0.25);
    let c = Vector3::new(0.01, -0.02, 0.03);
    let affine: Vec<f64> = model.mesh.vertices.iter().flat_map(|x| (a * x + c).data.0[0]).collect();
    let boundary = boundary_vertices(cells);
    let held = Held {
        displacements: boundary.iter().map(|&v| [0, 1, 2].map(|i| affine[3 * v + i])).collect(),
        vertices: boundary,
    };
    let sim = Simulator::new(model, &[], settings(1e-3, [0.0; 3], 0.0)).unwrap();
    let mut opts = StaticOptions {
        load_steps: 3,
        ..StaticOptions::default()
    };
    opts.newton.rtol = 1e-13;
    let (u, stats) = sim.static_solve(&held, &opts).unwrap();
    let scale = affine.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let err = u.iter().zip(&affine).fold(0.0f64, |m, (x, y)| m.max((x - y).abs())) / scale;
    println!("patch test error {err:e}; {stats:?}");
    assert!(
        stats.newton_iterations > stats.load_steps,
        "large strain should need several Newton iterations"
    );
    assert!(err <= 1e-10, "patch test error {err}");
}

#[test]
fn patch_test_at_large_strain_isotropic_and_anisotropic() {
    let cells = [4, 4, 4];
    let mut rng = Rng::new(7);
    let mesh = jittered_grid(cells, [1.0, 1.0, 1.0], 0.2, &mut rng);
    patch_test(homogeneous(mesh.clone(), material(1e6, 0.3)), cells);
    let c = random_spd_tensor(&mut rng, 1e6);
    let n = mesh.num_tets();
    patch_test(
        FemModel::new(mesh, vec![StvkLaw::Anisotropic(c); n], vec![1000.0; n]).unwrap(),
        cells,
    );
}

/// Tip deflection of a cantilever (length 0.2, square 0.02, E = 1e8, ν = 0)
/// under its own weight, clamped at z = 0, gravity along −x.
fn cantilever_tip(cells: [usize; 3]) -> f64 {
    let size = [0.02, 0.02, 0.2];
    let model = homogeneous(grid(&unit_box(size), cells), material(1e8, 0.0));
    let fixed = face(&model.mesh, 2, 0.0);
    let tip = face(&model.mesh, 2, size[2]);
    let sim = Simulator::new(model, &fixed, settings(1e-3, [-9.81, 0.0, 0.0], 0.0)).unwrap();
    let opts = StaticOptions {
        load_steps: 1,
        ..StaticOptions::default()
    };
    let (u, _) = sim.static_solve(&Held::none(), &opts).unwrap();
    -tip.iter().map(|&v| u[3 * v]).sum::<f64>() / tip.len() as f64
}

#[test]
fn cantilever_under_gravity_matches_timoshenko() {
    let (a, l, e, rho, g): (f64, f64, f64, f64, f64) = (0.02, 0.2, 1e8, 1000.0, 9.81);
    let q = rho * g * a * a;
    let inertia = a.powi(4) / 12.0;
    let shear = 5.0 / 6.0 * (e / 2.0) * a * a;
    let exact = q * l.powi(4) / (8.0 * e * inertia) + q * l * l / (2.0 * shear);
    let errors: Vec<f64> = [[2, 2, 20], [4, 4, 40], [6, 6, 60]]
        .iter()
        .map(|&c| (cantilever_tip(c) - exact).abs() / exact)
        .collect();
    println!("Timoshenko tip {exact:e} m; relative errors {errors:?}");
    // linear tets are stiff in bending: 45 %, 18 %, 8 % measured; O(h²)
    assert!(
        errors[2] < errors[1] && errors[1] < errors[0],
        "no convergence: {errors:?}"
    );
    assert!(errors[2] < 0.10, "6x6x60 error {}", errors[2]);
}

#[test]
fn non_convergence_is_an_error_with_time_and_residual() {
    let (model, fixed, _, _) = clamped_bar();
    let mut s = settings(1e-3, [0.0, 0.0, -9.81], 1e-3);
    s.newton = NewtonOptions {
        rtol: 0.0,
        atol: 0.0,
        max_iterations: 1,
        ..NewtonOptions::default()
    };
    s.max_step_halvings = 0;
    let sim = Simulator::new(model.clone(), &fixed, s).unwrap();
    let zeros = vec![0.0; model.num_dofs()];
    match sim.run(&zeros, &zeros, 5, |_, _, u, _| assert!(u.iter().all(|x| x.is_finite()))) {
        Err(SimError::NewtonFailed {
            time,
            step,
            residual,
            iterations,
        }) => {
            assert!((time - 1e-3).abs() < 1e-15 && step == 1 && iterations == 1);
            assert!(residual.is_finite() && residual > 0.0);
        }
        other => panic!("expected NewtonFailed, got {other:?}"),
    }
    // statics: one iteration per load step, no halving allowed
    let sim = Simulator::new(model, &fixed, settings(1e-3, [0.0, 0.0, -9.81], 0.0)).unwrap();
    let opts = StaticOptions {
        load_steps: 2,
        max_halvings: 0,
        newton: NewtonOptions {
            rtol: 0.0,
            atol: 0.0,
            max_iterations: 1,
            ..NewtonOptions::default()
        },
    };
    match sim.static_solve(&Held::none(), &opts) {
        Err(SimError::StaticFailed {
            load, step, residual, ..
        }) => {
            assert!(load == 0.5 && step == 1 && residual.is_finite());
        }
        other => panic!("expected StaticFailed, got {other:?}"),
    }
}

#[test]
fn bar_compressed_by_half_solves_with_projection() {
    let model = homogeneous(grid(&unit_box(BAR), [2, 2, 8]), material(1e6, 0.3));
    let bottom = face(&model.mesh, 2, 0.0);
    let top = face(&model.mesh, 2, BAR[2]);
    let mut held = Held::uniform(bottom, [0.0; 3]);
    held.vertices.extend(&top);
    held.displacements.extend(vec![[0.0, 0.0, -0.5 * BAR[2]]; top.len()]);
    let sim = Simulator::new(model, &[], settings(1e-3, [0.0; 3], 0.0)).unwrap();
    let mut opts = StaticOptions {
        load_steps: 20,
        ..StaticOptions::default()
    };
    opts.newton.max_iterations = 200;
    // the solution can be nearly stress-free (StVK's energy vanishes on
    // inverted, reflected elements), so the relative tolerance needs a floor
    opts.newton.atol = 1e-9;
    let (u, stats) = sim.static_solve(&held, &opts).unwrap();
    let inverted = (0..sim.model().mesh.num_tets())
        .filter(|&t| {
            let p = homogenizer::fem::deformed_positions(&sim.model().mesh, &u);
            let [a, b, c, d] = sim.model().mesh.tets[t].map(|v| p[v]);
            homogenizer::mesh::signed_volume(&a, &b, &c, &d) <= 0.0
        })
        .count();
    println!(
        "energy {:e} J, inverted tets {inverted}; {stats:?}",
        sim.model().energy(&u)
    );
    assert!(
        stats.projected_iterations > 0,
        "expected indefinite tangents: {stats:?}"
    );
    assert!(u.iter().all(|x| x.is_finite()));
    assert_eq!(u[3 * top[0] + 2], -0.5 * BAR[2]);
}

#[test]
fn factorisation_reuse_gives_the_newton_trajectory() {
    let (model, fixed, _, mode) = clamped_bar();
    let u0 = scaled(&mode, 0.1 * BAR[2]);
    let run = |reuse: bool| {
        let mut s = settings(1e-3, [0.0, 0.0, -9.81], 1e-3);
        s.reuse_factorization = reuse;
        s.newton.rtol = 1e-10;
        let sim = Simulator::new(model.clone(), &fixed, s).unwrap();
        let (state, stats) = sim.run(&u0, &vec![0.0; u0.len()], 50, |_, _, _, _| {}).unwrap();
        (state.u, stats)
    };
    let (a, sa) = run(true);
    let (b, sb) = run(false);
    let err = a.iter().zip(&b).fold(0.0f64, |m, (x, y)| m.max((x - y).abs())) / 0.1 / BAR[2];
    println!(
        "reuse: {} factorisations, Newton: {}; difference {err:e}",
        sa.factorizations, sb.factorizations
    );
    assert!(sa.factorizations < sb.factorizations);
    assert!(err < 1e-7, "trajectories differ by {err}");
}
