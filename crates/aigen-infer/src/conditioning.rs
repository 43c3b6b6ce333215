//! From a trajectory to the generator's prompt: per-step geometry from the navigation graph,
//! object names from the object source, optional visual features. Training and generation
//! build prompts only here, so both see identical ones.

use crate::error::{InferError, Result};
use aigen_data::features::FeatureStore;
use aigen_data::objects::{display_name, ObjectSource, ObjectTable, ViewpointObject};
pub use aigen_data::prompt::{PromptExplanation, StepExplanation};
use aigen_data::trajectory::{trajectory_views, TrajectoryViews};
use aigen_data::{GraphSet, ScanId, ViewpointId};
use aigen_model::batch::{StepGeometry, TrajectoryInput};
use aigen_model::tokenize::TextTokenizer;
use serde::{Deserialize, Serialize};

/// Which object names enter the prompt.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObjectMode {
    /// Objects visible in each step's frontal view, in step order.
    PerStep,
    /// Objects visible anywhere in the final viewpoint's panorama.
    Final,
    /// Per-step objects, then the final panorama's.
    Both,
}

/// The two tasks a REVERIE speaker can be trained for; every REVERIE number names one.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
#[value(rename_all = "kebab-case")]
pub enum Setting {
    /// The paper's task: the target is not given. The prompt lists what a detector would: the
    /// final panorama's objects, nearest the final heading first (ties: larger box, then name),
    /// then each step's frontal-view objects; nothing in that order depends on which object is
    /// the target.
    Benchmark,
    /// Augmentation (HM3D-AutoVLN's sampled paths): the goal object is known and its name goes
    /// first, then the per-step and final-panorama objects.
    KnownGoal,
}

impl Setting {
    pub fn name(self) -> &'static str {
        match self {
            Setting::Benchmark => "benchmark",
            Setting::KnownGoal => "known_goal",
        }
    }
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PrefixOptions {
    pub use_visual: bool,
    pub use_objects: bool,
    pub use_geometry: bool,
    pub objects: ObjectMode,
    /// What the generator is told about the goal: `benchmark` (the paper's task) or
    /// `known_goal` (augmentation). See [`Setting`].
    pub setting: Setting,
    /// At most this many distinct object names, kept in prompt order.
    pub max_objects: usize,
}

/// Everything needed to build a prompt for a trajectory.
pub struct Conditioning {
    pub graphs: GraphSet,
    pub objects: Option<ObjectTable>,
    pub features: Option<Box<dyn FeatureStore>>,
    pub options: PrefixOptions,
}

/// A trajectory in plain terms.
pub struct TrajectoryRef<'a> {
    pub context: &'a str,
    pub scan: &'a ScanId,
    pub path: &'a [ViewpointId],
    pub heading: f64,
    /// Target object id, when known.
    pub objid: Option<String>,
    /// Target name, when known without the object source (sampler output).
    pub obj_name: Option<String>,
}

impl<'a> TrajectoryRef<'a> {
    /// A sampled or loaded trajectory (`aigen generate`'s input); `context` names it in errors.
    pub fn of(t: &'a aigen_data::sample::Trajectory, context: &'a str) -> Self {
        TrajectoryRef {
            context,
            scan: &t.scan,
            path: &t.path,
            heading: t.heading,
            objid: t.objid.clone(),
            obj_name: t.obj_name.clone(),
        }
    }
}

impl Conditioning {
    /// Visual width of the feature store (0 without one).
    pub fn visual_width(&self) -> usize {
        self.features.as_ref().map(|f| f.dim()).unwrap_or(0)
    }

    /// The object names of a trajectory's prompt, in prompt order (see [`Setting`]).
    pub fn object_names(
        &mut self,
        t: &TrajectoryRef,
        steps: &[(ViewpointId, usize)],
    ) -> Vec<String> {
        let Some(objects) = &self.objects else {
            return Vec::new();
        };
        let goal = &t.path[t.path.len() - 1];
        let per_step: Vec<&ViewpointObject> =
            if matches!(self.options.objects, ObjectMode::PerStep | ObjectMode::Both) {
                steps
                    .iter()
                    .flat_map(|(vp, view)| objects.view_objects(t.scan, vp, *view))
                    .collect()
            } else {
                Vec::new()
            };
        let final_pano = matches!(self.options.objects, ObjectMode::Final | ObjectMode::Both);
        let mut names: Vec<String> = Vec::new();
        let ordered: Vec<&ViewpointObject> = match self.options.setting {
            Setting::KnownGoal => {
                let target = t.obj_name.clone().or_else(|| {
                    t.objid
                        .as_deref()
                        .and_then(|o| objects.object_name(t.scan, goal, o))
                        .map(display_name)
                });
                names.extend(target);
                let mut list = per_step;
                if final_pano {
                    list.extend(objects.panorama_objects(t.scan, goal));
                }
                list
            }
            // The goal is among the final panorama's objects: they go first (so the cap never
            // drops them), ordered by where they are, as a detector would report them.
            Setting::Benchmark => {
                let mut list = Vec::new();
                if final_pano {
                    let heading_bin = steps.last().map(|s| s.1 % 12).unwrap_or(0);
                    list = final_panorama_by_direction(objects, t.scan, goal, heading_bin);
                }
                list.extend(per_step);
                list
            }
        };
        for o in ordered {
            let n = o.display_name();
            if !names.contains(&n) {
                names.push(n);
            }
        }
        names.truncate(self.options.max_objects);
        names
    }

    /// The steps of a trajectory and its object names in prompt order: the part of the prompt
    /// that [`Conditioning::input`] encodes and [`Conditioning::explain`] writes out.
    fn views_and_names(&mut self, t: &TrajectoryRef) -> Result<(TrajectoryViews, Vec<String>)> {
        let graph = self.graphs.get(t.scan, t.context)?;
        let views = trajectory_views(graph, t.path, t.heading, t.context)?;
        let names = if self.options.use_objects {
            let steps: Vec<(ViewpointId, usize)> = views
                .steps
                .iter()
                .map(|s| (s.viewpoint.clone(), s.view_index))
                .collect();
            self.object_names(t, &steps)
        } else {
            Vec::new()
        };
        Ok((views, names))
    }

    /// The prompt in words (`aigen generate --explain`), exactly as [`Conditioning::input`]
    /// builds it (`id` left empty for the caller).
    pub fn explain(&mut self, t: &TrajectoryRef) -> Result<PromptExplanation> {
        let (views, objects) = self.views_and_names(t)?;
        let round = |x: f64, k: f64| (x * k).round() / k;
        Ok(PromptExplanation {
            id: String::new(),
            setting: self.options.setting.name().to_owned(),
            objects,
            steps: views
                .steps
                .iter()
                .map(|s| StepExplanation {
                    viewpoint: s.viewpoint.0.clone(),
                    view_index: s.view_index,
                    turn_deg: round(s.turn_rad.to_degrees(), 10.0),
                    elevation_deg: round(s.elevation_rad.to_degrees(), 10.0),
                    distance_m: round(s.step_length_m, 100.0),
                    level: s.level,
                })
                .collect(),
        })
    }

    /// The model input for a trajectory.
    pub fn input(
        &mut self,
        t: &TrajectoryRef,
        tokenizer: &TextTokenizer,
    ) -> Result<TrajectoryInput> {
        Ok(self.input_and_names(t, tokenizer)?.0)
    }

    /// [`Conditioning::input`] and the prompt's object names (in prompt order) it encodes:
    /// training rewrites those names (object substitution, dropout) and encodes them again.
    pub fn input_and_names(
        &mut self,
        t: &TrajectoryRef,
        tokenizer: &TextTokenizer,
    ) -> Result<(TrajectoryInput, Vec<String>)> {
        let (views, names) = self.views_and_names(t)?;
        let geometry: Vec<StepGeometry> = views
            .steps
            .iter()
            .map(|s| StepGeometry {
                turn_rad: s.turn_rad as f32,
                elevation_change_rad: s.elevation_rad as f32,
                distance_m: s.step_length_m as f32,
                level: s.level as f32,
            })
            .collect();
        let mut visual = Vec::new();
        if self.options.use_visual {
            let store = self.features.as_ref().ok_or_else(|| {
                InferError::Input("prefix.use_visual needs a feature store".into())
            })?;
            for s in &views.steps {
                let (vp, view) = (&s.viewpoint, s.view_index);
                let f = store.get(t.scan, vp)?;
                visual.extend_from_slice(f.view(view).ok_or_else(|| {
                    InferError::Input(format!(
                        "{}: features of {vp} have no view {view}",
                        t.context
                    ))
                })?);
            }
        }
        let object_tokens = if self.options.use_objects {
            let refs: Vec<&str> = names.iter().map(String::as_str).collect();
            tokenizer.object_tokens(&refs)?
        } else {
            Vec::new()
        };
        Ok((
            TrajectoryInput {
                visual,
                geometry,
                object_tokens,
            },
            names,
        ))
    }
}

/// The final viewpoint's visible objects ordered by where they are: the smallest heading offset
/// (in 30° view columns) between any view showing the object and the final heading first, then
/// the larger box, then name and id. Nothing here looks at which object is the target.
fn final_panorama_by_direction<'o>(
    objects: &'o ObjectTable,
    scan: &ScanId,
    goal: &ViewpointId,
    heading_bin: usize,
) -> Vec<&'o ViewpointObject> {
    let mut list: Vec<_> = objects
        .panorama_objects(scan, goal)
        .into_iter()
        .map(|o| {
            let (near, area) = where_seen(o, heading_bin);
            (near, area, o)
        })
        .collect();
    list.sort_by(|a, b| {
        a.0.cmp(&b.0)
            .then(b.1.total_cmp(&a.1))
            .then_with(|| a.2.name.cmp(&b.2.name))
            .then_with(|| a.2.obj_id.cmp(&b.2.obj_id))
    });
    list.into_iter().map(|(_, _, o)| o).collect()
}

/// Where a detector sees an object: the smallest heading offset (0..=6 view columns) between a
/// view showing it and the heading's column, and its largest box's area (0 without boxes).
pub fn where_seen(o: &ViewpointObject, heading_bin: usize) -> (usize, f64) {
    let offset = |v: usize| {
        let d = (v % 12 + 12 - heading_bin % 12) % 12;
        d.min(12 - d)
    };
    let near = o.views.iter().map(|&(v, _)| offset(v)).min().unwrap_or(6);
    let area = o
        .views
        .iter()
        .filter_map(|&(_, b)| b.map(|b| b[2] * b[3]))
        .fold(0.0f64, f64::max);
    (near, area)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn final_panorama_is_ordered_by_direction_then_box_size() {
        let obj = |id: &str, name: &str, views: &[(usize, f64)]| ViewpointObject {
            obj_id: id.into(),
            name: name.into(),
            views: views
                .iter()
                .map(|&(v, side)| (v, Some([0.0, 0.0, side, side])))
                .collect(),
        };
        let (scan, goal) = (ScanId::from("s"), ViewpointId::from("g"));
        let mut table = ObjectTable::default();
        table
            .insert(
                aigen_data::ids::scan_viewpoint_key(&scan, &goal),
                vec![
                    obj("1", "behind", &[(18, 400.0)]),
                    obj("2", "ahead, big", &[(12, 10.0), (30, 500.0)]),
                    obj("3", "one column right", &[(25, 300.0)]),
                    obj("4", "ahead", &[(0, 200.0)]),
                    obj("5", "left, far", &[(9, 50.0)]),
                ],
                "t",
            )
            .unwrap();
        let names: Vec<&str> = final_panorama_by_direction(&table, &scan, &goal, 0)
            .iter()
            .map(|o| o.name.as_str())
            .collect();
        // Offsets from heading column 0 (any elevation): 2 and 4 are ahead, 2 with the larger
        // box (its largest in any view); 3 is one column away, 5 three, 1 six.
        assert_eq!(
            names,
            [
                "ahead, big",
                "ahead",
                "one column right",
                "left, far",
                "behind"
            ]
        );
    }
}
