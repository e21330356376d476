"""A content-addressed cache of pipeline stage outputs, and atomic file writes.

Each stage's outputs live in ``<root>/<stage>/<key>/`` where ``key`` is the SHA-256 of
the canonical JSON of everything the stage's result depends on: its configuration,
the keys of the stages it reads, the content hash of any input file, and
:data:`CACHE_VERSION`. Same inputs, same key, so a rerun finds the directory and
skips the work; change one input and the key changes. A stage is built in a
temporary sibling directory that is renamed into place only when the stage has
finished, so an interrupted run never leaves a half-written entry that looks done.

Examples
--------
>>> import tempfile
>>> cache = StageCache(tempfile.mkdtemp())
>>> key = cache.key("demo", {"n": 1})
>>> cache.get("demo", key) is None
True
>>> with cache.build("demo", key, {"n": 1}) as tmp:
...     _ = (tmp / "x.txt").write_text("hi")
>>> (cache.get("demo", key) / "x.txt").read_text()
'hi'
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

# Bump when a stage's output format or meaning changes, to invalidate old entries.
CACHE_VERSION = 1
MANIFEST = "faultbed-cache.json"


def canonical_json(obj: Any) -> str:
    """JSON with sorted keys and no whitespace: the same object, the same text."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=_default)


def _default(obj: Any) -> Any:
    if isinstance(obj, (np.integer, np.floating)):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (tuple, set, frozenset)):
        return sorted(obj) if isinstance(obj, (set, frozenset)) else list(obj)
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"cannot hash a {type(obj).__name__} in a cache key")


def hash_file(path: str | Path, chunk: int = 1 << 20) -> str:
    """SHA-256 hex digest of a file's bytes.

    Raises
    ------
    OSError
        Naming the file when it cannot be read.
    """
    h = hashlib.sha256()
    try:
        with open(path, "rb") as f:
            while block := f.read(chunk):
                h.update(block)
    except OSError as exc:
        raise OSError(f"{path}: cannot read ({exc.strerror or exc})") from None
    return h.hexdigest()


def hash_array(a: np.ndarray) -> str:
    """SHA-256 of an array's dtype, shape and bytes."""
    a = np.ascontiguousarray(a)
    h = hashlib.sha256(f"{a.dtype.str}{a.shape}".encode())
    h.update(a.tobytes())
    return h.hexdigest()


_HASHED_SUFFIXES = {".py", ".xml", ".toml", ".json", ".safetensors"}


def source_hash(*packages: str) -> str:
    """SHA-256 over the source files (.py, .xml, .toml) of faultbed's subpackages
    ``packages`` (``"models"`` is ``faultbed.models``) and the shipped model files
    (.json, .safetensors: the pretrained TSPulse), with the leaf modules every
    subpackage may use (``faultbed/*.py``: checks, columns, files, ...).

    Part of a stage's key, so that editing the code a stage runs (or replacing the
    weights it loads) invalidates its cached outputs. Each package is found where
    Python imports it from (a source checkout or an installed wheel lay them out
    differently); a name that is not one raises ``ValueError``.
    """
    from importlib.util import find_spec

    import faultbed

    h = hashlib.sha256()
    for p in sorted(Path(faultbed.__file__).parent.glob("*.py")):
        h.update(f"faultbed/{p.name}".encode())
        h.update(p.read_bytes())
    for pkg in sorted(packages):
        spec = find_spec(f"faultbed.{pkg}")
        if spec is None or not spec.submodule_search_locations:
            raise ValueError(f"source_hash: faultbed.{pkg} is not a faultbed subpackage")
        base = Path(next(iter(spec.submodule_search_locations)))
        files = sorted(p for p in base.rglob("*") if p.suffix in _HASHED_SUFFIXES and p.is_file())
        for p in files:
            h.update(f"{pkg}/{p.relative_to(base).as_posix()}".encode())
            h.update(p.read_bytes())
    return h.hexdigest()[:24]


class StageCache:
    """Stage outputs under ``root/<stage>/<key>/``, built atomically.

    Parameters
    ----------
    root : path
        The cache directory (created on first build).
    """

    def __init__(self, root: str | Path):
        self.root = Path(root)

    @staticmethod
    def key(stage: str, inputs: dict[str, Any]) -> str:
        """The content key of a stage: SHA-256 of its canonical inputs (24 hex chars)."""
        doc = {"stage": stage, "version": CACHE_VERSION, "inputs": inputs}
        return hashlib.sha256(canonical_json(doc).encode()).hexdigest()[:24]

    def path(self, stage: str, key: str) -> Path:
        """Where the stage's outputs live once built."""
        return self.root / stage / key

    def get(self, stage: str, key: str) -> Path | None:
        """The finished entry's directory, or None when it has not been built."""
        p = self.path(stage, key)
        return p if (p / MANIFEST).is_file() else None

    @contextmanager
    def build(self, stage: str, key: str, inputs: dict[str, Any]) -> Iterator[Path]:
        """Yield an empty temporary directory; on success it becomes the entry.

        On an exception the temporary directory is removed and nothing is cached.
        """
        final = self.path(stage, key)
        final.parent.mkdir(parents=True, exist_ok=True)
        tmp = final.parent / f".tmp-{key}-{os.getpid()}"
        if tmp.exists():
            shutil.rmtree(tmp)
        tmp.mkdir()
        try:
            yield tmp
            manifest = {"stage": stage, "key": key, "inputs": inputs, "created": time.time()}
            (tmp / MANIFEST).write_text(canonical_json(manifest))
            if final.exists():  # an older unfinished or concurrent entry
                shutil.rmtree(final)
            os.replace(tmp, final)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
