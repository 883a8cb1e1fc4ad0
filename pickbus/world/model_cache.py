"""Compiled arena models kept on disk, so a sim starts without compiling the same model again.

Compiling the arena (:func:`pickbus.world.mjcf.build_model`) parses the Panda's 67 meshes and builds
their bounding-volume trees: about 0.85 s of CPU, every time a sim starts. A test suite starts
dozens of sims on a few seeds. :func:`cached_model` keeps each compiled model as a MuJoCo binary
(``.mjb``, ``mj_saveModel``) under ``<cache>/models/`` and loads it back (``MjModel.from_binary_path``,
about 0.07 s): the loaded model is the compiled one, byte for byte, so the physics and the renders are
those of a fresh compile (``tests/unit/test_model_cache.py`` steps both and compares).

The file's name is a SHA-256 over everything the compile reads (:func:`model_key`): MuJoCo's version,
the source of the modules that build the spec, the build's arguments (world config, layout, teams,
camera flag, timestep; every float exactly), and the path, size and modification time of every file
the compile opens (the Menagerie Panda and the block textures). Change any of them and the key
changes; nothing is ever invalidated by hand. A file that cannot be read back is compiled again and
rewritten. At most :data:`KEEP` models stay (about 40 MB each), the least recently used go first.
Writes go to a temporary file renamed into place, so sims starting together never read half a file.
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import math
import os
import tempfile
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from pickbus.assets import cache_dir

__all__ = ["cached_model", "model_key", "model_cache_dir", "KEEP"]

KEEP = 16  #: compiled models kept on disk (least recently used removed first)
_log = logging.getLogger("pickbus.world.model_cache")


def model_cache_dir() -> Path:
    """``<pickbus cache>/models`` (created on demand; see :func:`pickbus.assets.cache_dir`)."""
    d = cache_dir() / "models"
    d.mkdir(parents=True, exist_ok=True)
    return d


def _canonical(obj: Any, out: list[str]) -> None:
    """Append an exact, order-stable text form of ``obj`` (dataclasses, mappings, sequences, numpy
    arrays, numbers, strings) to ``out``; floats as their hex form, so no digit is lost."""
    if obj is None or isinstance(obj, (bool, int, str)):
        out.append(f"{type(obj).__name__}:{obj!r}")
    elif isinstance(obj, float):
        out.append(f"f:{obj.hex() if math.isfinite(obj) else repr(obj)}")
    elif isinstance(obj, np.ndarray):
        a = np.ascontiguousarray(obj)
        out.append(f"nd:{a.dtype.str}:{a.shape}:{hashlib.sha256(a.tobytes()).hexdigest()}")
    elif isinstance(obj, np.generic):
        _canonical(obj.item(), out)
    elif dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        out.append(f"dc:{type(obj).__qualname__}(")
        for f in dataclasses.fields(obj):
            out.append(f.name + "=")
            _canonical(getattr(obj, f.name), out)
        out.append(")")
    elif isinstance(obj, Mapping):
        out.append("map{")
        for k in sorted(obj, key=repr):
            _canonical(k, out)
            _canonical(obj[k], out)
        out.append("}")
    elif isinstance(obj, (tuple, list, frozenset, set)):
        items = sorted(obj, key=repr) if isinstance(obj, (set, frozenset)) else obj
        out.append(f"{type(obj).__name__}[")
        for v in items:
            _canonical(v, out)
        out.append("]")
    elif isinstance(obj, Path):
        out.append(f"path:{obj}")
    else:  # an unknown kind: refuse to guess (the caller compiles without the cache)
        raise TypeError(f"no exact form for a {type(obj).__qualname__} in a model key")


def model_key(args: Any, files: Iterable[Path], sources: Iterable[Path]) -> str:
    """Hex SHA-256 naming the model built from ``args`` (any nesting of dataclasses, mappings,
    sequences, numpy arrays and scalars), reading ``files`` (path, size, mtime), by the code in
    ``sources`` (their bytes), under this MuJoCo version. Raises TypeError for an ``args`` it cannot
    write exactly, OSError for a file it cannot stat."""
    h = hashlib.sha256()
    h.update(f"mujoco {mujoco.__version__}\n".encode())
    for src in sorted(sources):
        h.update(f"source {src.name}\n".encode())
        h.update(src.read_bytes())
    for f in sorted(set(files)):
        st = f.stat()
        h.update(f"file {f} {st.st_size} {st.st_mtime_ns}\n".encode())
    out: list[str] = []
    _canonical(args, out)
    h.update("\n".join(out).encode())
    return h.hexdigest()


def _prune(folder: Path, keep: int) -> None:
    models = sorted(folder.glob("*.mjb"), key=lambda p: p.stat().st_mtime_ns, reverse=True)
    for old in models[keep:]:
        old.unlink(missing_ok=True)


def cached_model(key: str, build: Callable[[], mujoco.MjModel], folder: Path | None = None,
                 keep: int = KEEP) -> mujoco.MjModel:
    """The model named ``key``: read from ``folder`` (default :func:`model_cache_dir`) when there,
    else ``build()`` compiled and written there. A cache that cannot be read or written is logged
    and skipped (the model is compiled): the cache only ever saves time."""
    try:
        d = folder if folder is not None else model_cache_dir()
    except OSError as e:
        _log.warning("model cache unavailable (%s): compiling", e)
        return build()
    path = d / f"{key}.mjb"
    if path.is_file():
        try:
            model = mujoco.MjModel.from_binary_path(str(path))
            os.utime(path)  # most recently used
            return model
        except Exception as e:  # a truncated or foreign file: compile and rewrite it
            _log.warning("model cache file %s unreadable (%s): compiling", path, e)
    model = build()
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{key[:16]}-", suffix=".mjb", dir=d)
        os.close(fd)
        try:
            mujoco.mj_saveModel(model, tmp, None)
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.unlink(tmp)
        _prune(d, keep)
    except OSError as e:
        _log.warning("model cache not written (%s)", e)
    return model
