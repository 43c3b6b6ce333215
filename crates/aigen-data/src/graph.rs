//! Matterport3D connectivity graphs (and HM3D-AutoVLN's variant without `visible`) as a
//! [`NavGraph`]: the navigation graph every VLN codebase builds.
//!
//! Node = included viewpoint; edge (i, j) when `unobstructed[j]` of i and both are included,
//! required symmetric; weight = Euclidean distance between the positions
//! `(pose[3], pose[7], pose[11])`. Shortest paths by Dijkstra from every node, computed once per
//! scan on first use and cached.
//!
//! Angles follow the simulator: heading is measured clockwise from +y (camera direction
//! `(sin h, cos h)`), in `[0, 2π)`; elevation is `atan2(dz, |dxy|)`.
//!
//! # Levels
//! Matterport3D's house segmentation files (which name the levels) are not public, so a level
//! index is estimated from heights: the floor height of a viewpoint is `pose[11] - height`
//! (camera position minus camera height above the floor). Floor heights are sorted and cut into
//! runs wherever two consecutive heights differ by more than [`LEVEL_GAP_M`]; runs holding at
//! least [`LEVEL_MIN_SHARE`] of the viewpoints (and at least 2) are levels, and runs closer than
//! [`LEVEL_MIN_SEPARATION_M`] to a bigger one are merged into it. Every viewpoint (stairs
//! included) takes the level whose mean floor height is nearest. Level 0 is the lowest;
//! instructions count from 1 ("level 2" = index 1).

use crate::error::{DataError, Result};
use crate::ids::{ScanId, ViewpointId};
use crate::json::{self, Record};
use serde_json::Value;
use std::collections::{BTreeMap, BinaryHeap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// Floor heights closer than this belong to the same run when estimating levels.
pub const LEVEL_GAP_M: f64 = 0.5;
/// A run of floor heights is a level if it holds at least this share of the viewpoints.
pub const LEVEL_MIN_SHARE: f64 = 0.05;
/// Two levels must be at least this far apart; closer runs are merged.
pub const LEVEL_MIN_SEPARATION_M: f64 = 1.8;

/// One included viewpoint.
#[derive(Clone, Debug, PartialEq)]
pub struct Node {
    pub id: ViewpointId,
    /// Camera position in metres, z up.
    pub position: [f64; 3],
    /// Camera height above the floor (metres); HM3D-AutoVLN writes 1.5.
    pub height_m: f64,
    /// Estimated level index (0 = lowest).
    pub level: usize,
}

impl Node {
    pub fn floor_z(&self) -> f64 {
        self.position[2] - self.height_m
    }
}

/// The navigation graph of one scan.
#[derive(Debug)]
pub struct NavGraph {
    pub scan: ScanId,
    nodes: Vec<Node>,
    index: HashMap<ViewpointId, usize>,
    /// Sorted neighbour lists with edge lengths in metres.
    adjacency: Vec<Vec<(usize, f64)>>,
    levels: Vec<f64>,
    shortest: OnceLock<ShortestPaths>,
}

/// All-pairs shortest paths: distances and the predecessor of each target on a shortest path
/// from each source.
#[derive(Debug)]
struct ShortestPaths {
    dist: Vec<Vec<f64>>,
    prev: Vec<Vec<usize>>,
}

const NONE: usize = usize::MAX;

impl NavGraph {
    /// Reads `<dir>/<scan>_connectivity.json`.
    pub fn load(dir: &Path, scan: &ScanId) -> Result<NavGraph> {
        let path = dir.join(format!("{}_connectivity.json", scan.0));
        let value = json::read_json(&path)?;
        NavGraph::from_value(&path, scan.clone(), &value)
    }

    /// Builds the graph from a parsed connectivity list; `path` is used in errors only.
    pub fn from_value(path: &Path, scan: ScanId, value: &Value) -> Result<NavGraph> {
        let records = value.as_array().ok_or_else(|| {
            DataError::field(
                path,
                "<file>",
                "<root>",
                "expected a JSON list of viewpoints",
            )
        })?;
        let n = records.len();
        struct Raw {
            id: String,
            position: [f64; 3],
            height: f64,
            included: bool,
            unobstructed: Vec<bool>,
        }
        let mut raw = Vec::with_capacity(n);
        for (i, v) in records.iter().enumerate() {
            let id = v
                .get("image_id")
                .and_then(Value::as_str)
                .map(|s| format!("{s} (#{i})"))
                .unwrap_or_else(|| format!("#{i}"));
            let rec = Record::new(path, id, v)?;
            let image_id = rec.str("image_id")?.to_owned();
            let pose = rec.f64_array("pose")?;
            if pose.len() != 16 {
                return Err(rec.err("pose", format!("expected 16 numbers, found {}", pose.len())));
            }
            let unobstructed = rec.bool_array("unobstructed")?;
            if unobstructed.len() != n {
                return Err(rec.err(
                    "unobstructed",
                    format!(
                        "expected {n} entries (one per viewpoint), found {}",
                        unobstructed.len()
                    ),
                ));
            }
            if rec.opt("visible").is_some() {
                let visible = rec.bool_array("visible")?;
                if visible.len() != n {
                    return Err(rec.err(
                        "visible",
                        format!("expected {n} entries, found {}", visible.len()),
                    ));
                }
            }
            let height = match rec.opt("height") {
                Some(_) => rec.f64("height")?,
                None => 0.0,
            };
            raw.push(Raw {
                id: image_id,
                position: [pose[3], pose[7], pose[11]],
                height,
                included: rec.bool("included")?,
                unobstructed,
            });
        }
        let mut index = HashMap::new();
        let mut file_to_node = vec![NONE; n];
        let mut nodes = Vec::new();
        for (i, r) in raw.iter().enumerate() {
            if !r.included {
                continue;
            }
            let id = ViewpointId(r.id.clone());
            if index.insert(id.clone(), nodes.len()).is_some() {
                return Err(DataError::field(
                    path,
                    r.id.clone(),
                    "image_id",
                    "duplicate viewpoint id",
                ));
            }
            file_to_node[i] = nodes.len();
            nodes.push(Node {
                id,
                position: r.position,
                height_m: r.height,
                level: 0,
            });
        }
        let mut adjacency = vec![Vec::new(); nodes.len()];
        for (i, r) in raw.iter().enumerate() {
            let a = file_to_node[i];
            if a == NONE {
                continue;
            }
            for (j, &open) in r.unobstructed.iter().enumerate() {
                let b = file_to_node[j];
                if !open || b == NONE || a == b {
                    continue;
                }
                if !raw[j].unobstructed[i] {
                    return Err(DataError::field(
                        path,
                        r.id.clone(),
                        format!("unobstructed[{j}]"),
                        format!(
                            "edge to `{}` is not symmetric (its unobstructed[{i}] is false)",
                            raw[j].id
                        ),
                    ));
                }
                adjacency[a].push((b, distance(&nodes[a].position, &nodes[b].position)));
            }
        }
        for list in &mut adjacency {
            list.sort_by_key(|&(b, _)| b);
        }
        let (levels, assignment) =
            estimate_levels(&nodes.iter().map(Node::floor_z).collect::<Vec<_>>());
        for (node, level) in nodes.iter_mut().zip(assignment) {
            node.level = level;
        }
        Ok(NavGraph {
            scan,
            nodes,
            index,
            adjacency,
            levels,
            shortest: OnceLock::new(),
        })
    }

    pub fn nodes(&self) -> &[Node] {
        &self.nodes
    }

    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    /// Number of undirected edges.
    pub fn edge_count(&self) -> usize {
        self.adjacency.iter().map(Vec::len).sum::<usize>() / 2
    }

    /// Mean floor height (metres) of each estimated level, lowest first.
    pub fn level_heights(&self) -> &[f64] {
        &self.levels
    }

    pub fn contains(&self, vp: &ViewpointId) -> bool {
        self.index.contains_key(vp)
    }

    /// The node index of a viewpoint; `context` goes into the error (e.g. "R2R_val.json record 7").
    pub fn node_index(&self, vp: &ViewpointId, context: &str) -> Result<usize> {
        self.index
            .get(vp)
            .copied()
            .ok_or_else(|| DataError::UnknownViewpoint {
                scan: self.scan.0.clone(),
                viewpoint: vp.0.clone(),
                context: context.to_owned(),
            })
    }

    pub fn node(&self, vp: &ViewpointId, context: &str) -> Result<&Node> {
        Ok(&self.nodes[self.node_index(vp, context)?])
    }

    /// Neighbours of a viewpoint with the edge lengths (metres), by node index.
    pub fn neighbours(&self, node: usize) -> &[(usize, f64)] {
        &self.adjacency[node]
    }

    /// The length of the edge between two viewpoints, `None` when they are not adjacent.
    pub fn edge_length(&self, a: usize, b: usize) -> Option<f64> {
        self.adjacency[a]
            .binary_search_by_key(&b, |&(n, _)| n)
            .ok()
            .map(|k| self.adjacency[a][k].1)
    }

    fn shortest(&self) -> &ShortestPaths {
        self.shortest.get_or_init(|| {
            let n = self.nodes.len();
            let mut dist = vec![vec![f64::INFINITY; n]; n];
            let mut prev = vec![vec![NONE; n]; n];
            for s in 0..n {
                dijkstra(&self.adjacency, s, &mut dist[s], &mut prev[s]);
            }
            ShortestPaths { dist, prev }
        })
    }

    /// Geodesic distance (metres) over the graph; infinite when unreachable.
    pub fn distance(&self, a: usize, b: usize) -> f64 {
        self.shortest().dist[a][b]
    }

    /// Geodesic distance between viewpoint ids.
    pub fn distance_between(&self, a: &ViewpointId, b: &ViewpointId, context: &str) -> Result<f64> {
        Ok(self.distance(self.node_index(a, context)?, self.node_index(b, context)?))
    }

    /// A shortest path from `a` to `b` (both included), as node indices, `None` if unreachable.
    pub fn shortest_path(&self, a: usize, b: usize) -> Option<Vec<usize>> {
        let sp = self.shortest();
        if !sp.dist[a][b].is_finite() {
            return None;
        }
        let mut path = vec![b];
        let mut cur = b;
        while cur != a {
            cur = sp.prev[a][cur];
            path.push(cur);
        }
        path.reverse();
        Some(path)
    }

    /// Number of edges on a shortest path (by metres) from `a` to `b`.
    pub fn hops(&self, a: usize, b: usize) -> Option<usize> {
        self.shortest_path(a, b).map(|p| p.len() - 1)
    }

    /// Heading (clockwise from +y, in `[0, 2π)`) and elevation of the direction from `a` to `b`.
    pub fn heading_elevation(&self, a: usize, b: usize) -> (f64, f64) {
        heading_elevation(&self.nodes[a].position, &self.nodes[b].position)
    }

    /// Sum of edge lengths along a path of node indices; an error names the first unconnected
    /// pair (equal consecutive viewpoints count as 0 m).
    pub fn path_length(&self, path: &[usize], context: &str) -> Result<f64> {
        let mut total = 0.0;
        for w in path.windows(2) {
            if w[0] == w[1] {
                continue;
            }
            total += self
                .edge_length(w[0], w[1])
                .ok_or_else(|| DataError::NotConnected {
                    scan: self.scan.0.clone(),
                    from: self.nodes[w[0]].id.0.clone(),
                    to: self.nodes[w[1]].id.0.clone(),
                    context: context.to_owned(),
                })?;
        }
        Ok(total)
    }

    /// Node indices of a path of viewpoint ids (errors name the unknown viewpoint).
    pub fn resolve(&self, path: &[ViewpointId], context: &str) -> Result<Vec<usize>> {
        path.iter().map(|vp| self.node_index(vp, context)).collect()
    }
}

/// Euclidean distance.
pub fn distance(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// Heading in `[0, 2π)` clockwise from +y, and elevation, of the direction from `a` to `b`.
pub fn heading_elevation(a: &[f64; 3], b: &[f64; 3]) -> (f64, f64) {
    let (dx, dy, dz) = (b[0] - a[0], b[1] - a[1], b[2] - a[2]);
    let heading = dx.atan2(dy).rem_euclid(std::f64::consts::TAU);
    let elevation = dz.atan2(dx.hypot(dy));
    (heading, elevation)
}

/// Wraps an angle into `(-π, π]`.
pub fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::{PI, TAU};
    let r = (a + PI).rem_euclid(TAU) - PI;
    if r <= -PI {
        r + TAU
    } else {
        r
    }
}

#[derive(PartialEq)]
struct Item(f64, usize);
impl Eq for Item {}
impl PartialOrd for Item {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Item {
    // Min-heap on distance, ties by node index, so results never depend on hash order.
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        other
            .0
            .total_cmp(&self.0)
            .then_with(|| other.1.cmp(&self.1))
    }
}

fn dijkstra(adj: &[Vec<(usize, f64)>], source: usize, dist: &mut [f64], prev: &mut [usize]) {
    let mut heap = BinaryHeap::new();
    dist[source] = 0.0;
    heap.push(Item(0.0, source));
    while let Some(Item(d, u)) = heap.pop() {
        if d > dist[u] {
            continue;
        }
        for &(v, w) in &adj[u] {
            let nd = d + w;
            if nd < dist[v] {
                dist[v] = nd;
                prev[v] = u;
                heap.push(Item(nd, v));
            }
        }
    }
}

/// Level estimation from floor heights (see the module doc). Returns the level heights and the
/// level of each input.
pub fn estimate_levels(floor_z: &[f64]) -> (Vec<f64>, Vec<usize>) {
    if floor_z.is_empty() {
        return (Vec::new(), Vec::new());
    }
    let mut sorted: Vec<f64> = floor_z.to_vec();
    sorted.sort_by(f64::total_cmp);
    let mut runs: Vec<Vec<f64>> = vec![vec![sorted[0]]];
    for w in sorted.windows(2) {
        if w[1] - w[0] > LEVEL_GAP_M {
            runs.push(Vec::new());
        }
        runs.last_mut().expect("runs is never empty").push(w[1]);
    }
    let min_count = ((floor_z.len() as f64 * LEVEL_MIN_SHARE).ceil() as usize).max(2);
    // (mean, count) of the supported runs; if none is big enough, the biggest run is the level.
    let mut levels: Vec<(f64, usize)> = runs
        .iter()
        .filter(|r| r.len() >= min_count)
        .map(|r| (r.iter().sum::<f64>() / r.len() as f64, r.len()))
        .collect();
    if levels.is_empty() {
        let r = runs
            .iter()
            .max_by_key(|r| r.len())
            .expect("runs is never empty");
        levels.push((r.iter().sum::<f64>() / r.len() as f64, r.len()));
    }
    // Merge levels that are too close, biggest first absorbing the smaller.
    loop {
        let close = levels
            .windows(2)
            .position(|w| w[1].0 - w[0].0 < LEVEL_MIN_SEPARATION_M);
        let Some(i) = close else { break };
        let (a, b) = (levels[i], levels[i + 1]);
        let n = a.1 + b.1;
        let keep = if a.1 >= b.1 { a.0 } else { b.0 };
        levels[i] = (keep, n);
        levels.remove(i + 1);
    }
    let heights: Vec<f64> = levels.iter().map(|l| l.0).collect();
    let assignment = floor_z
        .iter()
        .map(|&z| {
            heights
                .iter()
                .enumerate()
                .min_by(|x, y| (x.1 - z).abs().total_cmp(&(y.1 - z).abs()))
                .map(|(i, _)| i)
                .unwrap_or(0)
        })
        .collect();
    (heights, assignment)
}

/// The graphs of many scans, loaded on demand from one connectivity directory and kept.
pub struct GraphSet {
    dir: PathBuf,
    graphs: BTreeMap<ScanId, NavGraph>,
}

impl GraphSet {
    pub fn new(dir: impl Into<PathBuf>) -> GraphSet {
        GraphSet {
            dir: dir.into(),
            graphs: BTreeMap::new(),
        }
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Builds a set from graphs already in memory (the demo world, tests).
    pub fn from_graphs(
        dir: impl Into<PathBuf>,
        graphs: impl IntoIterator<Item = NavGraph>,
    ) -> GraphSet {
        GraphSet {
            dir: dir.into(),
            graphs: graphs.into_iter().map(|g| (g.scan.clone(), g)).collect(),
        }
    }

    /// The scans listed by the directory's connectivity files, sorted.
    pub fn available_scans(&self) -> Result<Vec<ScanId>> {
        let entries = std::fs::read_dir(&self.dir).map_err(|source| DataError::Io {
            path: self.dir.clone(),
            source,
        })?;
        let mut scans = Vec::new();
        for e in entries {
            let e = e.map_err(|source| DataError::Io {
                path: self.dir.clone(),
                source,
            })?;
            let name = e.file_name().to_string_lossy().into_owned();
            if let Some(scan) = name.strip_suffix("_connectivity.json") {
                scans.push(ScanId(scan.to_owned()));
            }
        }
        scans.sort();
        Ok(scans)
    }

    /// The graph of a scan, loading it on first use. An unknown scan (no file) is an error
    /// naming `context`.
    pub fn get(&mut self, scan: &ScanId, context: &str) -> Result<&NavGraph> {
        if !self.graphs.contains_key(scan) {
            let file = self.dir.join(format!("{}_connectivity.json", scan.0));
            if !file.exists() {
                return Err(DataError::UnknownScan {
                    scan: scan.0.clone(),
                    context: format!("{context} (looked for {})", file.display()),
                });
            }
            let g = NavGraph::load(&self.dir, scan)?;
            self.graphs.insert(scan.clone(), g);
        }
        Ok(&self.graphs[scan])
    }

    /// SHA-256 over the connectivity files of `scans` (each scan's id and its file's digest, in
    /// sorted order): the graphs a generation job's prompts are built from.
    pub fn digest(&self, scans: &std::collections::BTreeSet<ScanId>) -> Result<String> {
        let mut text = String::new();
        for scan in scans {
            let file = self.dir.join(format!("{}_connectivity.json", scan.0));
            let digest = crate::digest::sha256_file(&file)?;
            text.push_str(&format!("{} {digest}\n", scan.0));
        }
        Ok(crate::digest::sha256_hex(text.as_bytes()))
    }

    /// Loads every scan of the directory.
    pub fn load_all(&mut self) -> Result<()> {
        for scan in self.available_scans()? {
            self.get(&scan, "connectivity directory")?;
        }
        Ok(())
    }

    pub fn loaded(&self) -> impl Iterator<Item = &NavGraph> {
        self.graphs.values()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 4-node square 0-1-2-3-0 with a diagonal 0-2 and an excluded node 4.
    fn square() -> NavGraph {
        let pos = [[0.0, 0.0], [0.0, 3.0], [4.0, 3.0], [4.0, 0.0], [9.0, 9.0]];
        let edges = [(0, 1), (1, 2), (2, 3), (3, 0), (0, 2)];
        let v: Vec<Value> = (0..5)
            .map(|i| {
                let unob: Vec<bool> = (0..5)
                    .map(|j| {
                        edges
                            .iter()
                            .any(|&(a, b)| (a, b) == (i, j) || (b, a) == (i, j))
                            || (i == 4 && j == 0)
                    })
                    .collect();
                let p = pos[i];
                serde_json::json!({"image_id": format!("v{i}"), "included": i != 4, "height": 1.5,
                    "pose": [1,0,0,p[0], 0,1,0,p[1], 0,0,1,1.5, 0,0,0,1], "unobstructed": unob})
            })
            .collect();
        NavGraph::from_value(Path::new("t.json"), ScanId::from("t"), &Value::Array(v)).unwrap()
    }

    #[test]
    fn shortest_paths_and_angles() {
        let g = square();
        assert_eq!(g.len(), 4);
        assert_eq!(g.edge_count(), 5);
        assert!((g.distance(1, 3) - 7.0).abs() < 1e-12);
        assert!((g.distance(0, 2) - 5.0).abs() < 1e-12);
        assert_eq!(g.shortest_path(0, 2).unwrap(), vec![0, 2]);
        let (h, e) = g.heading_elevation(0, 1);
        assert!(h.abs() < 1e-12 && e.abs() < 1e-12);
        let (h, _) = g.heading_elevation(0, 3);
        assert!(
            (h - std::f64::consts::FRAC_PI_2).abs() < 1e-12,
            "east is +90°: {h}"
        );
        let (h, _) = g.heading_elevation(1, 0);
        assert!((h - std::f64::consts::PI).abs() < 1e-12);
        assert!(g.path_length(&[0, 1, 1, 2], "t").unwrap() == 7.0);
        assert!(matches!(
            g.path_length(&[1, 3], "t"),
            Err(DataError::NotConnected { .. })
        ));
    }

    #[test]
    fn asymmetric_edges_are_rejected() {
        let v = serde_json::json!([
            {"image_id":"a","included":true,"pose":[1,0,0,0,0,1,0,0,0,0,1,0,0,0,0,1],"unobstructed":[false,true]},
            {"image_id":"b","included":true,"pose":[1,0,0,1,0,1,0,0,0,0,1,0,0,0,0,1],"unobstructed":[false,false]}]);
        let e = NavGraph::from_value(Path::new("x.json"), ScanId::from("x"), &v).unwrap_err();
        assert!(e.to_string().contains("not symmetric"), "{e}");
    }

    #[test]
    fn levels_from_floor_heights() {
        let mut z = vec![0.0; 20];
        z.extend([0.6, 1.2, 1.8, 2.4]); // stairs
        z.extend(vec![3.0; 20]);
        let (levels, a) = estimate_levels(&z);
        assert_eq!(levels.len(), 2);
        assert_eq!(a[0], 0);
        assert_eq!(a[21], 0);
        assert_eq!(a[23], 1);
        assert_eq!(a[30], 1);
    }

    #[test]
    fn wrap() {
        assert!(
            (wrap_angle(3.0 * std::f64::consts::PI / 2.0) + std::f64::consts::FRAC_PI_2).abs()
                < 1e-12
        );
        assert!((wrap_angle(-std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
    }
}
