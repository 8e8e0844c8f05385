//! The settings of a simulation: time integration, loads, and when a
//! Newton solve has converged.

/// When a Newton solve has converged, and how hard it may try.
#[derive(Clone, Debug, PartialEq)]
pub struct NewtonOptions {
    /// Converged when ‖r‖ ≤ rtol · scale + atol: r is the residual (force
    /// imbalance, N) on the free DOFs and scale the sum of the norms of its
    /// terms (statics: ‖f_int‖ over all DOFs, reactions included, + ‖f_ext‖;
    /// dynamics: those + ‖M(u − ũ)/Δt²‖ + ‖C(u − uₙ)/Δt‖ + ‖M vₙ‖/Δt).
    pub rtol: f64,
    /// Absolute floor of the tolerance (N), on top of the roundoff floor
    /// that every solve adds: 256 ε ‖diag K‖₂ × the largest |rest coordinate|,
    /// the rounding of forces computed from positions, which does not
    /// shrink with the load (without it a solve at 1e-6 g stalled at
    /// 1.6e-12 N above a tolerance of 1e-18 N).
    pub atol: f64,
    /// Newton iterations (factorisations + solves) allowed per solve.
    pub max_iterations: usize,
    /// Halvings of the step length allowed per iteration.
    pub max_line_search: usize,
    /// With factorisation reuse: an iteration that reduces the residual norm
    /// by less than this factor (or needs a line search) makes the next
    /// iteration refactor at its own iterate.
    pub contraction: f64,
}

impl Default for NewtonOptions {
    fn default() -> Self {
        Self {
            rtol: 1e-8,
            atol: 0.0,
            max_iterations: 30,
            max_line_search: 20,
            contraction: 0.2,
        }
    }
}

/// Time integration and load settings (SI units).
#[derive(Clone, Debug, PartialEq)]
pub struct SimSettings {
    /// Time step Δt (s).
    pub dt: f64,
    /// Gravity field (m/s²), applied as M g (see `Simulator::gravity_load`).
    pub gravity: [f64; 3],
    /// Rayleigh damping C = a M + b K: `damping_mass` = a (1/s).
    pub damping_mass: f64,
    /// `damping_stiffness` = b (s). K is the tangent at the state at the
    /// start of each step (see `dynamics`).
    pub damping_stiffness: f64,
    /// Newton settings of every time step.
    pub newton: NewtonOptions,
    /// How often a failing time step may be split in two (recursively).
    pub max_step_halvings: usize,
    /// Keep a factorisation across Newton iterations and time steps while
    /// it contracts the residual fast enough (`NewtonOptions::contraction`);
    /// `false`: refactor every iteration (plain Newton).
    pub reuse_factorization: bool,
}

impl Default for SimSettings {
    /// The benchmark scenes: Δt = 1 ms, gravity (0, 0, −9.81), C = 0.0 M + 0.001 K.
    fn default() -> Self {
        Self {
            dt: 1e-3,
            gravity: [0.0, 0.0, -9.81],
            damping_mass: 0.0,
            damping_stiffness: 1e-3,
            newton: NewtonOptions::default(),
            max_step_halvings: 4,
            reuse_factorization: true,
        }
    }
}
