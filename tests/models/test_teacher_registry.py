"""The Teacher registry: a new kind is one class and one registration."""

from __future__ import annotations

import importlib.metadata
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from faultbed.models.teacher import (
    WithoutDuplicates,
    load_teacher,
    make_teacher,
    register_teacher,
    teacher_class,
    teacher_kinds,
)
from faultbed.models.teacher import registry as reg

DOC = Path(__file__).resolve().parents[2] / "docs" / "teachers.md"
BUILTIN = ("tspulse", "pca", "ensemble", "residual")


@pytest.fixture
def fresh(monkeypatch):
    """A copy of the registry for one test, so that test kinds never leak out."""
    monkeypatch.setattr(reg.TEACHERS, "entries", dict(reg.TEACHERS.entries))
    monkeypatch.setattr(reg.TEACHERS, "plugins_loaded", reg.TEACHERS.plugins_loaded)
    return reg


def register_doc_example() -> type:
    """Run docs/teachers.md's "Adding a Teacher kind" example as written; its class."""
    text = DOC.read_text()
    section = text[text.index("## Adding a Teacher kind") :]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    namespace = {"__name__": "teachers_md_example"}
    exec(compile(code, str(DOC), "exec"), namespace)
    return namespace["ZScoreTeacher"]


def _series(seed: int, T: int = 300, C: int = 3) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.sin(np.arange(T)[:, None] / (5.0 + np.arange(C))) + 0.1 * rng.normal(size=(T, C))


def test_builtin_kinds_are_listed_without_importing_them():
    assert teacher_kinds()[:4] == BUILTIN
    # Listing names imports neither the tspulse module nor torch.
    code = (
        "import sys; from faultbed.models.teacher import teacher_kinds; k = teacher_kinds();"
        "from faultbed.models.teacher import make_teacher; make_teacher('pca', ('a', 'b'));"
        "print(k, 'torch' in sys.modules, 'faultbed.models.teacher.tspulse' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == f"{BUILTIN!r} False False"


def test_documented_teacher_is_made_fitted_saved_and_loaded(fresh, tmp_path):
    cls = register_doc_example()
    assert cls.kind == "zscore" and teacher_kinds() == (*BUILTIN, "zscore")
    assert teacher_class("zscore") is cls
    train = [_series(0), _series(1)]
    t = make_teacher("zscore", ("a", "b", "c"), floor=1e-3).fit(train, seed=0)
    assert isinstance(t, cls)
    x = _series(2)
    x[100:120, 1] += 5.0
    s = t.score(x)
    assert s.shape == (300,) and np.isfinite(s).all()
    assert s[100:120].min() > s[:100].max()  # the shifted steps stand out
    t.save(tmp_path / "z")
    back = load_teacher(tmp_path / "z")
    assert type(back) is cls and back.channels == ("a", "b", "c") and back.floor == 1e-3
    assert np.array_equal(back.score(x), s)
    # With a duplicate channel it is built on the others and wrapped, like every kind.
    w = make_teacher("zscore", ("a", "wheel.fl.torque", "c")).fit(train, seed=0)
    assert isinstance(w, WithoutDuplicates) and w.inner.channels == ("a", "c")
    w.save(tmp_path / "w")
    again = load_teacher(tmp_path / "w")
    assert isinstance(again, WithoutDuplicates) and np.array_equal(again.score(x), w.score(x))


def _one_line(exc: pytest.ExceptionInfo) -> str:
    msg = str(exc.value)
    assert "\n" not in msg
    return msg


class _Ok:
    def fit(self): ...
    def score(self): ...
    def save(self): ...
    @classmethod
    def load(cls): ...


def test_bad_registrations_are_one_line_errors(fresh):
    for bad in ("Bad-Name", "", "1abc", "a b", 3, None):
        with pytest.raises(ValueError, match="lower-case identifier") as exc:
            register_teacher(bad, _Ok)
        _one_line(exc)
    with pytest.raises(ValueError) as exc:
        register_teacher("pca", _Ok)
    assert _one_line(exc) == (
        "register_teacher: Teacher kind 'pca' is already registered by "
        "faultbed.models.teacher.pca:PCATeacher"
    )

    class NoLoad:
        def fit(self): ...
        def score(self): ...
        def save(self): ...

    with pytest.raises(ValueError, match="NoLoad lacks load") as exc:
        register_teacher("noload", NoLoad)
    _one_line(exc)

    class Other(_Ok):
        kind = "other"

    with pytest.raises(
        ValueError, match=r"^register_teacher: Other.kind is 'other', registered as 'mine'$"
    ):
        register_teacher("mine", Other)
    with pytest.raises(ValueError, match="expected a class"):
        register_teacher("mine", object())
    with pytest.raises(ValueError, match="expected 'module:Class'"):
        register_teacher("mine", "no_colon_here")
    # Nothing half-registered by the failures; the same class twice is harmless.
    assert teacher_kinds() == BUILTIN
    assert register_teacher("mine")(_Ok) is _Ok and register_teacher("mine", _Ok) is _Ok
    assert teacher_kinds() == (*BUILTIN, "mine") and _Ok.kind == "mine"

    class Another(_Ok):
        pass

    with pytest.raises(
        ValueError,
        match=r"'mine' is already registered by tests\.models\.test_teacher_registry:_Ok$",
    ):
        register_teacher("mine", Another)


def test_unknown_and_unimportable_kinds(fresh):
    with pytest.raises(ValueError) as exc:
        make_teacher("nope", ("a",))
    assert _one_line(exc) == "unknown Teacher 'nope'; choose from tspulse, pca, ensemble, residual"
    register_teacher("ghost", "no_such_module_here:Ghost")
    assert "ghost" in teacher_kinds()  # listed without importing
    with pytest.raises(ValueError, match=r"Teacher kind 'ghost': cannot import .*ModuleNotFound"):
        make_teacher("ghost", ("a",))


def test_kinds_from_the_environment_and_entry_points(fresh, tmp_path, monkeypatch):
    (tmp_path / "my_teachers_mod.py").write_text(
        "from faultbed.models.teacher import register_teacher\n"
        "class Env:\n"
        "    def fit(self): ...\n    def score(self): ...\n    def save(self): ...\n"
        "    @classmethod\n    def load(cls): ...\n"
        "register_teacher('from_env', Env)\n"
        "class Ep(Env):\n    pass\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv(reg.MODULES_VAR, " my_teachers_mod , ")
    ep = importlib.metadata.EntryPoint("from_ep", "my_teachers_mod:Ep", reg.ENTRY_POINT_GROUP)
    seen = []

    def entry_points(group):
        seen.append(group)
        return [ep]

    monkeypatch.setattr("importlib.metadata.entry_points", entry_points)
    fresh.TEACHERS.plugins_loaded = False
    assert teacher_kinds() == (*BUILTIN, "from_ep", "from_env")
    assert seen == ["faultbed.teachers"]
    assert teacher_class("from_ep").__name__ == "Ep" and teacher_class("from_ep").kind == "from_ep"
    assert teacher_class("from_env").kind == "from_env"  # a subclass gets its own kind
    # A module that cannot be imported: one line naming the variable, every time.
    monkeypatch.setattr(reg.TEACHERS, "entries", dict(reg.TEACHERS.entries))
    monkeypatch.setenv(reg.MODULES_VAR, "no_such_teacher_module")
    fresh.TEACHERS.plugins_loaded = False
    for _ in range(2):
        with pytest.raises(ValueError) as exc:
            teacher_kinds()
        assert _one_line(exc).startswith(
            "FAULTBED_TEACHER_MODULES: no_such_teacher_module: cannot import the module"
        )
    sys.modules.pop("my_teachers_mod", None)
