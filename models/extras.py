"""Optional extras: a one-line error naming the extra when its packages are missing.

``pip install faultbed`` gives everything but the TSPulse Teacher (``faultbed[tspulse]``:
torch, granite-tsfm) and Ray (``faultbed[ray]``). Code that needs an extra calls
:func:`require` first, so a missing package is one line naming the extra, never an
ImportError from deep inside.

Examples
--------
>>> require("math", extra="none", what="this example")
>>> try:
...     require("no_such_module_here", extra="demo", what="the demo")
... except MissingExtra as exc:
...     print(str(exc).split(": ")[-1])
pip install 'faultbed[demo]'
"""

from __future__ import annotations

import importlib

__all__ = ["MissingExtra", "require"]


class MissingExtra(ImportError):
    """An optional extra of faultbed is not installed (the message names it)."""


def require(*modules: str, extra: str, what: str) -> None:
    """Import ``modules``; raise :class:`MissingExtra` naming ``extra`` if one is missing.

    Parameters
    ----------
    modules : str
        Top-level modules the feature imports.
    extra : str
        The extra of the ``faultbed`` distribution that installs them.
    what : str
        The feature, as the user calls it (start of the message).
    """
    for name in modules:
        try:
            importlib.import_module(name)
        except ImportError:
            raise MissingExtra(
                f"{what} needs the optional extra {extra!r} ({name} is not installed): "
                f"pip install 'faultbed[{extra}]'"
            ) from None
