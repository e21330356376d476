"""What long library work tells the person running it: progress bars and notes on stderr.

stdout is kept for results (a verb's tables, the files it wrote), so that they can be
piped; everything here goes to stderr and is silenced by ``quiet`` (the verbs'
``--quiet``).
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from typing import TypeVar

import click
from tqdm.auto import tqdm

T = TypeVar("T")


def progress(
    items: Iterable[T], *, total: int | None = None, desc: str = "", quiet: bool = False
) -> Iterator[T]:
    """Wrap an iterable in a progress bar on stderr, unless ``quiet``."""
    yield from tqdm(items, total=total, desc=desc, disable=quiet, leave=False, file=None)


def echo(message: str, *, quiet: bool = False) -> None:
    """Print an informational line on stderr unless ``quiet``."""
    if not quiet:
        click.echo(message, err=True)
