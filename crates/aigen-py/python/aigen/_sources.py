"""Where inputs and data files come from: paths, in-memory objects, installed pycocoevalcap."""

import importlib.util
import json
import os
from pathlib import Path


def source(value, name):
    """A file path as ``(path, None)``; any other JSON-able object as ``(name, json_text)``, so
    the Rust side parses both with the same code (dict order kept, as in a file)."""
    if isinstance(value, str) and value.lstrip()[:1] in ("[", "{") and not os.path.exists(value):
        # A str is a path; JSON text passed by mistake is said so, not echoed in an OSError.
        raise ValueError(
            f"{name}: a str is read as a file path, and this one is JSON text ({len(value)} "
            f"characters, starting {value[:30]!r}): pass the parsed object (json.loads) instead"
        )
    if isinstance(value, (str, os.PathLike)):
        return (os.fspath(value), None)
    try:
        return (name, json.dumps(value, allow_nan=False))
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name}: not a path and not JSON-serialisable: {e}") from None


def pycocoevalcap_file(*parts):
    """A file shipped inside an installed pycocoevalcap (looked up in this interpreter, not
    imported), or None."""
    spec = importlib.util.find_spec("pycocoevalcap")
    if spec is None or not spec.submodule_search_locations:
        return None
    path = Path(list(spec.submodule_search_locations)[0], *parts)
    return path if path.is_file() else None


def meteor_jar(explicit=None):
    """meteor-1.5.jar: explicit, else AIGEN_METEOR_JAR, else the installed pycocoevalcap's."""
    if explicit is not None:
        return os.fspath(explicit)
    env = os.environ.get("AIGEN_METEOR_JAR")
    if env:
        return env
    found = pycocoevalcap_file("meteor", "meteor-1.5.jar")
    return None if found is None else os.fspath(found)


def spice_jar(explicit=None):
    """spice-1.0.jar: explicit, else the installed pycocoevalcap's."""
    if explicit is not None:
        return os.fspath(explicit)
    found = pycocoevalcap_file("spice", "spice-1.0.jar")
    return None if found is None else os.fspath(found)


def data_dirs(data_root, connectivity, bboxes):
    """The connectivity directory and the object boxes, resolved as the ``aigen`` commands
    resolve ``--data-root/--connectivity/--bboxes`` (``data_root`` defaults to AIGEN_DATA)."""
    if data_root is None:
        data_root = os.environ.get("AIGEN_DATA") or None
    if connectivity is None:
        if data_root is None:
            raise ValueError(
                "no connectivity graphs: give connectivity=<dir> or data_root=<dir> (or set AIGEN_DATA)"
            )
        connectivity = Path(data_root, "Matterport3D", "connectivity")
    if not Path(connectivity).is_dir():
        raise FileNotFoundError(f"connectivity directory {os.fspath(connectivity)} does not exist")
    if bboxes is None and data_root is not None:
        default = Path(data_root, "REVERIE", "BBoxes.json")
        bboxes = default if default.exists() else None
    return os.fspath(connectivity), None if bboxes is None else os.fspath(bboxes)
