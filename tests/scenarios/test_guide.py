"""The guide "Prototype a new fault scenario" (docs/prototype-a-fault.md) works as written.

Its files (fenced blocks with ``title="NAME"``) are written into an empty folder, then
its shell commands (``$ ...`` lines of ``console`` blocks) and its Python examples
(``python`` blocks without a title) run there in order, as a reader would run them.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

GUIDE = Path(__file__).resolve().parents[2] / "docs" / "prototype-a-fault.md"
FENCE = re.compile(r"^```(\w+)([^\n]*)\n(.*?)^```", re.S | re.M)
BIN = Path(sys.executable).parent


def steps() -> list[tuple[str, str, str | None]]:
    """(kind, text, file name) for every block in reading order."""
    out = []
    for lang, info, body in FENCE.findall(GUIDE.read_text(encoding="utf-8")):
        title = re.search(r'title="([^"]+)"', info)
        if title:
            out.append(("file", body, title.group(1)))
        elif lang == "console":
            for line in body.splitlines():
                if line.startswith("$ "):
                    out.append(("shell", line[2:], None))
        elif lang == "python":
            out.append(("python", body, None))
    return out


def test_guide_has_every_step():
    kinds = [k for k, _, _ in steps()]
    shell = " ".join(t for k, t, _ in steps() if k == "shell")
    assert kinds.count("file") >= 3 and "python" in kinds
    for verb in (
        "scenarios validate",
        "scenarios show",
        "generate",
        "inspect",
        "plot",
        "scenarios kinds",
    ):
        assert f"faultbed {verb}" in shell, verb


def test_guide_commands_run(tmp_path):
    env = dict(os.environ)
    env["PATH"] = f"{BIN}{os.pathsep}{env.get('PATH', '')}"
    # The folder is not put on PYTHONPATH: the guide must work as a reader runs it.
    assert str(tmp_path) not in env.get("PYTHONPATH", "")
    env["MPLBACKEND"] = "Agg"
    for kind, text, name in steps():
        if kind == "file":
            (tmp_path / name).write_text(text, encoding="utf-8")
            continue
        if kind == "shell":
            words = shlex.split(text)
            assigns = {}
            while "=" in words[0] and not words[0].startswith("-"):
                key, value = words.pop(0).split("=", 1)
                assigns[key] = value
            cmd, step_env = words, {**env, **assigns}
        else:
            cmd, step_env = [sys.executable, "-c", text], env
        done = subprocess.run(
            cmd, cwd=tmp_path, env=step_env, capture_output=True, text=True, timeout=300
        )
        assert done.returncode == 0, f"{text}\n{done.stdout}\n{done.stderr}"
    # What the guide promises exists.
    rec = tmp_path / "recordings"
    assert (rec / "heavy_and_drained_seed0.parquet").is_file()
    assert (rec / "heavy_and_drained_seed0_twin.parquet").is_file()
    assert (rec / "cargo_seed3.parquet").is_file()
    assert (tmp_path / "heavy_and_drained.png").stat().st_size > 1000
