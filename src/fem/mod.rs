//! Volumetric FEM deformation sampler (`vrprops simulate`).
//!
//! A surface mesh is embedded in a sparse regular grid of trilinear hexahedra ([`grid`]), made of
//! an isotropic material with selective reduced integration against volumetric locking
//! ([`element`]), and solved quasi-statically with corotational elements so that large bends and
//! twists do not inflate it ([`solver`]). Lengths in metres, forces in newtons, stresses in Pa.

pub mod batch;
pub mod element;
pub mod grid;
pub mod random;
pub mod scenario;
pub mod solver;

pub use grid::Grid;
pub use scenario::Scenario;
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
    /// A file could not be read or written.
    #[error("'{path}': {source}")]
    Io {
        /// The file.
        path: std::path::PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
}

use crate::math::Vec3;
use crate::mesh::Mesh;
use nalgebra::Vector3;
use serde::Serialize;

/// Cells along the longest side when neither the CLI nor the scenario says.
pub const DEFAULT_RESOLUTION: usize = 16;

/// The size of a discretisation, for reports.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct GridSummary {
    /// Cells along the longest side.
    pub resolution: usize,
    /// Cell side, metres.
    pub cell_size: f64,
    /// Kept cells (elements).
    pub elements: usize,
    /// Nodes.
    pub nodes: usize,
}

/// One deformed shape.
#[derive(Debug, Clone, PartialEq)]
pub struct Deformed {
    /// Mesh positions, metres, mesh frame, in the mesh's position order.
    pub positions: Vec<Vec3>,
    /// Solver statistics.
    pub stats: SolveStats,
    /// Largest vertex displacement, metres.
    pub max_displacement: f64,
}

/// Discretises `mesh` and solves `scenario` on it (`resolution` overrides the scenario's).
pub fn run_scenario(
    mesh: &Mesh,
    scenario: &Scenario,
    resolution: Option<usize>,
) -> Result<(Deformed, GridSummary), FemError> {
    let resolution = resolution
        .or(scenario.resolution)
        .unwrap_or(DEFAULT_RESOLUTION);
    let grid = Grid::new(mesh, resolution)?;
    let summary = GridSummary {
        resolution,
        cell_size: grid.h,
        elements: grid.elements.len(),
        nodes: grid.nodes.len(),
    };
    let model = Model::new(grid, scenario.material)?;
    let rest: Vec<Vector3<f64>> = mesh.positions.iter().map(|p| p.cast()).collect();
    let loads = scenario.loads(&model, &rest)?;
    let (x, stats) = model.solve(&loads, &scenario.solver.unwrap_or_default())?;
    let surface = model.grid.surface(&x);
    let max_displacement = surface
        .iter()
        .zip(&rest)
        .map(|(a, b)| (a - b).norm())
        .fold(0.0, f64::max);
    let positions = surface.iter().map(|p| p.cast::<f32>()).collect();
    Ok((
        Deformed {
            positions,
            stats,
            max_displacement,
        },
        summary,
    ))
}
