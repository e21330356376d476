"""Export formats of recordings: a registry, so that a format of one's own is a class.

``faultbed export format NAME FILES... --out DIR`` writes every recording in the
format registered as ``NAME``, or in the class a ``"module:Class"`` path names. The
built-in formats are registered here (``rosbag``, ``csv``, ``tsb_ad``: the same
writers as ``faultbed export rosbag | csv | tsb-ad``, at their default options), and
installed packages add theirs through the entry point group
``faultbed.export_formats`` or the environment variable ``FAULTBED_EXPORT_MODULES``
(:class:`faultbed.plugins.Registry`, as for Teachers and strategies).

A format of one's own subclasses :class:`RecordingFormat`: a ``suffix`` and a
``write_one(recording, path)`` that writes one recording to ``path``. The runner
checks every input and output first (a missing recording, an output already there
without ``--force``), then writes each file under a temporary name renamed into place
when complete, so an interrupted or failing export leaves no half-written file.

Examples
--------
>>> class Lines(RecordingFormat):
...     suffix = ".txt"
...     def write_one(self, recording, path):
...         path.write_text(f"{recording.n_samples} samples\\n")
>>> Lines().target_name(Path("runs/m-00.parquet"))
'm-00.txt'
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from faultbed.plugins import Registry

__all__ = [
    "FORMATS",
    "RecordingFormat",
    "check_export_format",
    "export_format",
    "format_names",
    "register_format",
]


class RecordingFormat:
    """Base of an export format written one recording at a time (module notes).

    Subclasses set ``suffix`` (the output's name is the recording's stem plus it) and
    implement :meth:`write_one`; the registered ``name`` is set by the registry.
    """

    name = ""
    suffix = ""

    def target_name(self, source: Path) -> str:
        """The output's file name for the recording at ``source``."""
        return Path(source).stem + self.suffix

    def write_one(self, recording: Any, path: Path) -> None:
        """Write ``recording`` (a :class:`~faultbed.scenarios.recording.Recording`)
        to ``path``, a temporary name the runner renames into place."""
        raise NotImplementedError

    def export(
        self,
        files: list[Path],
        out: Path,
        *,
        force: bool = False,
        quiet: bool = True,
        on_written: Callable[[Path], None] | None = None,
    ) -> list[Path]:
        """Write every recording of ``files`` into ``out``; returns the outputs."""
        from faultbed.detector.export.jobs import export_many
        from faultbed.scenarios.recording import Recording

        from faultbed.files import atomic_path

        def write(src: Path, tgt: Path) -> None:
            rec = Recording.read(src)
            with atomic_path(tgt) as tmp:
                self.write_one(rec, Path(tmp))

        return export_many(
            tuple(files),
            out,
            lambda f: Path(self.target_name(f)),
            write,
            force=force,
            quiet=quiet,
            what=self.name or type(self).__name__,
            on_written=on_written,
        )


def _check(name: str, cls: type) -> None:
    if issubclass(cls, RecordingFormat):
        if cls.write_one is RecordingFormat.write_one:
            raise ValueError(
                f"register_format: {cls.__name__} lacks write_one (a RecordingFormat "
                "writes one recording to a path)"
            )
        if not (isinstance(cls.suffix, str) and cls.suffix.startswith(".")):
            raise ValueError(
                f"register_format: {cls.__name__}.suffix must start with '.', got {cls.suffix!r}"
            )


FORMATS = Registry(
    "export format",
    "register_format",
    group="faultbed.export_formats",
    env="FAULTBED_EXPORT_MODULES",
    attr="name",
    methods=("export",),
    check=_check,
)
register_format = FORMATS.register


def format_names() -> tuple[str, ...]:
    """The registered export formats' names (built-in ones first)."""
    return FORMATS.names()


def export_format(name: str) -> Any:
    """An instance of the export format registered as ``name``, or of the class a
    ``"module:Class"`` path names.

    Raises
    ------
    ValueError
        An unknown name (listing the known ones), a path that does not import, or a
        class that is not a format (one line).
    """
    return FORMATS.resolve(name)()


def check_export_format(cls: type, folder: Path) -> None:
    """Check that an export format class keeps the contract ``faultbed export`` relies
    on, on two short recordings written into ``folder`` (created; empty):

    1. it registers (a class with ``export``; a :class:`RecordingFormat` also with
       ``write_one`` and a suffix) and builds without arguments;
    2. ``export`` returns the paths it wrote, at least one per recording, all inside
       the output folder and there;
    3. a second export into the same folder is refused with ``OSError`` and leaves
       every output as it was; with ``force`` it writes the same files again;
    4. it leaves nothing else in the output folder (no temporary file).

    Raises
    ------
    AssertionError
        Naming the rule broken (one line).
    """
    from faultbed.scenarios.mission import MissionSpec, simulate

    where = FORMATS.assert_class(cls)
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    recs = [
        simulate(MissionSpec(duration_s=2.0), seed, scenario={"name": "check"}).write(
            folder / f"check-{seed}.parquet"
        )
        for seed in (1, 2)
    ]
    out = folder / "out"
    fmt = cls()
    written = [Path(p) for p in fmt.export(recs, out, force=False, quiet=True)]
    if len(written) < len(recs) or not all(p.exists() and p.parent == out for p in written):
        raise AssertionError(f"{where}: export must return what it wrote into the folder")

    def snapshot() -> dict[str, bytes]:
        return {
            str(p.relative_to(out)): p.read_bytes() for p in sorted(out.rglob("*")) if p.is_file()
        }

    before = snapshot()
    try:
        fmt.export(recs, out, force=False, quiet=True)
    except OSError:
        pass
    else:
        raise AssertionError(f"{where}: an output already there must be refused without force")
    if snapshot() != before:
        raise AssertionError(f"{where}: a refused export changed the outputs")
    fmt.export(recs, out, force=True, quiet=True)
    again = snapshot()
    if set(again) != set(before):
        raise AssertionError(
            f"{where}: with force it wrote other files ({sorted(set(again) ^ set(before))})"
        )
    # A sidecar sharing a returned output's stem (a CSV's .meta.json) may stay.
    stems = {p.name.split(".")[0] for p in written}
    stray = sorted(q.name for q in out.iterdir() if q.name.split(".")[0] not in stems)
    if stray:
        raise AssertionError(f"{where}: left files it did not return: {stray}")


# -- the built-in formats: the writers of `faultbed export rosbag | csv | tsb-ad` ----------
@register_format("rosbag")
class RosbagFormat:
    """A ROS 2 bag folder ``<stem>/`` per recording (MCAP; needs the ``ros`` extra)."""

    def export(self, files: list[Path], out: Path, **kw: Any) -> list[Path]:
        from faultbed.detector.export.jobs import export_rosbags

        return export_rosbags(list(files), out, **kw)


@register_format("csv")
class CsvFormat:
    """``<stem>.csv`` plus ``<stem>.meta.json`` per recording."""

    def export(self, files: list[Path], out: Path, **kw: Any) -> list[Path]:
        from faultbed.detector.export.jobs import export_csvs

        return export_csvs(list(files), out, **kw)


@register_format("tsb_ad")
class TsbAdFormat:
    """TSB-AD's CSV layout, ``<stem>_tr_<N>_1st_<M>.csv`` per recording."""

    def export(self, files: list[Path], out: Path, **kw: Any) -> list[Path]:
        from faultbed.detector.export.jobs import export_tsb_ad

        return export_tsb_ad(list(files), out, **kw)
