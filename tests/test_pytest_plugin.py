"""The pytest plugin (faultbed.testing): a user's test of their online method."""

from __future__ import annotations

from pathlib import Path

pytest_plugins = ["pytester"]
ROOT = Path(__file__).resolve().parents[1]


def test_a_users_tests_read_the_figures_of_their_method(pytester):
    pytester.syspathinsert(str(ROOT / "tests" / "data"))
    pytester.makepyfile(
        test_mine="""
        import math
        from faultbed.testing import evaluate_method
        from running_z import RunningZ

        def test_running_z(faultbed_tiny):
            r = evaluate_method(RunningZ, faultbed_tiny)
            assert r.name == "running z" and r.answered.mean > 0
            assert 0 <= r.vus_pr.low <= r.vus_pr.mean <= r.vus_pr.high <= 1
            assert r.random is not None and r.random.answered.mean == r.answered.mean
            assert math.isfinite(r.question_lift.mean)

        def test_the_dataset_is_reused(faultbed_tiny):
            assert (faultbed_tiny / "manifest.jsonl").is_file()
            assert faultbed_tiny.name.startswith("tiny-")

        def test_a_missing_figure_is_an_attribute_error(faultbed_tiny):
            import pytest
            r = evaluate_method(RunningZ, faultbed_tiny)
            with pytest.raises(AttributeError, match="no figure 'vus'"):
                r.vus
        """
    )
    # no -p: the plugin comes with the installed package, through its pytest11 entry point
    result = pytester.runpytest("-q")
    result.assert_outcomes(passed=3)


def test_the_plugin_is_an_installed_entry_point():
    from importlib.metadata import entry_points

    (ep,) = [e for e in entry_points(group="pytest11") if e.value == "faultbed.testing"]
    assert ep.name == "faultbed"
