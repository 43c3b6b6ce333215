//! The demo world: small SYNTHETIC buildings generated deterministically from a seed, written
//! in the real file formats (connectivity JSON, REVERIE's merged `BBoxes.json`, REVERIE- and
//! R2R-style annotation files). It is the embedded default input of `aigen quickstart` and of
//! every test that must run without `../shared`. Everything it writes says it is synthetic: scan
//! ids start with `synthetic`, records carry `"synthetic": true`, and a `README.txt` says so.
//!
//! A building has 1-3 levels 3 m apart, each a grid of 4 m rooms with a type (kitchen,
//! bathroom, ...), 1-2 viewpoints per room, doors between neighbouring rooms (a random spanning
//! tree plus extra doors), and a staircase (two intermediate viewpoints) between levels. Objects
//! are placed in rooms by room type; an object is listed at the viewpoints of its room and is
//! visible in the views whose field of view (80° x 60°) contains it. Episodes pick a target
//! object, end at its nearest viewpoint and start 3-6 hops away on the shortest path, with
//! REVERIE-style templated instructions ("Go to the bathroom on level 2 and clean the mirror")
//! and R2R-style step-by-step ones built from the path's geometry.

use crate::annotations::Dataset;
use crate::digest::fnv1a64;
use crate::error::Result;
use crate::features::write::{tsv_line, ViewGeometry};
use crate::features::{FeatureKey, ViewFeatures, VIEWS_PER_PANORAMA};
use crate::graph::{heading_elevation, wrap_angle, NavGraph};
use crate::ids::{scan_viewpoint_key, ScanId};
use crate::json::write_atomic;
use crate::objects::{ObjectSource, ObjectTable, ViewpointObject, VIEWS};
use crate::trajectory::view_angles;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde_json::{json, Value};
use std::collections::BTreeMap;
use std::path::Path;

/// Room types and the objects each may hold, with the actions instructions ask for.
const ROOMS: &[(&str, &[&str])] = &[
    (
        "kitchen",
        &["fridge", "oven", "sink", "kettle", "cutting board"],
    ),
    (
        "bathroom",
        &["mirror", "towel", "sink", "toilet", "soap dispenser"],
    ),
    (
        "bedroom",
        &["pillow", "lamp", "wardrobe", "bed", "alarm clock"],
    ),
    (
        "living room",
        &["sofa", "cushion", "tv", "coffee table", "plant"],
    ),
    (
        "office",
        &["desk", "chair", "monitor", "bookshelf", "printer"],
    ),
    (
        "dining room",
        &["dining table", "chair", "vase", "candle", "painting"],
    ),
    (
        "laundry room",
        &["washing machine", "basket", "iron", "shelf", "detergent"],
    ),
    (
        "hallway",
        &["picture", "coat rack", "umbrella stand", "rug", "mirror"],
    ),
];
const COLOURS: &[&str] = &[
    "white", "black", "red", "blue", "green", "wooden", "small", "large", "grey", "yellow",
];
const ROOM_M: f64 = 4.0;
const LEVEL_M: f64 = 3.0;
const CAMERA_M: f64 = 1.5;
/// Half of the horizontal and vertical field of view of one of the 36 views (640x480, VFOV 60°).
const HALF_HFOV: f64 = 0.6981317007977318; // 40°
const HALF_VFOV: f64 = 0.5235987755982988; // 30°

fn action(object: &str) -> &'static str {
    match object {
        "mirror" | "monitor" | "tv" | "coffee table" | "dining table" | "desk" | "sink"
        | "painting" | "picture" => "clean",
        "towel" | "pillow" | "cushion" | "kettle" | "candle" | "basket" | "iron"
        | "umbrella stand" => "bring me",
        "lamp" | "printer" | "oven" | "washing machine" => "turn off",
        "plant" => "water",
        "bed" => "make",
        "vase" | "alarm clock" | "soap dispenser" | "cutting board" | "detergent" => "pick up",
        _ => "check",
    }
}

fn ordinal(level: usize) -> &'static str {
    ["first", "second", "third", "fourth"][level.min(3)]
}

/// Settings of the demo world.
#[derive(Clone, Debug)]
pub struct DemoConfig {
    pub seed: u64,
    /// Buildings seen in training; val_seen uses other episodes of the same buildings.
    pub train_buildings: usize,
    /// Buildings only in val_unseen.
    pub unseen_buildings: usize,
    /// Episodes per building and split.
    pub train_episodes_per_building: usize,
    pub val_episodes_per_building: usize,
}

impl Default for DemoConfig {
    fn default() -> Self {
        DemoConfig {
            seed: 7,
            train_buildings: 6,
            unseen_buildings: 2,
            train_episodes_per_building: 60,
            val_episodes_per_building: 12,
        }
    }
}

struct Room {
    kind: &'static str,
    level: usize,
    cell: (usize, usize),
    viewpoints: Vec<usize>,
}

struct Building {
    scan: ScanId,
    /// image_id, position, included.
    viewpoints: Vec<(String, [f64; 3], bool)>,
    edges: Vec<(usize, usize)>,
    /// Room of each viewpoint (`None` for stairs and the excluded viewpoint).
    room_of: Vec<Option<usize>>,
    rooms: Vec<Room>,
    levels: usize,
}

/// A generated demo world: the files it writes, kept as JSON values.
pub struct DemoWorld {
    pub config: DemoConfig,
    /// Connectivity JSON of each scan.
    pub connectivity: BTreeMap<ScanId, Value>,
    pub objects: ObjectTable,
    /// REVERIE-style splits (`train`, `val_seen`, `val_unseen`, `test`).
    pub reverie: BTreeMap<String, Value>,
    /// R2R-style splits over the same paths.
    pub r2r: BTreeMap<String, Value>,
    /// The room type of each viewpoint in a room (`<scan>_<viewpoint>`; stairs have none).
    pub room_types: BTreeMap<String, &'static str>,
}

impl DemoWorld {
    pub fn generate(config: DemoConfig) -> DemoWorld {
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
        let total = config.train_buildings + config.unseen_buildings;
        let mut connectivity = BTreeMap::new();
        let mut objects = ObjectTable::default();
        let mut reverie: BTreeMap<String, Vec<Value>> = BTreeMap::new();
        let mut r2r: BTreeMap<String, Vec<Value>> = BTreeMap::new();
        let mut path_id = 0u64;
        let mut room_types = BTreeMap::new();
        for b in 0..total {
            let building = build(&mut rng, b);
            for (i, (id, _, _)) in building.viewpoints.iter().enumerate() {
                if let Some(r) = building.room_of[i] {
                    let vp = crate::ids::ViewpointId(id.clone());
                    room_types.insert(
                        scan_viewpoint_key(&building.scan, &vp),
                        building.rooms[r].kind,
                    );
                }
            }
            let conn = connectivity_json(&building);
            let graph = NavGraph::from_value(Path::new("<demo>"), building.scan.clone(), &conn)
                .expect("the demo generator writes valid connectivity");
            let placed = place_objects(&mut rng, &building, &mut objects);
            let seen = b < config.train_buildings;
            let plan: Vec<(&str, usize)> = if seen {
                vec![
                    ("train", config.train_episodes_per_building),
                    ("val_seen", config.val_episodes_per_building),
                ]
            } else {
                vec![
                    ("val_unseen", config.val_episodes_per_building),
                    ("test", config.val_episodes_per_building / 2),
                ]
            };
            for (split, count) in plan {
                for _ in 0..count {
                    let Some(ep) = episode(&mut rng, &building, &graph, &placed, &objects, path_id)
                    else {
                        continue;
                    };
                    path_id += 1;
                    let mut rev = ep.reverie;
                    let mut r = ep.r2r;
                    if split == "test" {
                        for rec in [&mut rev, &mut r] {
                            let start = rec["path"][0].clone();
                            rec["path"] = json!([start]);
                            if let Value::Object(m) = rec {
                                m.remove("distance");
                                m.remove("objId");
                                m.remove("path_id");
                            }
                        }
                        rev["id"] = json!(path_id.to_string());
                        r["path_id"] = json!(path_id);
                    }
                    reverie.entry(split.to_owned()).or_default().push(rev);
                    r2r.entry(split.to_owned()).or_default().push(r);
                }
            }
            connectivity.insert(building.scan.clone(), conn);
        }
        DemoWorld {
            config,
            connectivity,
            objects,
            reverie: reverie
                .into_iter()
                .map(|(k, v)| (k, Value::Array(v)))
                .collect(),
            r2r: r2r.into_iter().map(|(k, v)| (k, Value::Array(v))).collect(),
            room_types,
        }
    }

    /// The navigation graphs, built from the connectivity JSON.
    pub fn graphs(&self) -> Vec<NavGraph> {
        self.connectivity
            .iter()
            .map(|(scan, v)| {
                NavGraph::from_value(Path::new("<demo>"), scan.clone(), v)
                    .expect("valid demo graph")
            })
            .collect()
    }

    /// Writes the world in the layout of `../shared/data`:
    /// `Matterport3D/connectivity/`, `REVERIE/` (and `REVERIE/data_v2/`), `R2R/`, plus
    /// `README.txt`.
    pub fn write(&self, dir: &Path) -> Result<()> {
        let root = crate::layout::DataRoot::new(dir);
        let conn_dir = root.connectivity();
        for (scan, v) in &self.connectivity {
            write_atomic(
                &conn_dir.join(format!("{scan}_connectivity.json")),
                v.to_string().as_bytes(),
            )?;
        }
        let scans: Vec<&str> = self.connectivity.keys().map(ScanId::as_str).collect();
        write_atomic(
            &conn_dir.join("scans.txt"),
            format!("{}\n", scans.join("\n")).as_bytes(),
        )?;
        write_atomic(
            &root.reverie_boxes(),
            self.objects.to_reverie_merged_json().to_string().as_bytes(),
        )?;
        // Both REVERIE layouts of the real data: the v1 files and `data_v2/`, which is what
        // `--dataset reverie` trains on (the demo's splits are the same in both).
        for (split, v) in &self.reverie {
            for path in [root.reverie_v1(split), root.split(Dataset::Reverie, split)] {
                write_atomic(&path, pretty(v).as_bytes())?;
            }
        }
        for (split, v) in &self.r2r {
            write_atomic(&root.split(Dataset::R2r, split), pretty(v).as_bytes())?;
        }
        let readme = format!(
            "SYNTHETIC DATA. This directory is aigen's demo world, generated with seed {}: \
             {} synthetic buildings, not Matterport3D scans. File formats follow R2R, REVERIE and \
             Matterport3D connectivity; every record is marked \"synthetic\": true.\n",
            self.config.seed,
            self.connectivity.len()
        );
        write_atomic(&dir.join("README.txt"), readme.as_bytes())
    }

    /// SYNTHETIC image features that carry what each view shows, so that readers of image
    /// features (a speaker or critic with `prefix.use_visual`) can be tried and tested on the
    /// demo world, which has no images: view `v` of a viewpoint is the code of the room type
    /// it stands in (as a CNN's features tell a kitchen from a bathroom) plus the sum, over
    /// the objects visible in `v`, of the code of the object's name, plus noise of a tenth of
    /// a code. Codes are fixed random vectors of about unit length, one per name across
    /// buildings. Every graph node gets 36 views, in graph order.
    pub fn content_features(&self, dim: usize) -> Vec<(FeatureKey, ViewFeatures)> {
        // Uniform on [-a, a] with a = sqrt(3 / dim): unit length in expectation.
        let a = (3.0 / dim as f64).sqrt() as f32;
        let noise_a = 0.1 * a;
        let code = |name: &str| -> Vec<f32> {
            let mut rng = ChaCha8Rng::seed_from_u64(self.config.seed ^ fnv1a64(name.as_bytes()));
            (0..dim).map(|_| rng.gen_range(-a..=a)).collect()
        };
        let mut codes: BTreeMap<String, Vec<f32>> = BTreeMap::new();
        let mut out = Vec::new();
        for g in self.graphs() {
            for node in g.nodes() {
                let key = FeatureKey::new(g.scan.clone(), node.id.clone());
                let spelled = key.to_string();
                let seen = self.objects.panorama_objects(&g.scan, &node.id);
                let mut noise =
                    ChaCha8Rng::seed_from_u64(self.config.seed ^ fnv1a64(spelled.as_bytes()));
                let room = self
                    .room_types
                    .get(&spelled)
                    .map(|kind| code(&format!("room: {kind}")));
                let mut data = Vec::with_capacity(VIEWS_PER_PANORAMA * dim);
                for view in 0..VIEWS_PER_PANORAMA {
                    let mut f: Vec<f32> = (0..dim)
                        .map(|_| noise.gen_range(-noise_a..=noise_a))
                        .collect();
                    for (x, y) in f.iter_mut().zip(room.iter().flatten()) {
                        *x += y;
                    }
                    for o in seen.iter().filter(|o| o.visible_in(view)) {
                        let name = o.display_name().to_lowercase();
                        let c = codes.entry(name.clone()).or_insert_with(|| code(&name));
                        for (x, y) in f.iter_mut().zip(c.iter()) {
                            *x += y;
                        }
                    }
                    data.extend(f);
                }
                let features = ViewFeatures::new(dim, data).expect("36 x dim values");
                out.push((key, features));
            }
        }
        out
    }

    /// Writes [`DemoWorld::content_features`] as a feature TSV (the R2R ResNet layout).
    pub fn write_content_features(&self, path: &Path, dim: usize) -> Result<()> {
        let mut text = String::new();
        for (key, f) in self.content_features(dim) {
            text.push_str(&tsv_line(&key, &ViewGeometry::MATTERPORT, &f));
            text.push('\n');
        }
        write_atomic(path, text.as_bytes())
    }
}

fn pretty(v: &Value) -> String {
    serde_json::to_string_pretty(v).expect("JSON values serialise")
}

fn hex_id(rng: &mut ChaCha8Rng) -> String {
    (0..16)
        .map(|_| format!("{:02x}", rng.gen::<u8>()))
        .collect()
}

fn build(rng: &mut ChaCha8Rng, index: usize) -> Building {
    let levels = rng.gen_range(1..=3usize);
    let (w, h) = (rng.gen_range(2..=3usize), rng.gen_range(2..=3usize));
    let stairs_cell = (0, 0);
    let mut rooms = Vec::new();
    let mut viewpoints: Vec<(String, [f64; 3], bool)> = Vec::new();
    let mut room_of = Vec::new();
    let mut edges = Vec::new();
    for level in 0..levels {
        let mut kinds: Vec<&'static str> = ROOMS.iter().map(|r| r.0).collect();
        kinds.shuffle(rng);
        let mut k = 0;
        for x in 0..w {
            for y in 0..h {
                let kind = if levels > 1 && (x, y) == stairs_cell {
                    "hallway"
                } else {
                    k += 1;
                    kinds[(k - 1) % kinds.len()]
                };
                let n = rng.gen_range(1..=2usize);
                let mut vps = Vec::new();
                for _ in 0..n {
                    let p = [
                        x as f64 * ROOM_M + rng.gen_range(0.8..3.2),
                        y as f64 * ROOM_M + rng.gen_range(0.8..3.2),
                        level as f64 * LEVEL_M + CAMERA_M,
                    ];
                    vps.push(viewpoints.len());
                    room_of.push(Some(rooms.len()));
                    viewpoints.push((hex_id(rng), round3(p), true));
                }
                for i in 0..vps.len() {
                    for j in i + 1..vps.len() {
                        edges.push((vps[i], vps[j]));
                    }
                }
                rooms.push(Room {
                    kind,
                    level,
                    cell: (x, y),
                    viewpoints: vps,
                });
            }
        }
        // Doors: a random spanning tree over the grid, then extra doors.
        let cells: Vec<usize> = (0..rooms.len())
            .filter(|&r| rooms[r].level == level)
            .collect();
        let adjacent =
            |a: &Room, b: &Room| a.cell.0.abs_diff(b.cell.0) + a.cell.1.abs_diff(b.cell.1) == 1;
        let mut in_tree = vec![cells[rng.gen_range(0..cells.len())]];
        while in_tree.len() < cells.len() {
            let mut frontier: Vec<(usize, usize)> = Vec::new();
            for &a in &in_tree {
                for &b in &cells {
                    if !in_tree.contains(&b) && adjacent(&rooms[a], &rooms[b]) {
                        frontier.push((a, b));
                    }
                }
            }
            let (a, b) = frontier[rng.gen_range(0..frontier.len())];
            edges.push(closest_pair(&rooms[a], &rooms[b], &viewpoints));
            in_tree.push(b);
        }
        for (i, &a) in cells.iter().enumerate() {
            for &b in &cells[i + 1..] {
                let pair = closest_pair(&rooms[a], &rooms[b], &viewpoints);
                if adjacent(&rooms[a], &rooms[b]) && !edges.contains(&pair) && rng.gen_bool(0.3) {
                    edges.push(pair);
                }
            }
        }
    }
    // Staircases: two intermediate viewpoints between the stairs cells of consecutive levels.
    for level in 0..levels.saturating_sub(1) {
        let find = |l: usize| {
            rooms
                .iter()
                .find(|r| r.level == l && r.cell == stairs_cell)
                .map(|r| r.viewpoints[0])
        };
        let (Some(lower), Some(upper)) = (find(level), find(level + 1)) else {
            continue;
        };
        let (a, b) = (viewpoints[lower].1, viewpoints[upper].1);
        let mut prev = lower;
        for t in [1.0 / 3.0, 2.0 / 3.0] {
            let p = [
                a[0] + (b[0] - a[0]) * t + 1.0,
                a[1] + (b[1] - a[1]) * t,
                a[2] + (b[2] - a[2]) * t,
            ];
            viewpoints.push((hex_id(rng), round3(p), true));
            room_of.push(None);
            edges.push((prev, viewpoints.len() - 1));
            prev = viewpoints.len() - 1;
        }
        edges.push((prev, upper));
    }
    // One excluded viewpoint, as real scans have, with no edges.
    viewpoints.push((hex_id(rng), [-5.0, -5.0, CAMERA_M], false));
    room_of.push(None);
    Building {
        scan: ScanId(format!("synthetic{index:02}")),
        viewpoints,
        edges,
        room_of,
        rooms,
        levels,
    }
}

fn round3(p: [f64; 3]) -> [f64; 3] {
    p.map(|x| (x * 1000.0).round() / 1000.0)
}

fn closest_pair(a: &Room, b: &Room, vps: &[(String, [f64; 3], bool)]) -> (usize, usize) {
    let mut best = (a.viewpoints[0], b.viewpoints[0], f64::INFINITY);
    for &i in &a.viewpoints {
        for &j in &b.viewpoints {
            let d = crate::graph::distance(&vps[i].1, &vps[j].1);
            if d < best.2 {
                best = (i, j, d);
            }
        }
    }
    (best.0.min(best.1), best.0.max(best.1))
}

fn connectivity_json(b: &Building) -> Value {
    let n = b.viewpoints.len();
    let mut unobstructed = vec![vec![false; n]; n];
    for &(i, j) in &b.edges {
        unobstructed[i][j] = true;
        unobstructed[j][i] = true;
    }
    let records: Vec<Value> = b
        .viewpoints
        .iter()
        .enumerate()
        .map(|(i, (id, p, included))| {
            // Visible = same level as a rough stand-in for line of sight.
            let visible: Vec<bool> = (0..n)
                .map(|j| i != j && (b.viewpoints[j].1[2] - p[2]).abs() < 1.0)
                .collect();
            json!({
                "image_id": id,
                "pose": [1.0, 0.0, 0.0, p[0], 0.0, 1.0, 0.0, p[1], 0.0, 0.0, 1.0, p[2], 0.0, 0.0, 0.0, 1.0],
                "included": included,
                "visible": visible,
                "unobstructed": unobstructed[i],
                "height": CAMERA_M,
            })
        })
        .collect();
    Value::Array(records)
}

struct Placed {
    obj_id: u64,
    name: &'static str,
    colour: &'static str,
    room: usize,
}

fn place_objects(rng: &mut ChaCha8Rng, b: &Building, table: &mut ObjectTable) -> Vec<Placed> {
    let mut placed = Vec::new();
    let mut per_vp: BTreeMap<usize, Vec<ViewpointObject>> = BTreeMap::new();
    let mut next_id = 1u64;
    for (r, room) in b.rooms.iter().enumerate() {
        let pool = ROOMS
            .iter()
            .find(|x| x.0 == room.kind)
            .map(|x| x.1)
            .unwrap_or(&[]);
        let mut names: Vec<&'static str> = pool.to_vec();
        names.shuffle(rng);
        for name in names.into_iter().take(rng.gen_range(2..=4)) {
            let (x, y) = room.cell;
            let pos = [
                x as f64 * ROOM_M + rng.gen_range(0.2..3.8),
                y as f64 * ROOM_M + rng.gen_range(0.2..3.8),
                room.level as f64 * LEVEL_M + rng.gen_range(0.3..2.0),
            ];
            let obj_id = next_id;
            next_id += 1;
            for &v in &room.viewpoints {
                let cam = b.viewpoints[v].1;
                let views = visible_views(&cam, &pos);
                per_vp.entry(v).or_default().push(ViewpointObject {
                    obj_id: obj_id.to_string(),
                    name: name.into(),
                    views,
                });
            }
            placed.push(Placed {
                obj_id,
                name,
                colour: COLOURS[rng.gen_range(0..COLOURS.len())],
                room: r,
            });
        }
    }
    for (i, (id, _, included)) in b.viewpoints.iter().enumerate() {
        if !included {
            continue;
        }
        let objects = per_vp.remove(&i).unwrap_or_default();
        table
            .insert(
                scan_viewpoint_key(&b.scan, &id.as_str().into()),
                objects,
                "demo world",
            )
            .expect("demo viewpoint ids are unique");
    }
    placed
}

/// The views (with a box) in which a point is inside the field of view.
fn visible_views(cam: &[f64; 3], obj: &[f64; 3]) -> Vec<(usize, Option<[f64; 4]>)> {
    let (h, e) = heading_elevation(cam, obj);
    let dist = crate::graph::distance(cam, obj).max(0.5);
    let mut out = Vec::new();
    for ix in 0..VIEWS {
        let (vh, ve) = view_angles(ix);
        let dh = wrap_angle(h - vh);
        let de = e - ve;
        if dh.abs() < HALF_HFOV && de.abs() < HALF_VFOV {
            let cx = 320.0 + 320.0 * dh.tan() / HALF_HFOV.tan();
            let cy = 240.0 - 240.0 * de.tan() / HALF_VFOV.tan();
            let size = (220.0 / dist).clamp(12.0, 300.0);
            let x0 = (cx - size / 2.0).clamp(0.0, 639.0).round();
            let y0 = (cy - size / 2.0).clamp(0.0, 479.0).round();
            let w = (size.min(640.0 - x0)).round().max(1.0);
            let hh = (size.min(480.0 - y0)).round().max(1.0);
            out.push((ix, Some([x0, y0, w, hh])));
        }
    }
    out
}

struct DemoEpisode {
    reverie: Value,
    r2r: Value,
}

fn episode(
    rng: &mut ChaCha8Rng,
    b: &Building,
    g: &NavGraph,
    placed: &[Placed],
    objects: &ObjectTable,
    path_id: u64,
) -> Option<DemoEpisode> {
    for _ in 0..50 {
        let target = &placed[rng.gen_range(0..placed.len())];
        let room = &b.rooms[target.room];
        // End where the target is visible in some view (a very close object can be outside all).
        let target_id = target.obj_id.to_string();
        let visible_from: Vec<usize> = room
            .viewpoints
            .iter()
            .copied()
            .filter(|&v| {
                let vp = b.viewpoints[v].0.as_str().into();
                objects
                    .panorama_objects(&b.scan, &vp)
                    .iter()
                    .any(|o| o.obj_id == target_id)
            })
            .collect();
        let Some(&goal_vp) = visible_from.choose(rng) else {
            continue;
        };
        let goal = g
            .node_index(&b.viewpoints[goal_vp].0.as_str().into(), "demo")
            .ok()?;
        let starts: Vec<usize> = (0..g.len())
            .filter(|&s| g.hops(s, goal).is_some_and(|h| (3..=6).contains(&h)))
            .collect();
        let Some(&start) = starts.choose(rng) else {
            continue;
        };
        let nodes = g.shortest_path(start, goal)?;
        let path: Vec<String> = nodes.iter().map(|&n| g.nodes()[n].id.0.clone()).collect();
        let heading = (rng.gen_range(0.0..std::f64::consts::TAU) * 1000.0).round() / 1000.0;
        let distance = (g.path_length(&nodes, "demo").ok()? * 100.0).round() / 100.0;
        let level = room.level;
        let multi = b.levels > 1;
        let obj = if rng.gen_bool(0.5) {
            format!("{} {}", target.colour, target.name)
        } else {
            target.name.to_owned()
        };
        let act = action(target.name);
        let on_level = if multi {
            format!(" on level {}", level + 1)
        } else {
            String::new()
        };
        let on_floor = if multi {
            format!(" on the {} floor", ordinal(level))
        } else {
            String::new()
        };
        let mut reverie_instr = vec![
            format!("Go to the {}{on_level} and {act} the {obj}", room.kind),
            capitalise(&format!("{act} the {obj} in the {}{on_floor}", room.kind)),
            format!("Please {act} the {} in the {}", target.name, room.kind),
        ];
        reverie_instr.shuffle(rng);
        reverie_instr.truncate(rng.gen_range(2..=3));
        let r2r_instr: Vec<String> = (0..3)
            .map(|v| step_instruction(rng, b, g, &nodes, heading, target.name, v))
            .collect();
        let obj_id = target.obj_id;
        let reverie = json!({
            "id": format!("{path_id}_{obj_id}"), "path_id": path_id, "objId": obj_id, "scan": b.scan.0,
            "path": path, "heading": heading, "distance": distance, "instructions": reverie_instr, "synthetic": true,
        });
        let r2r = json!({
            "path_id": path_id, "scan": b.scan.0, "path": path, "heading": heading, "distance": distance,
            "instructions": r2r_instr, "synthetic": true,
        });
        return Some(DemoEpisode { reverie, r2r });
    }
    None
}

fn capitalise(s: &str) -> String {
    let mut c = s.chars();
    c.next()
        .map(|f| f.to_uppercase().chain(c).collect())
        .unwrap_or_default()
}

/// An R2R-style instruction from the path's turns, rooms and stairs.
fn step_instruction(
    rng: &mut ChaCha8Rng,
    b: &Building,
    g: &NavGraph,
    nodes: &[usize],
    start_heading: f64,
    target: &str,
    variant: usize,
) -> String {
    let room_name = |n: usize| -> Option<&str> {
        let id = &g.nodes()[n].id.0;
        let i = b.viewpoints.iter().position(|v| &v.0 == id)?;
        b.room_of[i].map(|r| b.rooms[r].kind)
    };
    let mut parts = Vec::new();
    let mut heading = start_heading;
    let mut last_room = room_name(nodes[0]);
    for w in nodes.windows(2) {
        let (h, _) = g.heading_elevation(w[0], w[1]);
        let turn = wrap_angle(h - heading).to_degrees();
        heading = h;
        let dz = g.nodes()[w[1]].floor_z() - g.nodes()[w[0]].floor_z();
        let room = room_name(w[1]);
        let verb = if dz > 0.5 {
            "go up the stairs".to_owned()
        } else if dz < -0.5 {
            "go down the stairs".to_owned()
        } else {
            let dir = match turn {
                t if t.abs() < 30.0 => {
                    ["walk straight", "go forward", "continue straight"][variant % 3]
                }
                t if t.abs() > 150.0 => "turn around",
                t if t > 0.0 => ["turn right", "go right", "make a right"][variant % 3],
                _ => ["turn left", "go left", "make a left"][variant % 3],
            };
            match (room, room != last_room) {
                (Some(r), true) => format!("{dir} into the {r}"),
                _ => dir.to_owned(),
            }
        };
        if parts.last() != Some(&verb) {
            parts.push(verb);
        }
        last_room = room;
    }
    let stop = ["stop next to the", "wait by the", "stop in front of the"]
        [(variant + rng.gen_range(0..3)) % 3];
    parts.push(format!("{stop} {target}"));
    let text = parts.join(", then ");
    format!("{}. ", capitalise(&text))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small() -> DemoConfig {
        DemoConfig {
            train_buildings: 2,
            unseen_buildings: 1,
            train_episodes_per_building: 5,
            val_episodes_per_building: 2,
            ..Default::default()
        }
    }

    #[test]
    fn same_seed_same_world() {
        let cfg = small();
        let a = DemoWorld::generate(cfg.clone());
        let b = DemoWorld::generate(cfg.clone());
        assert_eq!(a.reverie, b.reverie);
        assert_eq!(a.connectivity, b.connectivity);
        let c = DemoWorld::generate(DemoConfig { seed: 8, ..cfg });
        assert_ne!(a.reverie, c.reverie);
    }

    /// The content features carry the room and the visible objects: two views of one
    /// viewpoint differ by the codes of the objects one of them shows, and views in rooms of
    /// one type resemble each other more than views in rooms of different types.
    #[test]
    fn content_features_show_rooms_and_objects() {
        let cfg = small();
        let world = DemoWorld::generate(cfg.clone());
        let dim = 64;
        let features = world.content_features(dim);
        let nodes: usize = world.graphs().iter().map(|g| g.nodes().len()).sum();
        assert_eq!(features.len(), nodes);
        assert_eq!(
            features,
            DemoWorld::generate(cfg).content_features(dim),
            "same seed, same features"
        );
        let dot = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f32>();
        let mean = |f: &ViewFeatures| -> Vec<f32> {
            let mut m = vec![0.0; dim];
            for v in 0..VIEWS_PER_PANORAMA {
                for (x, y) in m.iter_mut().zip(f.view(v).unwrap()) {
                    *x += y / VIEWS_PER_PANORAMA as f32;
                }
            }
            m
        };
        let (mut same, mut other) = (Vec::new(), Vec::new());
        for (i, (ka, fa)) in features.iter().enumerate() {
            let Some(ra) = world.room_types.get(&ka.to_string()) else {
                continue;
            };
            for (kb, fb) in &features[i + 1..] {
                let Some(rb) = world.room_types.get(&kb.to_string()) else {
                    continue;
                };
                let s = dot(&mean(fa), &mean(fb));
                if ra == rb { &mut same } else { &mut other }.push(s);
            }
        }
        let avg = |v: &[f32]| v.iter().sum::<f32>() / v.len() as f32;
        assert!(
            avg(&same) > avg(&other) + 0.5,
            "same room type {} vs other {}",
            avg(&same),
            avg(&other)
        );
        // A view showing one object and a view of the same viewpoint showing none differ by
        // about one code's length (the object's code, plus noise).
        let mut checked = 0;
        for (key, f) in &features {
            let seen = world.objects.panorama_objects(&key.scan, &key.viewpoint);
            for o in &seen {
                let shows = |v: usize| seen.iter().filter(|p| p.visible_in(v)).count();
                let with = (0..VIEWS_PER_PANORAMA).find(|&v| o.visible_in(v) && shows(v) == 1);
                let without = (0..VIEWS_PER_PANORAMA).find(|&v| shows(v) == 0);
                let (Some(a), Some(b)) = (with, without) else {
                    continue;
                };
                let diff: Vec<f32> = f
                    .view(a)
                    .unwrap()
                    .iter()
                    .zip(f.view(b).unwrap())
                    .map(|(x, y)| x - y)
                    .collect();
                let len = dot(&diff, &diff).sqrt();
                assert!(
                    (0.8..1.2).contains(&len),
                    "{key} views {a}-{b}: length {len}"
                );
                checked += 1;
            }
        }
        assert!(checked > 10, "only {checked} object views checked");
    }
}
