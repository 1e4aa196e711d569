//! Volumetric FEM deformation sampler (`vrprops simulate`).
//!
//! A surface mesh is embedded in a sparse regular grid of trilinear hexahedra ([`grid`]), made of
//! an isotropic material with selective reduced integration against volumetric locking
//! ([`element`]), and solved quasi-statically with corotational elements so that large bends and
//! twists do not inflate it ([`solver`]). Lengths in metres, forces in newtons, stresses in Pa.

pub mod element;
pub mod grid;
pub mod solver;

pub use grid::Grid;
pub use solver::{Loads, Material, Model, SolveOptions, SolveStats};

/// Errors of the FEM stage.
#[derive(Debug, thiserror::Error)]
pub enum FemError {
    /// A parameter or input is out of range.
    #[error("invalid simulation input: {0}")]
    Invalid(String),
    /// The nonlinear iterations did not reach equilibrium.
    #[error("the solve did not converge: residual {residual:.2e} of the load after {iterations} Newton iterations (use more load steps or a smaller load)")]
    NotConverged {
        /// Newton iterations made.
        iterations: usize,
        /// Relative residual reached.
        residual: f64,
    },
    /// The linear solver failed.
    #[error("linear solve failed: {0}")]
    Solver(String),
}
