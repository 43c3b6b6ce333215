"""aigen for Python: pycocoevalcap's scorers natively (:mod:`aigen.coco`), the ``aigen eval``
report (:func:`evaluate`), navigation metrics (:mod:`aigen.nav`) and data checks
(:mod:`aigen.data`), from the Rust crates aigen-metrics and aigen-data (no libtorch, no Java)."""

import json
import os

from . import _native, _sources, coco, data, nav

__all__ = ["evaluate", "coco", "nav", "data"]

_ALL_METRICS = ("bleu", "meteor", "rouge_l", "cider_d", "spice")


def evaluate(
    refs,
    preds,
    grouping=None,
    *,
    metrics=_ALL_METRICS,
    train=None,
    meteor_jar=None,
    meteor_paraphrase=None,
    meteor_engine="native",
    spice_jar=None,
    grounding=False,
    bboxes=None,
    data_root=None,
    phrase_len=4,
    phrase_min_count=3,
):
    """The report of ``aigen eval --json`` as a dict: ``{"keys", "metrics", "diversity",
    "text"}``.

    ``refs``: an R2R/REVERIE annotation file, or ``{id: [reference, ...]}`` (a path or the
    object). ``preds``: ``[{"instr_id"|"id"|"path_id": ..., "instruction": str}]`` or
    ``{id: str}`` (a path or the object); an instruction id ``<item>_<k>`` counts for ``<item>``.
    ``grouping``: ``"path_id"`` or ``"id"`` (default: R2R by path_id, REVERIE by id). ``train``:
    training sentences for %novel (a path, or a list of strings). Each metric is
    ``{"status": "available", "corpus", "per_item", "engine"}`` or ``{"status": "unavailable",
    "reason"}`` (METEOR without its data, SPICE without its jars). Captions are tokenized as
    coco-caption does, with ``\\r``/``\\n`` as spaces. Bad input raises ``ValueError`` naming the
    file or object, the id and the field.

    ``grounding=True`` (or ``bboxes=``) adds ``"grounding"`` as ``aigen eval --grounding`` does:
    object mentions off the path, recitation (when ``train`` is an annotation file) and REVERIE
    target naming, each with the human row; ``refs`` must then be an annotation file and the
    object table is ``bboxes`` or ``<data_root>/REVERIE/BBoxes.json`` (``data_root`` defaults to
    AIGEN_DATA).

    ``"text"`` says whether the writing reads like people's, as ``aigen eval`` prints it: distinct
    outputs per item and per path, the top-20 outputs' share, the most frequent opening, repeated
    content words, unknown words, garbled copies of a prompt name and over-produced phrases, a
    ``"model"`` and a ``"human"`` row (each item's first reference against its others). Paths come
    from ``refs`` when it is an annotation file; object names (and garbled copies) need the
    grounding's object table."""
    if isinstance(metrics, str):
        metrics = metrics.split(",")
    jar = _sources.meteor_jar(meteor_jar)
    if grounding and bboxes is None:
        root = data_root if data_root is not None else (os.environ.get("AIGEN_DATA") or None)
        if root is None:
            raise ValueError(
                "grounding needs an object table: give bboxes=<BBoxes.json> or data_root=<dir> (or set AIGEN_DATA)"
            )
        bboxes = os.path.join(os.fspath(root), "REVERIE", "BBoxes.json")
    report = _native.evaluate(
        _sources.source(refs, "<refs>"),
        _sources.source(preds, "<preds>"),
        grouping,
        list(metrics),
        None if train is None else _sources.source(train, "<train>"),
        jar,
        meteor_paraphrase,
        meteor_engine,
        _sources.spice_jar(spice_jar),
        None if bboxes is None else os.fspath(bboxes),
        int(phrase_len),
        int(phrase_min_count),
    )
    return json.loads(report)
