"""CHANGELOG.md states the version of every file format and schema the code writes."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _versions() -> dict[str, int]:
    from faultbed.detector.evaluation import online_checkpoints
    from faultbed.detector.evaluation.report import SCHEMA_VERSION
    from faultbed.detector.export.jobs import EXPORT_VERSION
    from faultbed.detector.online.journal import CHECKPOINT_VERSION
    from faultbed.detector.pipeline import dataset
    from faultbed.detector.pipeline.cache import CACHE_VERSION
    from faultbed.models import student
    from faultbed.models.teacher import artifact, pretrain
    from faultbed.scenarios import truth
    from faultbed.scenarios.recording_schema import FORMAT_VERSION

    return {
        "recording (Parquet)": FORMAT_VERSION,
        "`results.json` of a run": SCHEMA_VERSION,
        "dataset folder (`dataset.json`)": dataset.FORMAT_VERSION,
        "Teacher artifact (`teacher.json`)": artifact.VERSION,
        "pretrained TSPulse (`manifest.json`)": pretrain.VERSION,
        "Student (`.npz`)": student.VERSION,
        "Student export (`manifest.json`)": EXPORT_VERSION,
        "online checkpoint": CHECKPOINT_VERSION,
        "online evaluation checkpoints (`OUT/checkpoints/`)": online_checkpoints.VERSION,
        "stage cache entry": CACHE_VERSION,
        "ground truth (`<stem>.truth.json`)": truth.VERSION,
    }


def _table() -> dict[str, int]:
    text = (ROOT / "CHANGELOG.md").read_text()
    section = text.split("## Current versions", 1)[1].split("## History", 1)[0]
    rows = {}
    for line in section.splitlines():
        m = re.match(r"^\| (.+?) \| .+ \| (\d+) \|$", line)
        if m:
            rows[m.group(1)] = int(m.group(2))
    return rows


@pytest.mark.parametrize("name", list(_versions()))
def test_the_changelog_table_has_the_codes_version(name):
    table = _table()
    assert name in table, f"CHANGELOG.md has no row for {name}"
    assert table[name] == _versions()[name], f"{name}: code and CHANGELOG.md disagree"


def test_every_current_version_above_one_has_a_history_entry():
    history = (ROOT / "CHANGELOG.md").read_text().split("## History", 1)[1].replace("`", "")
    for name, v in _versions().items():
        if v > 1:
            word = name.replace("`", "").split()[0]  # "recording", "results.json", ...
            pattern = rf"\*\*{re.escape(word)} [^*\n]*\b{v}\*\* \(was {v - 1}\)"
            assert re.search(pattern, history, re.IGNORECASE), name
