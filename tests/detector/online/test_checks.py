"""check_strategy passes every registered strategy and catches each broken rule."""

from __future__ import annotations

import numpy as np
import pytest
from faultbed.detector.online.checks import check_strategy
from faultbed.detector.online.strategies import (
    STRATEGIES,
    Strategy,
    UncertaintyFeedback,
    make_strategy,
    register_strategy,
    strategy_names,
)

OPTIONS = dict(tau=0.01, p=0.02, ratio=4.0, half_life=300, budget=0.02, window=500)


@pytest.mark.parametrize("name", strategy_names())
def test_every_registered_strategy_keeps_the_contract(name):
    check_strategy(STRATEGIES.get(name), **OPTIONS)


class EveryNth(Strategy):
    """A correct user strategy: ask every n-th scored step (a counter as its state)."""

    name = "every_nth"

    def __init__(self, n: int = 47):
        self.n, self.t = int(n), 0

    def wants(self, uncertainty):
        self.t += 1
        return self.t % self.n == 0

    def wants_block(self, uncertainty):
        return (self.t + 1 + np.arange(len(uncertainty))) % self.n == 0

    def advance(self, n):
        self.t += n

    def get_state(self):
        return {"name": self.name, "t": self.t}

    def set_state(self, state):
        super().set_state(state)
        self.t = state["t"]


class BlockForgetsAdvance(EveryNth):
    name = "block_forgets"

    def advance(self, n):
        pass


_SHARED = np.random.default_rng()  # one generator for every instance: hidden state


class GlobalRandom(UncertaintyFeedback):
    name = "global_random"

    def wants(self, uncertainty):
        return bool(_SHARED.random() < 0.01)

    def wants_block(self, uncertainty):
        return _SHARED.random(len(uncertainty)) < 0.01


class ForgetsState(EveryNth):
    name = "forgets_state"

    def get_state(self):
        return {"name": self.name}

    def set_state(self, state):
        Strategy.set_state(self, state)


class TakesAnyState(EveryNth):
    name = "takes_any_state"

    def set_state(self, state):
        self.t = state["t"]


class BadDescribe(EveryNth):
    name = "bad_describe"

    def describe(self):
        return {"strategy": "something_else"}


def test_a_correct_user_strategy_passes():
    check_strategy(EveryNth, n=37)


@pytest.mark.parametrize(
    ("cls", "needle"),
    [
        (BlockForgetsAdvance, "decisions in blocks of 1 differ from single steps"),
        (GlobalRandom, "two instances from the same options decide differently"),
        (ForgetsState, "a restored state does not continue"),
        (TakesAnyState, "took the state of another strategy"),
        (BadDescribe, "describe()['strategy'] must be its name"),
    ],
)
def test_each_broken_rule_is_named(cls, needle):
    with pytest.raises(AssertionError) as err:
        check_strategy(cls)
    assert needle in str(err.value) and cls.__qualname__ in str(err.value)


def test_a_class_without_the_methods_is_refused():
    class Bare:
        name = "bare"

        def wants(self, u):
            return False

    with pytest.raises(AssertionError, match="lacks wants_block"):
        check_strategy(Bare)


def test_user_strategies_by_registration_and_by_module_path(tmp_path, monkeypatch):
    monkeypatch.setattr(STRATEGIES, "entries", dict(STRATEGIES.entries))
    register_strategy("every_nth", EveryNth)
    assert "every_nth" in strategy_names()
    s = make_strategy("every_nth", n=3, tau=0.5, p=0.1)  # options it does not name: ignored
    assert [s.wants(0.0) for _ in range(6)] == [False, False, True] * 2
    (tmp_path / "my_strategies.py").write_text(
        "from tests.detector.online.test_checks import EveryNth\n"
        "class Fifth(EveryNth):\n    name = 'fifth'\n"
        "    def __init__(self, tau=0.0):\n        super().__init__(5)\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    s = make_strategy("my_strategies:Fifth", tau=1.0)
    assert type(s).__name__ == "Fifth" and sum(s.wants(0.0) for _ in range(10)) == 2
    with pytest.raises(ValueError, match=r"^unknown feedback strategy 'nope' \(expected one of"):
        make_strategy("nope")
    with pytest.raises(ValueError, match=r"cannot import no_such_mod:X \(ModuleNotFoundError"):
        make_strategy("no_such_mod:X")
    with pytest.raises(ValueError, match="register_strategy: name must be a lower-case"):
        register_strategy("Bad Name", EveryNth)


def test_strategies_from_an_entry_point_and_the_environment(tmp_path, monkeypatch):
    import importlib.metadata

    monkeypatch.setattr(STRATEGIES, "entries", dict(STRATEGIES.entries))
    monkeypatch.setattr(STRATEGIES, "plugins_loaded", False)
    (tmp_path / "env_strategies.py").write_text(
        "from faultbed.detector.online.strategies import register_strategy\n"
        "from tests.detector.online.test_checks import EveryNth\n"
        "@register_strategy('from_env')\nclass FromEnv(EveryNth):\n    pass\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setenv("FAULTBED_STRATEGY_MODULES", "env_strategies")
    ep = importlib.metadata.EntryPoint(
        "from_ep", "tests.detector.online.test_checks:EveryNth", "faultbed.strategies"
    )
    monkeypatch.setattr(
        "importlib.metadata.entry_points",
        lambda group: [ep] if group == "faultbed.strategies" else [],
    )
    names = strategy_names()
    assert names[:5] == ("none", "uncertainty", "random", "relative", "variable")
    assert {"from_ep", "from_env"} <= set(names)
    assert STRATEGIES.get("from_env").name == "from_env"
