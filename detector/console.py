"""What long library work tells the person running it: progress bars and notes on stderr.

stdout is kept for results (a verb's tables, the files it wrote), so that they can be
piped; everything here goes to stderr and is silenced by ``quiet`` (the verbs'
``--quiet``).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from typing import Any, TypeVar

import click

# autonotebook, not auto: the same bars, without importing asyncio (~6 MB resident,
# counted in the online process's memory budget).
from tqdm.autonotebook import tqdm

T = TypeVar("T")


def progress(
    items: Iterable[T], *, total: int | None = None, desc: str = "", quiet: bool = False
) -> Iterator[T]:
    """Wrap an iterable in a progress bar on stderr, unless ``quiet``."""
    yield from tqdm(items, total=total, desc=desc, disable=quiet, leave=False, file=None)


def progress_bar(total: int, *, desc: str = "", quiet: bool = False) -> Any:
    """A progress bar on stderr advanced by hand (``update(n)``, ``close()``)."""
    return tqdm(total=total, desc=desc, disable=quiet, leave=False)


def echo(message: str, *, quiet: bool = False) -> None:
    """Print an informational line on stderr unless ``quiet``."""
    if not quiet:
        click.echo(message, err=True)
