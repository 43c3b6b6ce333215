"""aigen.coco against pycocoevalcap 1.2 itself: the same tokenized text, and the same floats
(==, not approximately), corpus and per item, for every scorer."""

import json

import numpy as np
import pytest

import cases

METRICS = ["Bleu", "Meteor", "Rouge", "Cider"]


def assert_same(reference, ours, gts_raw, res_raw):
    """Tokenizes with each side's PTBTokenizer, compares the text, then every scorer's output."""
    gts = reference["PTBTokenizer"].tokenize(gts_raw)
    res = reference["PTBTokenizer"].tokenize(res_raw)
    assert ours["PTBTokenizer"].tokenize(gts_raw) == gts
    assert ours["PTBTokenizer"].tokenize(res_raw) == res
    compared = assert_scores_same(reference, ours, gts, res)
    return gts, res, compared


def assert_scores_same(reference, ours, gts, res):
    compared = {}
    for name in METRICS:
        kwargs = {"verbose": 0} if name == "Bleu" else {}
        want = reference[name].compute_score(gts, res, **kwargs)
        got = ours[name].compute_score(gts, res, **kwargs)
        if name == "Bleu":
            assert got[0] == want[0], name
            for k in range(4):
                mismatched = [key for key, a, b in zip(gts, got[1][k], want[1][k]) if a != b]
                assert not mismatched, f"BLEU-{k + 1} differs on {mismatched[:5]}"
        else:
            assert got[0] == want[0], f"{name} corpus {got[0]!r} != {want[0]!r}"
            mismatched = [key for key, a, b in zip(gts, list(got[1]), list(want[1])) if a != b]
            assert not mismatched, f"{name} differs on {len(mismatched)} items, e.g. {mismatched[:5]}"
            assert len(got[1]) == len(want[1]) == len(gts)
        compared[name] = got
    return compared


@pytest.mark.parametrize("name", ["r2r_mixed", "reverie_perturbed", "meteor_cases"])
def test_committed_fixture_sets(reference, ours, name):
    gts_raw, res_raw = cases.fixture_set(name)
    assert_same(reference, ours, gts_raw, res_raw)


@pytest.mark.parametrize("name", sorted(cases.GOLDEN_SETS))
def test_golden_sets_live(reference, ours, data, name):
    """The human leave-one-out sets from the annotation files, through both pipelines."""
    gts_raw, res_raw = cases.golden_set(data, name)
    assert_same(reference, ours, gts_raw, res_raw)


@pytest.mark.parametrize("name", sorted(cases.GOLDEN_SETS))
def test_golden_sets_stored(ours, data, name):
    """The stored golden scores (pycocoevalcap 1.2 on the stored tokenized text; the R2R set
    was made without the protocol's `\r` rule, so its text is the toolkit's shifted one)."""
    golden = json.loads((data / "metrics_reference/pycocoevalcap_golden" / cases.GOLDEN_SETS[name][2]).read_text())
    golden = golden["coco_ptb"]
    gts = {k: v["references"] for k, v in golden["tokenized"].items()}
    res = {k: [v["candidate"]] for k, v in golden["tokenized"].items()}
    bleu, bleu_items = ours["Bleu"].compute_score(gts, res, verbose=0)
    got = {f"Bleu_{k + 1}": (bleu[k], bleu_items[k]) for k in range(4)}
    for key, name_ in [("METEOR", "Meteor"), ("ROUGE_L", "Rouge"), ("CIDEr", "Cider")]:
        got[key] = ours[name_].compute_score(gts, res)
    for metric, (corpus, per_item) in got.items():
        assert corpus == golden["corpus"][metric], metric
        wrong = [k for k, v in zip(gts, per_item) if v != golden["per_item"][k][metric]]
        assert not wrong, f"{metric} differs on {wrong[:5]}"


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_random_sets(reference, ours, seed):
    gts_raw, res_raw = cases.random_set(seed, cases.vocabulary())
    assert_same(reference, ours, gts_raw, res_raw)


@pytest.mark.parametrize("seed", [4, 5])
def test_random_sets_untokenized(reference, ours, seed):
    """Scorers on raw text (no tokenizer): case, punctuation and repeated spaces reach them."""
    gts_raw, res_raw = cases.random_set(seed, cases.vocabulary(), items=80)
    gts = {k: [c["caption"] for c in v] for k, v in gts_raw.items()}
    res = {k: [c["caption"].replace(" ", "  ", 1)] for k, v in res_raw.items() for c in v}
    assert_scores_same(reference, ours, gts, res)


def test_one_item(reference, ours):
    gts = {"a": ["walk past the sofa and stop at the door"]}
    res = {"a": ["walk past the couch and stop by the door"]}
    got = assert_scores_same(reference, ours, gts, res)
    assert got["Cider"][0] == np.float64(0.0)  # one item: every n-gram has idf 0
