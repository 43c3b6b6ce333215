"""Navigation metrics of an agent's trajectories, as ``aigen nav-eval`` computes them: TL, NE,
SR, OSR, SPL, nDTW, SDTW on R2R; TL, SR, OSR, SPL, RGS, RGSPL on REVERIE (rates as fractions)."""

import json
import os

from . import _native, _sources

__all__ = ["evaluate"]


def evaluate(split_file, predictions, data_root=None, *, connectivity=None, bboxes=None, per_item=False):
    """Scores ``predictions`` on ``split_file`` (an R2R or REVERIE annotation file) and returns
    the dict ``aigen nav-eval --json`` writes: ``{"split", "predictions", "summary"[,
    "per_item"]}``.

    ``predictions``: a result file, or the results in memory, R2R format ``[{"instr_id",
    "trajectory": [[viewpoint, heading, elevation], ...]}]`` or DUET's ``[{"instr_id",
    "trajectory": [[viewpoints], ...], "pred_objid"}]``. Graphs come from ``connectivity``
    (default ``<data_root>/Matterport3D/connectivity``), REVERIE's object boxes from ``bboxes``
    (default ``<data_root>/REVERIE/BBoxes.json``); ``data_root`` defaults to ``AIGEN_DATA``.
    Every instruction of the split needs exactly one trajectory; a teleport, an unknown or a
    missing id is a ``ValueError`` naming the item."""
    predictions = _sources.source(predictions, "<predictions>")
    connectivity, bboxes = _sources.data_dirs(data_root, connectivity, bboxes)
    report = _native.nav_evaluate(
        os.fspath(split_file),
        predictions,
        connectivity,
        bboxes,
        bool(per_item),
    )
    return json.loads(report)
