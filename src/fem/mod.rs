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
    /// The constraints leave a piece of the body free to move or turn (a singular stiffness).
    #[error("the body is not held in place: {0}")]
    Unheld(String),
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

/// Cells across the thinnest side of the bounding box that a scenario's default resolution
/// ensures. Measured on a 10:1 square bar (tests/fem_cli.rs): bending is within 2% of
/// Euler-Bernoulli from 3 cells across, but torsion converges as h^2 and is 9% too stiff at 3,
/// 5% at 4, 2.4% at 6 cells; one or two cells across give a stiff or spurious answer.
pub const MIN_CELLS_ACROSS: usize = 4;

/// Cells of the full grid above which the default resolution is not raised further.
pub const MAX_AUTO_CELLS: usize = 1 << 17;

/// The resolution of a scenario: `requested` as given (with a warning when it leaves fewer than
/// [`MIN_CELLS_ACROSS`] cells across the thinnest side), else [`DEFAULT_RESOLUTION`] raised to
/// give that many, within [`MAX_AUTO_CELLS`] (with a warning when the cap leaves it short).
pub fn scenario_resolution(mesh: &Mesh, requested: Option<usize>) -> (usize, Vec<String>) {
    let mut warnings = Vec::new();
    let Some(b) = mesh.bounding_box() else {
        return (requested.unwrap_or(DEFAULT_RESOLUTION), warnings);
    };
    let size = b.size().cast::<f64>();
    let longest = size.max();
    let thinnest = size.min();
    if !(longest > 0.0 && longest.is_finite()) {
        return (requested.unwrap_or(DEFAULT_RESOLUTION), warnings);
    }
    // Tolerances: the bounding box is f32, so a 10:1 side ratio reads 10.000001.
    let across = |res: usize| (thinnest / (longest / res as f64) + 1e-3).floor() as usize;
    let cells = |res: usize| -> usize {
        let h = longest / res as f64;
        (0..3)
            .map(|k| ((size[k] / h - 1e-3).ceil() as usize).max(1))
            .product()
    };
    if thinnest <= 0.0 {
        warnings.push(format!("the mesh is flat (0 m across its thinnest side, {longest:.4} m long): the FEM needs a solid, so only the cells around its vertices are simulated; close the surface or give it thickness"));
        return (requested.unwrap_or(DEFAULT_RESOLUTION), warnings);
    }
    if let Some(r) = requested {
        if across(r) < MIN_CELLS_ACROSS {
            warnings.push(format!("resolution {r} gives {} cell(s) across the thinnest side of the mesh ({:.4} m of {:.4} m); bending there will be too stiff and a box around a face may hold too little: use at least resolution {} (or leave it out to have it chosen)", across(r), thinnest, longest, (MIN_CELLS_ACROSS as f64 * longest / thinnest - 1e-3).ceil()));
        }
        return (r, warnings);
    }
    let mut r = DEFAULT_RESOLUTION;
    let needed = (MIN_CELLS_ACROSS as f64 * longest / thinnest - 1e-3).ceil();
    if needed > r as f64 {
        r = needed.min(512.0) as usize;
        while r > DEFAULT_RESOLUTION && cells(r) > MAX_AUTO_CELLS {
            r -= 1;
        }
    }
    if across(r) < MIN_CELLS_ACROSS {
        warnings.push(format!("the mesh is thin ({:.4} m across, {:.4} m long): resolution {r} (the most within {MAX_AUTO_CELLS} cells) gives {} cell(s) across it, so it will bend too stiffly; give --resolution or `resolution` to trade time for accuracy", thinnest, longest, across(r)));
    }
    (r, warnings)
}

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
    /// Things the user should know about the discretisation.
    pub warnings: Vec<String>,
}

/// Discretises `mesh` and solves `scenario` on it: at `resolution` when given, else the
/// scenario's, else a default fine enough across the thinnest side ([`scenario_resolution`]).
pub fn run_scenario(
    mesh: &Mesh,
    scenario: &Scenario,
    resolution: Option<usize>,
) -> Result<(Deformed, GridSummary), FemError> {
    let (resolution, warnings) = scenario_resolution(mesh, resolution.or(scenario.resolution));
    let grid = Grid::new(mesh, resolution)?;
    let summary = GridSummary {
        resolution,
        cell_size: grid.h,
        elements: grid.elements.len(),
        nodes: grid.nodes.len(),
    };
    let model = Model::new(grid, scenario.material)?;
    let rest: Vec<Vector3<f64>> = mesh.positions.iter().map(|p| p.cast()).collect();
    let loads = scenario.loads(&model, mesh)?;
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
            warnings,
        },
        summary,
    ))
}
