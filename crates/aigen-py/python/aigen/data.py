"""Annotation files checked against the navigation graphs, as ``aigen data validate`` does."""

import json
import os

from . import _native, _sources

__all__ = ["validate"]


def validate(files, data_root=None, *, connectivity=None, bboxes=None):
    """Checks R2R/REVERIE annotation files (a path or a list of paths): every viewpoint exists,
    consecutive viewpoints are connected, ``distance`` equals the path length (to the published
    centimetre rounding), REVERIE targets are visible from the final viewpoint (when object
    boxes are found: ``bboxes``, else ``<data_root>/REVERIE/BBoxes.json``).

    Returns the findings, one dict per problem as ``aigen data validate --json`` prints them:
    ``{"file", "record", "field", "kind", "message"}``; an empty list when the files are clean.
    Unreadable files raise (``OSError``, or ``ValueError`` naming the record and field), and so
    does an empty list of files (``ValueError``)."""
    if isinstance(files, (str, os.PathLike)):
        files = [files]
    files = list(files)
    if not files:
        # An empty list would return "no findings" having checked nothing.
        raise ValueError("validate: no files given")
    connectivity, bboxes = _sources.data_dirs(data_root, connectivity, bboxes)
    return json.loads(_native.data_validate([os.fspath(f) for f in files], connectivity, bboxes))
