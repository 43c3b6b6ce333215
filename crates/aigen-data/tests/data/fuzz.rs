//! Property tests over every reader of this crate: random bytes, byte-level mutations and
//! JSON-level mutations of real-format files (the demo world's annotations, graphs and boxes,
//! the committed feature fixtures). The property is "an error or a value, never a panic": a
//! reader that panics on some input fails here with that input, shrunk. Bounded by the case
//! counts below (a few seconds in all on 2 cores) so the suite stays quick.

use aigen_data::annotations::{episodes_from_value, load_episodes};
use aigen_data::demo::{DemoConfig, DemoWorld};
use aigen_data::features::{open_store, OpenOptions};
use aigen_data::graph::NavGraph;
use aigen_data::objects::ObjectTable;
use aigen_data::sample::load_trajectories_jsonl;
use aigen_data::shard::{ShardDir, ShardPlan};
use aigen_data::validate::validate_episodes;
use aigen_data::GraphSet;
use aigen_testutil::fuzz::{apply, edits, json_mutation, mutate_json};
use proptest::prelude::*;
use std::path::Path;
use std::sync::OnceLock;

const CASES: u32 = 256;

fn world() -> &'static DemoWorld {
    static WORLD: OnceLock<DemoWorld> = OnceLock::new();
    WORLD.get_or_init(|| DemoWorld::generate(DemoConfig::default()))
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

proptest! {
    #![proptest_config(ProptestConfig { cases: CASES, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn annotations_never_panic(which in 0usize..4, e in edits(), m in json_mutation(), raw in proptest::collection::vec(any::<u8>(), 0..256)) {
        let w = world();
        let seeds = [&w.reverie["train"], &w.r2r["train"], &w.reverie["test"], &w.r2r["val_unseen"]];
        let seed = seeds[which].clone();
        let dir = tempfile::tempdir().unwrap();
        // Bytes: mutated text and pure noise.
        for bytes in [apply(seed.to_string().as_bytes(), &e), raw] {
            let p = write(dir.path(), "a.json", &bytes);
            let _ = load_episodes(&p);
        }
        // Structure: one field replaced or removed, then validated against the graphs.
        let mut v = seed;
        mutate_json(&mut v, &m.0, m.1);
        if let Ok(episodes) = episodes_from_value(Path::new("a.json"), &v) {
            let mut graphs = GraphSet::from_graphs("<demo>", w.graphs());
            let _ = validate_episodes("a.json", &episodes, &mut graphs, Some(&w.objects));
        }
    }

    #[test]
    fn connectivity_never_panics(scan in 0usize..3, e in edits(), m in json_mutation()) {
        let w = world();
        let (name, seed) = w.connectivity.iter().nth(scan % w.connectivity.len()).unwrap();
        let dir = tempfile::tempdir().unwrap();
        write(dir.path(), &format!("{name}_connectivity.json"), &apply(seed.to_string().as_bytes(), &e));
        let _ = NavGraph::load(dir.path(), name);
        let mut v = seed.clone();
        mutate_json(&mut v, &m.0, m.1);
        if let Ok(g) = NavGraph::from_value(Path::new("c.json"), name.clone(), &v) {
            // A graph that loads must answer queries without panicking.
            for a in 0..g.len().min(4) {
                for b in 0..g.len().min(4) {
                    let _ = (g.shortest_path(a, b), g.hops(a, b), g.distance(a, b));
                    let _ = g.heading_elevation(a, b);
                }
            }
        }
    }

    #[test]
    fn objects_and_trajectories_never_panic(e in edits(), m in json_mutation()) {
        let w = world();
        let dir = tempfile::tempdir().unwrap();
        let boxes = w.objects.to_reverie_merged_json();
        let p = write(dir.path(), "BBoxes.json", &apply(boxes.to_string().as_bytes(), &e));
        let _ = ObjectTable::load(&p);
        let mut v = boxes;
        mutate_json(&mut v, &m.0, m.1);
        let p = write(dir.path(), "BBoxes.json", v.to_string().as_bytes());
        let _ = ObjectTable::load(&p);
        let lines = "{\"id\": \"t0\", \"scan\": \"synthetic00\", \"path\": [\"a\", \"b\"], \"heading\": 0.5, \"objid\": \"3\"}\n{\"instr_id\": \"x_1\", \"scan\": \"s\", \"path\": [\"c\"], \"heading\": 1}\n";
        let p = write(dir.path(), "t.jsonl", &apply(lines.as_bytes(), &e));
        let _ = load_trajectories_jsonl(&p);
    }

    #[test]
    fn feature_files_never_panic(which in 0usize..3, e in edits()) {
        let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/features");
        let (name, ext) = [("resnet_d8.tsv", "tsv"), ("st_f32.safetensors", "safetensors"), ("duet_f32_gzip.hdf5", "hdf5")][which];
        if ext == "hdf5" && !cfg!(feature = "hdf5") {
            return Ok(());
        }
        let seed = std::fs::read(fixtures.join(name)).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let p = write(dir.path(), &format!("f.{ext}"), &apply(&seed, &e));
        if let Ok(store) = open_store(&p, &OpenOptions::default()) {
            for key in store.keys().to_vec() {
                let _ = store.get_key(&key);
            }
        }
    }

    #[test]
    fn shard_directories_never_panic(e in edits(), which in 0usize..3) {
        let dir = tempfile::tempdir().unwrap();
        let plan = ShardPlan { fingerprint: "f".into(), total_items: 5, chunk_size: 2 };
        let s = ShardDir::open(dir.path(), plan).unwrap();
        for c in s.pending(None, false).unwrap() {
            let lines: Vec<String> = s.plan().chunk_range(c).map(|i| format!("{{\"i\":{i}}}")).collect();
            s.write_chunk(c, &lines).unwrap();
        }
        let target = match which {
            0 => dir.path().join("plan.json"),
            1 => s.record_path(1),
            _ => s.chunk_path(2),
        };
        let bytes = std::fs::read(&target).unwrap();
        std::fs::write(&target, apply(&bytes, &e)).unwrap();
        if let Ok(s) = ShardDir::open_existing(dir.path()) {
            let _ = s.pending(None, false);
            let _ = s.merge(&dir.path().join("out.jsonl"));
        }
    }
}
