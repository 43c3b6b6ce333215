//! HM3D-AutoVLN-style path sampling on any connectivity graphs: pick a target object, end at a
//! viewpoint from which it is visible, start some hops away, and take the shortest path.
//!
//! Each scan draws from its own random stream, seeded from the run's seed and the scan id, so a
//! scan's paths do not change when other scans are added, excluded or sampled elsewhere.
//! Paths are deduplicated on (scan, path, object).

use crate::error::Result;
use crate::graph::NavGraph;
use crate::ids::{ScanId, ViewpointId};
use crate::json::{self, Record};
use crate::objects::{display_name, ObjectSource};
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use serde_json::Value;
use std::collections::BTreeSet;
use std::path::Path;

/// An unlabelled trajectory to write an instruction for.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Trajectory {
    /// Unique id of the trajectory within its file.
    pub id: String,
    pub scan: ScanId,
    pub path: Vec<ViewpointId>,
    pub heading: f64,
    /// Target object id and name, when the trajectory leads to an object.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub objid: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub obj_name: Option<String>,
    /// Viewpoints from which the target is visible (DUET's `pos_vps`).
    pub pos_vps: Vec<ViewpointId>,
}

impl Trajectory {
    /// The trajectory of an annotated episode. `pos_vps` are the viewpoints from which the
    /// target is visible (`obj2vps`, REVERIE) when it is listed there, else the goal viewpoint.
    pub fn from_episode(
        ep: &crate::annotations::Episode,
        obj2vps: Option<&std::collections::BTreeMap<(String, String), Vec<ViewpointId>>>,
    ) -> Trajectory {
        let objid = ep.obj_id.map(|o| o.to_string());
        let pos_vps = objid
            .as_ref()
            .zip(obj2vps)
            .and_then(|(o, map)| map.get(&(ep.scan.0.clone(), o.clone())).cloned())
            .unwrap_or_else(|| vec![ep.goal().clone()]);
        Trajectory {
            id: ep.item_id.clone(),
            scan: ep.scan.clone(),
            path: ep.path.clone(),
            heading: ep.heading_rad,
            objid,
            obj_name: None,
            pos_vps,
        }
    }
}

/// Settings of the sampler.
#[derive(Clone, Debug)]
pub struct SampleConfig {
    pub seed: u64,
    /// Paths to draw per scan (fewer when the scan does not have that many distinct ones).
    pub per_scan: usize,
    /// Allowed number of edges on the path.
    pub min_hops: usize,
    pub max_hops: usize,
    /// Allowed path length in metres.
    pub min_length_m: f64,
    pub max_length_m: f64,
    /// Scans never sampled (e.g. validation scans).
    pub exclude: BTreeSet<ScanId>,
}

impl Default for SampleConfig {
    fn default() -> Self {
        SampleConfig {
            seed: 0,
            per_scan: 100,
            min_hops: 3,
            max_hops: 6,
            min_length_m: 5.0,
            max_length_m: 20.0,
            exclude: BTreeSet::new(),
        }
    }
}

fn scan_seed(seed: u64, scan: &ScanId) -> u64 {
    // FNV-1a over the scan id, mixed with the run's seed: stable across platforms and runs.
    crate::digest::fnv1a64_from(
        crate::digest::FNV1A64_OFFSET ^ seed.wrapping_mul(0x9E3779B97F4A7C15),
        scan.0.as_bytes(),
    )
}

/// Samples trajectories in one scan. Returns at most `config.per_scan` distinct paths.
pub fn sample_scan(
    graph: &NavGraph,
    objects: &dyn ObjectSource,
    config: &SampleConfig,
) -> Vec<Trajectory> {
    if config.exclude.contains(&graph.scan) || graph.is_empty() {
        return Vec::new();
    }
    let mut rng = ChaCha8Rng::seed_from_u64(scan_seed(config.seed, &graph.scan));
    // Every object visible from some viewpoint: (object id, name, viewpoints), in a fixed order.
    let mut targets: Vec<(String, String, Vec<usize>)> = Vec::new();
    {
        let mut by_obj: std::collections::BTreeMap<String, (String, Vec<usize>)> =
            Default::default();
        for (i, node) in graph.nodes().iter().enumerate() {
            for o in objects.panorama_objects(&graph.scan, &node.id) {
                by_obj
                    .entry(o.obj_id.clone())
                    .or_insert_with(|| (o.name.clone(), Vec::new()))
                    .1
                    .push(i);
            }
        }
        for (id, (name, vps)) in by_obj {
            targets.push((id, name, vps));
        }
    }
    if targets.is_empty() {
        return Vec::new();
    }
    let mut seen = BTreeSet::new();
    let mut out = Vec::new();
    let attempts = config.per_scan * 20;
    for _ in 0..attempts {
        if out.len() >= config.per_scan {
            break;
        }
        let (obj_id, name, vps) = &targets[rng.gen_range(0..targets.len())];
        let goal = vps[rng.gen_range(0..vps.len())];
        let starts: Vec<(usize, Vec<usize>)> = (0..graph.len())
            .filter_map(|s| {
                let p = graph.shortest_path(s, goal)?;
                let hops = p.len() - 1;
                let len = graph.distance(s, goal);
                ((config.min_hops..=config.max_hops).contains(&hops)
                    && len >= config.min_length_m
                    && len <= config.max_length_m)
                    .then_some((s, p))
            })
            .collect();
        let Some((_, path)) = starts.choose(&mut rng) else {
            continue;
        };
        let key = (path.clone(), obj_id.clone());
        let heading = rng.gen_range(0.0..std::f64::consts::TAU);
        if !seen.insert(key) {
            continue;
        }
        out.push(Trajectory {
            id: format!("{}_{}", graph.scan, out.len()),
            scan: graph.scan.clone(),
            path: path.iter().map(|&n| graph.nodes()[n].id.clone()).collect(),
            heading,
            objid: Some(obj_id.clone()),
            obj_name: Some(display_name(name)),
            pos_vps: vps.iter().map(|&n| graph.nodes()[n].id.clone()).collect(),
        });
    }
    out
}

/// Trajectories to describe from an annotation file (full paths needed) or a JSON-lines file
/// ([`load_trajectories_jsonl`]), told apart by their content. With `objects`, a JSON-lines
/// record whose `objid` names the target (no `obj_name` beside it) but which the table does not
/// list at the goal is an error: the file and the table disagree. With an `obj_name` the name
/// is what the prompt uses (a follower checks the id where it grounds on it).
pub fn load_trajectories(
    path: &Path,
    objects: Option<&crate::objects::ObjectTable>,
) -> Result<Vec<Trajectory>> {
    let field = |record: &str, field: &str, message: String| crate::DataError::Field {
        path: path.to_owned(),
        record: record.to_owned(),
        field: field.to_owned(),
        message,
    };
    if let json::JsonShape::Lines { .. } = json::json_shape(path)? {
        let trajectories = load_trajectories_jsonl(path)?;
        let Some(objects) = objects else {
            return Ok(trajectories);
        };
        for t in &trajectories {
            let (Some(objid), Some(goal), None) = (&t.objid, t.path.last(), &t.obj_name) else {
                continue;
            };
            if objects.object_name(&t.scan, goal, objid).is_none() {
                return Err(field(
                    &t.id,
                    "objid",
                    format!(
                        "no object `{objid}` at the path's last viewpoint `{}` of scan `{}` in the object table",
                        goal.0, t.scan.0
                    ),
                ));
            }
        }
        return Ok(trajectories);
    }
    let obj2vps = objects.map(|o| o.object_viewpoints());
    let mut out = Vec::new();
    for ep in crate::annotations::load_episodes(path)? {
        if ep.is_start_only() {
            return Err(field(
                &ep.item_id,
                "path",
                "only the start viewpoint is given (a test split?): there is no trajectory to describe".into(),
            ));
        }
        out.push(Trajectory::from_episode(&ep, obj2vps.as_ref()));
    }
    Ok(out)
}

/// Reads trajectories from a JSON-lines file in the sampler's format or HM3D-AutoVLN's
/// augmentation format (`instr_id`, `scan`, `path`, `pos_vps`, `objid`; `heading` optional).
/// Ids must be unique.
pub fn load_trajectories_jsonl(path: &Path) -> Result<Vec<Trajectory>> {
    let mut out = Vec::new();
    let mut ids = BTreeSet::new();
    for item in json::jsonl_values(path)? {
        let (line_no, value) = item?;
        let rec = Record::new(path, format!("line {line_no}"), &value)?;
        let id = rec.item_id()?;
        let rec = Record {
            id: format!("{id} (line {line_no})"),
            ..rec
        };
        let vps = rec.str_array("path")?;
        if vps.is_empty() {
            return Err(rec.err("path", "empty path"));
        }
        let pos_vps = match rec.opt("pos_vps") {
            Some(_) => rec
                .str_array("pos_vps")?
                .into_iter()
                .map(ViewpointId::from)
                .collect(),
            None => Vec::new(),
        };
        let objid = match rec.opt("objid") {
            Some(Value::String(s)) => Some(s.clone()),
            Some(Value::Number(n)) => Some(n.to_string()),
            Some(other) => {
                return Err(rec.err(
                    "objid",
                    format!("expected a string or number, found {}", json::kind(other)),
                ))
            }
            None => None,
        };
        let obj_name = match rec.opt("obj_name") {
            Some(_) => Some(rec.str("obj_name")?.to_owned()),
            None => None,
        };
        if !ids.insert(id.clone()) {
            return Err(rec.err("id", "duplicate id"));
        }
        out.push(Trajectory {
            id,
            scan: ScanId(rec.str("scan")?.to_owned()),
            path: vps.into_iter().map(ViewpointId::from).collect(),
            heading: rec.opt_heading("heading")?.unwrap_or(0.0),
            objid,
            obj_name,
            pos_vps,
        });
    }
    Ok(out)
}

/// Writes trajectories as JSON lines (atomically).
pub fn write_trajectories_jsonl(path: &Path, trajectories: &[Trajectory]) -> Result<()> {
    let mut text = String::new();
    for t in trajectories {
        text.push_str(&serde_json::to_string(t).expect("trajectories serialise"));
        text.push('\n');
    }
    json::write_atomic(path, text.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::demo::{DemoConfig, DemoWorld};

    /// Annotation files give one trajectory per record; a test split's start-only records are
    /// refused naming the record and the field.
    #[test]
    fn trajectories_load_from_annotation_files() {
        let dir = tempfile::tempdir().unwrap();
        let world = DemoWorld::generate(DemoConfig::default());
        world.write(dir.path()).unwrap();
        let root = crate::DataRoot::new(dir.path());
        let val = root.reverie_v1("val_seen");
        let t = load_trajectories(&val, Some(&world.objects)).unwrap();
        let episodes = crate::annotations::load_episodes(&val).unwrap();
        assert_eq!(t.len(), episodes.len());
        assert_eq!(t[0].path, episodes[0].path);
        let e = load_trajectories(&root.reverie_v1("test"), None)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("REVERIE_test.json: record ") && e.contains("field `path`: only the start"),
            "{e}"
        );
    }

    #[test]
    fn sampling_is_seeded_valid_and_deduplicated() {
        let world = DemoWorld::generate(DemoConfig {
            train_buildings: 2,
            unseen_buildings: 0,
            train_episodes_per_building: 1,
            val_episodes_per_building: 1,
            ..Default::default()
        });
        let graphs = world.graphs();
        let cfg = SampleConfig {
            per_scan: 30,
            min_length_m: 0.0,
            max_length_m: 100.0,
            ..Default::default()
        };
        let a = sample_scan(&graphs[0], &world.objects, &cfg);
        assert_eq!(a, sample_scan(&graphs[0], &world.objects, &cfg));
        assert!(!a.is_empty());
        let mut keys = BTreeSet::new();
        for t in &a {
            let nodes = graphs[0].resolve(&t.path, "t").unwrap();
            assert!((3..=6).contains(&(nodes.len() - 1)));
            graphs[0].path_length(&nodes, "t").unwrap();
            assert!(t.pos_vps.contains(t.path.last().unwrap()));
            assert!(keys.insert((t.path.clone(), t.objid.clone())));
        }
        let other = sample_scan(
            &graphs[0],
            &world.objects,
            &SampleConfig {
                seed: 1,
                ..cfg.clone()
            },
        );
        assert_ne!(a, other);
        let excluded = SampleConfig {
            exclude: [graphs[0].scan.clone()].into(),
            ..cfg
        };
        assert!(sample_scan(&graphs[0], &world.objects, &excluded).is_empty());

        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.jsonl");
        write_trajectories_jsonl(&p, &a).unwrap();
        assert_eq!(load_trajectories_jsonl(&p).unwrap(), a);
        std::fs::write(&p, "{\"instr_id\": \"0_3_0\", \"scan\": \"s\", \"path\": [\"a\", \"b\"], \"pos_vps\": [\"b\"], \"objid\": 3, \"instruction\": \"x\"}\n{\"instr_id\": \"0_3_0\", \"scan\": \"s\", \"path\": [\"a\"]}\n").unwrap();
        let e = load_trajectories_jsonl(&p).unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("duplicate"), "{e}");
        // Ids that cannot key an item, and headings that are not radians, name the field.
        for (field, bad, says) in [
            ("id", "\"\"", "empty"),
            ("id", "\"..\"", "path"),
            ("id", "\"a/b\"", "path"),
            ("id", "\" x\"", "blanks"),
            ("instr_id", "1.5", "integer"),
            ("heading", "1e300", "radians"),
            ("heading", "360", "radians"),
        ] {
            let id = if field == "heading" {
                "\"t\"".to_string()
            } else {
                bad.to_string()
            };
            let key = if field == "heading" { "id" } else { field };
            let heading = if field == "heading" { bad } else { "1.0" };
            std::fs::write(
                &p,
                format!("{{\"{key}\": {id}, \"scan\": \"s\", \"path\": [\"a\", \"b\"], \"heading\": {heading}}}\n"),
            )
            .unwrap();
            let e = load_trajectories_jsonl(&p).unwrap_err().to_string();
            assert!(
                e.contains(&format!("field `{field}`")) && e.contains(says),
                "{bad}: {e}"
            );
        }
    }
}
