"""Options and helpers shared by the verbs of the command line."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import TypeVar

import click
from tqdm.auto import tqdm

T = TypeVar("T")

quiet_option = click.option(
    "--quiet", "-q", is_flag=True, help="Print nothing but errors and the final result."
)


def progress(
    items: Iterable[T], *, total: int | None = None, desc: str = "", quiet: bool = False
) -> Iterator[T]:
    """Wrap an iterable in a progress bar on stderr, unless ``quiet``."""
    yield from tqdm(items, total=total, desc=desc, disable=quiet, leave=False, file=None)


def echo(message: str, *, quiet: bool = False) -> None:
    """Print an informational line on stderr unless ``quiet``."""
    if not quiet:
        click.echo(message, err=True)


def ensure_writable_dir(path: Path) -> Path:
    """Create ``path`` if needed and check that files can be written into it.

    Raises
    ------
    OSError
        With a message naming the directory, when it cannot be created or written.
    """
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / ".faultbed-write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise OSError(f"{path}: cannot write there ({exc.strerror or exc})") from None
    return path


def output_folder(text: str | Path, option: str = "--out") -> Path:
    """The folder named by an output option; an empty name is refused.

    An empty string would become ``Path("")``, the current directory, and scatter the
    outputs there; a user who wants that says ``.``.

    Raises
    ------
    ValueError
        When ``text`` is empty or blank.
    """
    if not str(text).strip():
        raise ValueError(f"{option}: expected a folder, got an empty name (use . for here)")
    return Path(text)
