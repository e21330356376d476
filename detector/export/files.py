"""Output files and folders that are either complete or absent.

Every export writes into a temporary name beside its target and renames it into
place at the end, so an interrupted export never leaves a file or a bag that looks
complete. An existing target is refused unless ``force`` is given; with ``force`` it
is replaced only once the new output is complete.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path


def check_inputs(paths: Sequence[Path]) -> None:
    """Refuse an empty list, a missing input or a folder, before anything is written."""
    if not paths:
        raise ValueError("no recording given")
    for p in paths:
        if not p.exists():
            raise OSError(f"{p}: no such file")
        if not p.is_file():
            raise OSError(f"{p}: not a file")


def check_targets(targets: Sequence[Path], sources: Sequence[Path], force: bool) -> None:
    """Refuse two inputs that map to one output, and existing outputs without ``force``."""
    seen: dict[Path, Path] = {}
    for target, source in zip(targets, sources, strict=True):
        if target in seen:
            raise ValueError(f"{source} and {seen[target]} would both be exported to {target}")
        seen[target] = source
        if (target.exists() or target.is_symlink()) and not force:
            raise OSError(f"{target}: already exists (use --force to replace it)")


@contextmanager
def atomic_dir(target: Path) -> Iterator[Path]:
    """Yield a not-yet-existing folder path to create and fill; move it to ``target``.

    The folder is built inside a hidden staging folder beside ``target`` under the
    same final name (a ROS 2 bag names its files after its folder). An existing
    ``target`` (allowed by the caller's ``force``) is replaced after the new one is
    complete.
    """
    try:
        stage = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent))
    except OSError as exc:
        raise OSError(f"{target}: cannot write there ({exc.strerror or exc})") from None
    built = stage / target.name
    try:
        yield built
        if not built.is_dir():
            raise OSError(f"{target}: nothing was written")
        old = None
        if target.exists() or target.is_symlink():
            old = stage / f"{target.name}.old"
            os.replace(target, old)
        try:
            os.replace(built, target)
        except OSError:
            if old is not None:  # put the previous output back rather than lose it
                os.replace(old, target)
            raise
    except BaseException as exc:
        if isinstance(exc, OSError) and not str(exc).startswith(str(target)):
            raise OSError(f"{target}: cannot write ({exc.strerror or exc})") from None
        raise
    finally:
        shutil.rmtree(stage, ignore_errors=True)
