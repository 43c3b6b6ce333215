//! What the agent sees and does at each step of a path: the frontal view toward the next
//! viewpoint (36-view convention), the turn relative to the previous heading, the elevation
//! change, the step length and the level; for the final viewpoint, its whole panorama.

use crate::error::{DataError, Result};
use crate::graph::{wrap_angle, NavGraph};
use crate::ids::ViewpointId;
use crate::objects::VIEWS;

const DEG30: f64 = std::f64::consts::PI / 6.0;

/// The view index (0..36) closest to a heading and elevation: `ix = 12*e + k`, heading `k·30°`,
/// elevation `(e−1)·30°`, elevations beyond ±30° clamped to the top or bottom row.
pub fn view_index(heading_rad: f64, elevation_rad: f64) -> usize {
    let k = (heading_rad.rem_euclid(std::f64::consts::TAU) / DEG30).round() as i64 % 12;
    let e = ((elevation_rad / DEG30).round() as i64 + 1).clamp(0, 2);
    (12 * e + k) as usize
}

/// Heading and elevation (radians) of the centre of a view index.
pub fn view_angles(ix: usize) -> (f64, f64) {
    ((ix % 12) as f64 * DEG30, ((ix / 12) as f64 - 1.0) * DEG30)
}

/// One step of a trajectory. For every viewpoint but the last, the geometry is that of the move
/// to the next viewpoint; the last one keeps the final heading with no move.
#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    pub viewpoint: ViewpointId,
    /// Heading faced at this step (toward the next viewpoint), clockwise from +y, `[0, 2π)`.
    pub heading_rad: f64,
    /// Elevation of the direction toward the next viewpoint (0 at the last step).
    pub elevation_rad: f64,
    /// The frontal view: the discrete view facing the next viewpoint.
    pub view_index: usize,
    /// Turn from the previous heading (the episode's start heading at step 0), in `(-π, π]`;
    /// positive is to the right (clockwise).
    pub turn_rad: f64,
    /// Change of floor height to the next viewpoint (metres; positive = up).
    pub elevation_change_m: f64,
    /// Distance to the next viewpoint (metres); 0 at the last step.
    pub step_length_m: f64,
    /// Estimated level index of this viewpoint (graph module doc).
    pub level: usize,
}

/// The per-step views of a path plus the final viewpoint's panorama.
#[derive(Clone, Debug, PartialEq)]
pub struct TrajectoryViews {
    pub steps: Vec<Step>,
    /// All view indices of the final viewpoint's panorama (0..36).
    pub final_panorama: Vec<usize>,
}

impl TrajectoryViews {
    /// Total path length in metres.
    pub fn length_m(&self) -> f64 {
        self.steps.iter().map(|s| s.step_length_m).sum()
    }
}

/// Computes the steps of `path` in `graph`; `start_heading_rad` is the episode's heading.
/// Consecutive viewpoints must be adjacent (a repeated viewpoint is an error too: a path step
/// always moves). `context` names the record in errors.
pub fn trajectory_views(
    graph: &NavGraph,
    path: &[ViewpointId],
    start_heading_rad: f64,
    context: &str,
) -> Result<TrajectoryViews> {
    if path.is_empty() {
        return Err(DataError::invalid(context, "empty path"));
    }
    let nodes = graph.resolve(path, context)?;
    let mut steps = Vec::with_capacity(path.len());
    let mut previous_heading = start_heading_rad;
    for (i, &a) in nodes.iter().enumerate() {
        let node = &graph.nodes()[a];
        let step = match nodes.get(i + 1) {
            Some(&b) => {
                let length = graph
                    .edge_length(a, b)
                    .ok_or_else(|| DataError::NotConnected {
                        scan: graph.scan.0.clone(),
                        from: path[i].0.clone(),
                        to: path[i + 1].0.clone(),
                        context: format!("{context}, path[{i}] -> path[{}]", i + 1),
                    })?;
                let (heading, elevation) = graph.heading_elevation(a, b);
                Step {
                    viewpoint: path[i].clone(),
                    heading_rad: heading,
                    elevation_rad: elevation,
                    view_index: view_index(heading, elevation),
                    turn_rad: wrap_angle(heading - previous_heading),
                    elevation_change_m: graph.nodes()[b].floor_z() - node.floor_z(),
                    step_length_m: length,
                    level: node.level,
                }
            }
            None => {
                let heading = previous_heading.rem_euclid(std::f64::consts::TAU);
                Step {
                    viewpoint: path[i].clone(),
                    heading_rad: heading,
                    elevation_rad: 0.0,
                    view_index: view_index(heading, 0.0),
                    turn_rad: 0.0,
                    elevation_change_m: 0.0,
                    step_length_m: 0.0,
                    level: node.level,
                }
            }
        };
        previous_heading = step.heading_rad;
        steps.push(step);
    }
    Ok(TrajectoryViews {
        steps,
        final_panorama: (0..VIEWS).collect(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn view_index_convention() {
        assert_eq!(view_index(0.0, 0.0), 12);
        assert_eq!(view_index(0.0, -0.5), 0);
        assert_eq!(view_index(std::f64::consts::FRAC_PI_2, 0.0), 15);
        assert_eq!(view_index(-0.1, 0.0), 12); // wraps to heading ~360° = k 0
        assert_eq!(view_index(std::f64::consts::TAU - 0.3, 0.7), 24 + 11);
        for ix in 0..36 {
            let (h, e) = view_angles(ix);
            assert_eq!(view_index(h, e), ix);
        }
    }
}
