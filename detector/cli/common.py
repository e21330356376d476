"""Options shared by the verbs of the command line.

Progress bars and notes are :mod:`faultbed.detector.console`; output folders are
checked by :func:`faultbed.files.ensure_writable_dir`.
"""

from __future__ import annotations

from pathlib import Path

import click

quiet_option = click.option(
    "--quiet", "-q", is_flag=True, help="Print nothing but errors and the final result."
)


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
