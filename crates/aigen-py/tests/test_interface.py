"""aigen.coco has pycocoevalcap's shapes: the same classes and methods, the same return types
(Python floats and lists, numpy float64 and arrays, where the toolkit returns them), and
ValueError naming the id where the toolkit asserts."""

import numpy as np
import pytest

import aigen.coco as coco

GTS = {1: ["walk past the sofa and stop", "go past the couch then stop"], "b": ["turn left at the door"]}
RES = {1: ["walk past the couch and stop"], "b": ["turn right at the door"]}


def shape(value):
    """Types all the way down: what a caller can observe besides the numbers."""
    if isinstance(value, np.ndarray):
        return ("ndarray", value.dtype.str, value.shape)
    if isinstance(value, (list, tuple)):
        return (type(value).__name__, [shape(v) for v in value])
    return type(value).__name__


@pytest.mark.parametrize("name", ["Bleu", "Meteor", "Rouge", "Cider"])
def test_same_types_and_shapes(reference, ours, name):
    kwargs = {"verbose": 0} if name == "Bleu" else {}
    want = reference[name].compute_score(GTS, RES, **kwargs)
    got = ours[name].compute_score(GTS, RES, **kwargs)
    assert shape(got) == shape(want)
    assert ours[name].method() == reference[name].method()


def test_bleu_n_and_verbose_print(reference, capsys):
    from pycocoevalcap.bleu.bleu import Bleu

    for n in (1, 2, 4):
        want = Bleu(n).compute_score(GTS, RES)
        printed_want = capsys.readouterr().out
        got = coco.Bleu(n).compute_score(GTS, RES)
        assert capsys.readouterr().out == printed_want
        assert got == want and len(got[0]) == n
    with pytest.raises(ValueError):
        coco.Bleu(5)


def test_tokenizer_keeps_order_and_drops_empty_ids(reference):
    captions = {"z": [{"caption": "Go up."}], 3: [], "a": [{"caption": "Stop, now!"}, {"caption": "wait"}]}
    want = reference["PTBTokenizer"].tokenize(captions)
    got = coco.PTBTokenizer().tokenize(captions)
    assert got == want and list(got) == list(want) == ["z", "a"]


def message(fn, *args):
    with pytest.raises(ValueError) as e:
        fn(*args)
    return str(e.value)


@pytest.mark.parametrize("name", ["Bleu", "Meteor", "Rouge", "Cider"])
def test_value_errors_name_the_id(ours, name):
    score = ours[name].compute_score
    m = message(score, GTS, {1: RES[1], "c": ["x"]})
    assert "'b'" in m and "'c'" in m  # one id missing from res, one unknown
    m = message(score, {**GTS, "b": "turn left at the door"}, RES)
    assert "'b'" in m and "list" in m  # references not a list
    m = message(score, {**GTS, "b": []}, RES)
    assert "'b'" in m and "empty" in m
    m = message(score, GTS, {**RES, 1: ["one", "two"]})
    assert "id 1" in m and "exactly one" in m
    m = message(score, GTS, {**RES, 1: "walk"})
    assert "id 1" in m
    m = message(score, {**GTS, "b": ["ok", 7]}, RES)
    assert "gts['b'][1]" in m and "string" in m  # names the id and the field
    m = message(score, GTS, {**RES, "b": [None]})
    assert "res['b'][0]" in m and "NoneType" in m
    m = message(score, [("b", ["x"])], RES)
    assert "gts must be a dict" in m


def test_tokenizer_value_errors():
    tok = coco.PTBTokenizer().tokenize
    assert "captions_for_image[7][0]['caption']" in message(tok, {7: [{"caption": 3}]})
    assert "'x'" in message(tok, {"x": "not a list"})
    assert "no 'caption' field" in message(tok, {"x": [{"text": "a"}]})
    assert "captions_for_image['x'][1]" in message(tok, {"x": [{"caption": "a"}, "b"]})


def test_spice_and_meteor_say_what_is_missing(tmp_path):
    with pytest.raises(RuntimeError, match="SPICE unavailable"):
        coco.Spice(jar=tmp_path / "spice-1.0.jar")
    jar = tmp_path / "spice-1.0.jar"
    jar.write_bytes(b"")
    with pytest.raises(RuntimeError, match="stanford-corenlp-3.6.0"):
        coco.Spice(jar=jar)
    with pytest.raises(RuntimeError, match="METEOR unavailable"):
        coco.Meteor(jar=tmp_path / "meteor-1.5.jar")


def test_line_breaks_are_spaces(reference):
    got = coco.PTBTokenizer().tokenize({"a": [{"caption": "Go up\r\nthe stairs."}, {"caption": "stop"}]})
    assert got == {"a": ["go up the stairs", "stop"]}


@pytest.mark.parametrize("name", ["Bleu", "Meteor", "Rouge", "Cider"])
def test_nothing_to_score_is_an_error(ours, name):
    # pycocoevalcap returns nan (CIDEr) or (0.0, []) (METEOR) here.
    kwargs = {"verbose": 0} if name == "Bleu" else {}
    with pytest.raises(ValueError, match="nothing to score"):
        ours[name].compute_score({}, {}, **kwargs)
