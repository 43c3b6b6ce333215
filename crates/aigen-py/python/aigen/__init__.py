"""aigen for Python: pycocoevalcap's scorers natively (:mod:`aigen.coco`), the ``aigen eval``
report (:func:`evaluate`), navigation metrics (:mod:`aigen.nav`) and data checks
(:mod:`aigen.data`), from the Rust crates aigen-metrics and aigen-data (no libtorch, no Java)."""

import json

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
):
    """The report of ``aigen eval --json`` as a dict: ``{"keys", "metrics", "diversity"}``.

    ``refs``: an R2R/REVERIE annotation file, or ``{id: [reference, ...]}`` (a path or the
    object). ``preds``: ``[{"instr_id"|"id"|"path_id": ..., "instruction": str}]`` or
    ``{id: str}`` (a path or the object); an instruction id ``<item>_<k>`` counts for ``<item>``.
    ``grouping``: ``"path_id"`` or ``"id"`` (default: R2R by path_id, REVERIE by id). ``train``:
    training sentences for %novel (a path, or a list of strings). Each metric is
    ``{"status": "available", "corpus", "per_item", "engine"}`` or ``{"status": "unavailable",
    "reason"}`` (METEOR without its data, SPICE without its jars). Captions are tokenized as
    coco-caption does, with ``\\r``/``\\n`` as spaces. Bad input raises ``ValueError`` naming the
    file or object, the id and the field."""
    if isinstance(metrics, str):
        metrics = metrics.split(",")
    jar = _sources.meteor_jar(meteor_jar)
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
    )
    return json.loads(report)
