"""aigen.evaluate, aigen.nav.evaluate and aigen.data.validate against what the `aigen`
commands write with --json: the committed fixtures (scripts/fixtures/python_pkg_fixtures.py),
and the binary itself when one is built."""

import json
import os
import tempfile

import pytest

import aigen
import cases
from aigen import data as aigen_data
from aigen import nav

EVAL_METRICS = ["bleu", "meteor", "rouge_l", "cider_d"]


def fixture(name):
    return json.loads((cases.FIXTURES / name).read_text())


def r2r_mixed():
    case = json.loads(cases.METRICS_FIXTURE.read_text())["r2r_mixed"]
    refs = {k: case["references"][k] for k in case["keys"]}
    preds = {k: case["candidates"][k] for k in case["keys"]}
    train = [r for k in case["keys"] for r in case["references"][k]]
    return refs, preds, train


def test_evaluate_in_memory_equals_the_cli_fixture():
    refs, preds, train = r2r_mixed()
    got = aigen.evaluate(refs, preds, metrics=EVAL_METRICS, train=train)
    assert got == fixture("eval_r2r_mixed.json")


def test_evaluate_files_equal_in_memory(tmp_path):
    refs, preds, train = r2r_mixed()
    for name, value in [("refs", refs), ("preds", preds), ("train", train)]:
        (tmp_path / f"{name}.json").write_text(json.dumps(value))
    got = aigen.evaluate(tmp_path / "refs.json", str(tmp_path / "preds.json"), metrics=EVAL_METRICS,
                         train=tmp_path / "train.json")
    assert got == fixture("eval_r2r_mixed.json")


def test_evaluate_live_cli(cli, tmp_path):
    if cli is None:
        pytest.skip("no aigen binary built: compared with the committed fixtures only")
    refs, preds, _ = r2r_mixed()
    (tmp_path / "refs.json").write_text(json.dumps(refs))
    (tmp_path / "preds.json").write_text(json.dumps(preds))
    out = tmp_path / "report.json"
    from aigen import _sources

    jars = ["--meteor-jar", _sources.meteor_jar(), "--spice-jar", _sources.spice_jar()]
    cli("eval", "--refs", tmp_path / "refs.json", "--preds", tmp_path / "preds.json", *jars, "--json", out)
    got = aigen.evaluate(refs, preds)  # every metric, SPICE included (unavailable: same reason)
    assert got == json.loads(out.read_text())


def test_evaluate_reverie_split(data):
    got = aigen.evaluate(data / "REVERIE/REVERIE_val_seen.json", cases.eval_predictions(data),
                         metrics=EVAL_METRICS, train=data / "REVERIE/data_v2/REVERIE_train.json")
    assert got == fixture("eval_reverie_val_seen.json")
    by_id = aigen.evaluate(data / "REVERIE/REVERIE_val_seen.json", cases.eval_predictions(data),
                           grouping="id", metrics=["bleu"])
    assert by_id["keys"] == got["keys"] and by_id["metrics"]["Bleu_4"] == got["metrics"]["Bleu_4"]
    with pytest.raises(ValueError, match="unknown grouping"):
        aigen.evaluate(data / "REVERIE/REVERIE_val_seen.json", [], grouping="scan")


def test_evaluate_grounding_equals_the_cli(data, cli, tmp_path):
    split = data / "REVERIE/REVERIE_val_seen.json"
    train = data / "REVERIE/data_v2/REVERIE_train.json"
    preds = cases.eval_predictions(data)
    got = aigen.evaluate(split, preds, metrics=["bleu"], train=train, grounding=True, data_root=data)
    g = got["grounding"]
    assert g["model"]["instructions"] == len(got["keys"]) == len(g["per_item"])
    assert 0 <= g["model"]["off_path"]["per_mention"] <= 1 and g["human"]["recitation"] is not None
    assert 0 < g["one_per_path_ceiling"] <= 1
    # bboxes= is the same as data_root's BBoxes.json; without grounding there is no such key.
    same = aigen.evaluate(split, preds, metrics=["bleu"], train=train, bboxes=data / "REVERIE/BBoxes.json")
    assert same == got
    assert "grounding" not in aigen.evaluate(split, preds, metrics=["bleu"])
    with pytest.raises(ValueError, match="annotation file"):
        aigen.evaluate({"a": ["walk"]}, {"a": "walk"}, metrics=["bleu"], bboxes=data / "REVERIE/BBoxes.json")
    if cli is not None:
        (tmp_path / "preds.json").write_text(json.dumps(preds))
        out = tmp_path / "report.json"
        cli("eval", "--refs", split, "--preds", tmp_path / "preds.json", "--metrics", "bleu", "--train", train,
            "--grounding", "--data-root", data, "--json", out)
        assert got == json.loads(out.read_text())


def test_evaluate_text_block(data):
    split = data / "REVERIE/REVERIE_val_seen.json"
    preds = cases.eval_predictions(data)
    plain = aigen.evaluate(split, preds, metrics=["bleu"])
    t = plain["text"]
    assert t["model"]["outputs"] == t["human"]["outputs"] == len(plain["keys"])
    # Paths from the annotation file; without an object table, English words only.
    assert t["paths_from_annotations"] and not t["object_names"]
    assert t["model"]["garbled"] is None and "object table" in t["garbled_unavailable"]
    assert 0 < t["human"]["distinct_per_item"] <= 1 and t["human"]["references"] > 0
    assert t["options"]["top_k"] == 20 and len(t["model"]["top_k"]) <= 20
    grounded = aigen.evaluate(split, preds, metrics=["bleu"], grounding=True, data_root=data)["text"]
    assert grounded["object_names"] and grounded["model"]["garbled"] is not None
    assert grounded["model"]["distinct_per_item"] == t["model"]["distinct_per_item"]
    # A JSON map of references: each key its own path; the human row compares first references
    # with the remaining ones (here one).
    m = aigen.evaluate({"a": ["walk left", "go left"], "b": ["walk right"]}, {"a": "walk", "b": "walk"},
                       metrics=["bleu"])["text"]
    assert not m["paths_from_annotations"] and m["model"]["distinct_per_item"] == 0.5
    assert (m["model"]["references"], m["human"]["references"]) == (3, 1)
    assert m["human"]["opening"]["text"] == "walk left"


def test_evaluate_errors():
    refs, preds, _ = r2r_mixed()
    with pytest.raises(ValueError, match="have references but no candidate"):
        aigen.evaluate(refs, {k: v for k, v in list(preds.items())[1:]}, metrics=["bleu"])
    with pytest.raises(ValueError, match="unknown metric"):
        aigen.evaluate(refs, preds, metrics=["bleu", "bertscore"])
    with pytest.raises(ValueError, match=r"<preds>: id `4332`: expected a string"):
        aigen.evaluate(refs, {**preds, "4332": 5}, metrics=["bleu"])
    with pytest.raises(FileNotFoundError):
        aigen.evaluate("/nonexistent/refs.json", preds)


def test_nav_r2r_equals_the_cli(data, cli):
    split = data / "R2R/R2R_val_unseen.json"
    results = data / "R2R/results_samples/val_unseen_shortest_agent.json"
    got = nav.evaluate(split, results, data)
    want = fixture("nav_r2r_val_unseen.json")
    assert got["summary"] == want["summary"]
    assert (got["split"], got["predictions"]) == (os.fspath(split), os.fspath(results))
    in_memory = nav.evaluate(split, json.loads(results.read_text()), data, per_item=True)
    assert in_memory["summary"] == want["summary"] and in_memory["predictions"] == "<predictions>"
    assert len(in_memory["per_item"]) == want["summary"]["items"]
    if cli is not None:
        with tempfile.TemporaryDirectory() as tmp:
            out = os.path.join(tmp, "nav.json")
            cli("nav-eval", results, "--split", split, "--data-root", data, "--per-item", "--json", out)
            with open(out) as f:
                assert nav.evaluate(split, results, data, per_item=True) == json.load(f)


def test_nav_reverie_equals_the_cli_fixture(data, cli):
    split = data / "REVERIE/REVERIE_val_seen.json"
    got = nav.evaluate(split, cases.reverie_predictions(data), data, per_item=True)
    want = fixture("nav_reverie_val_seen.json")
    assert got["summary"] == want["summary"] and got["per_item"] == want["per_item"]
    assert 0 < got["summary"]["RGS"] < got["summary"]["SR"] < 1


def test_nav_errors(data, monkeypatch):
    split = data / "R2R/R2R_val_unseen.json"
    results = json.loads((data / "R2R/results_samples/val_unseen_shortest_agent.json").read_text())
    with pytest.raises(ValueError, match=r"have no trajectory"):
        nav.evaluate(split, results[1:], data)
    teleport = [dict(r) for r in results]
    teleport[5] = {**teleport[5], "trajectory": [teleport[5]["trajectory"][0], results[900]["trajectory"][-1]]}
    with pytest.raises(ValueError, match=teleport[5]["instr_id"]):
        nav.evaluate(split, teleport, data)
    monkeypatch.delenv("AIGEN_DATA")
    with pytest.raises(ValueError, match="REVERIE split"):
        nav.evaluate(data / "REVERIE/REVERIE_val_seen.json", [], connectivity=data / "Matterport3D/connectivity")


def test_validate_equals_the_cli_fixture(data):
    files = [data / "REVERIE/data_v2/REVERIE_train.json", data / "REVERIE/data_v2/REVERIE_val_seen.json"]
    got = aigen_data.validate(files, data)
    for f in got:
        f["file"] = os.path.relpath(f["file"], data)
    assert got == fixture("validate_reverie.json") and len(got) == 36
    assert aigen_data.validate(data / "R2R/R2R_val_unseen.json", data) == []


def test_validate_reports_broken_records(data, tmp_path):
    records = json.loads((data / "R2R/R2R_val_unseen.json").read_text())[:3]
    records[1]["path"][1] = "0" * 32
    records[2]["distance"] += 1.0
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(records))
    kinds = [(f["record"], f["field"], f["kind"]) for f in aigen_data.validate([bad], data)]
    assert kinds == [
        (str(records[1]["path_id"]), "path[1]", "unknown_viewpoint"),
        (str(records[2]["path_id"]), "distance", "distance_mismatch"),
    ]
    with pytest.raises(FileNotFoundError):
        aigen_data.validate([tmp_path / "missing.json"], data)


def test_json_text_for_a_path_and_no_files_are_named():
    text = json.dumps([{"instr_id": "1_0", "trajectory": [["a", 0, 0]]}] * 50)
    with pytest.raises(ValueError, match="JSON text") as e:
        nav.evaluate("split.json", text, connectivity="/nonexistent")
    assert len(str(e.value)) < 300  # the text is not echoed
    with pytest.raises(ValueError, match="no files given"):
        aigen_data.validate([], connectivity="/nonexistent")
