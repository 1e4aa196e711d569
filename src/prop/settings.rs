//! The tracker's settings that belong to a prop: the `[track]` section of `build.toml`,
//! recorded in `prop.json` (`track`). The run time turns them into the depth fit's options
//! (`crate::track::refine::RefineOptions::from_settings`); they live here, with the prop's
//! contract, so that `prop` needs nothing from `track`.

use serde::{Deserialize, Serialize};
use std::ops::RangeInclusive;

/// How the depth fit's observed points find their model points.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Correspondence {
    /// The nearest point of the same class in a field precomputed once per prop
    /// (`crate::track::refine::NearestField`): a few milliseconds a frame on one core.
    #[default]
    Field,
    /// The nearest point of the same class among the facing model points, by k-d trees
    /// rebuilt every iteration (the first implementation, kept for comparison: tens of
    /// milliseconds a frame).
    Kdtree,
}

/// Accepted observed-point budgets a frame.
pub const POINTS: RangeInclusive<usize> = 16..=1_000_000;
/// Accepted iteration counts of a fit.
pub const ITERATIONS: RangeInclusive<u32> = 1..=1000;

/// The depth fit's settings of a prop (props written before `track` existed get these
/// defaults). Every key optional.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackSettings {
    /// Refine each tracked frame by the depth fit. Default true.
    pub depth_fit: bool,
    /// `field` (default) or `kdtree` ([`Correspondence`]).
    pub correspondence: Correspondence,
    /// Most observed points a frame (the fit's point budget). Default 12,000.
    pub points: usize,
    /// Pose-and-shape iterations (at most) of a frame started from the filters' state.
    /// Default 3.
    pub tracking_iterations: u32,
    /// Try the half-turn starts when the state is doubtful. Default true.
    pub flips: bool,
}

impl Default for TrackSettings {
    fn default() -> Self {
        TrackSettings {
            depth_fit: true,
            correspondence: Correspondence::Field,
            points: 12000,
            tracking_iterations: 3,
            flips: true,
        }
    }
}

impl TrackSettings {
    /// Checks ranges ([`POINTS`], [`ITERATIONS`]).
    pub fn validate(&self) -> Result<(), String> {
        if !POINTS.contains(&self.points) {
            return Err(format!(
                "points = {} must be in {}..={}",
                self.points,
                POINTS.start(),
                POINTS.end()
            ));
        }
        if !ITERATIONS.contains(&self.tracking_iterations) {
            return Err(format!(
                "tracking_iterations = {} must be in {}..={}",
                self.tracking_iterations,
                ITERATIONS.start(),
                ITERATIONS.end()
            ));
        }
        Ok(())
    }
}
