"""The README's Python API example runs as written and prints what it says."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _block(heading: str) -> str:
    text = (ROOT / "README.md").read_text()
    section = text.split(f"## {heading}\n", 1)[1].split("\n## ", 1)[0]
    return section.split("```python\n", 1)[1].split("```", 1)[0]


def test_the_python_api_example_runs_as_written(tmp_path: Path) -> None:
    code = _block("Python API")
    assert "import faultbed" in code
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=600
    )
    assert out.returncode == 0, out.stderr[-2000:]
    m = re.fullmatch(r"Teacher (\d\.\d\d), Student (\d\.\d\d)\n", out.stdout)
    assert m, out.stdout
    teacher, student = map(float, m.groups())
    assert 0.0 <= student <= 1.0
    # the physics-residual Teacher sees a power drain plainly (docs/teachers.md)
    assert teacher > 0.9
