"""Hypothesis profiles of the fuzz suite.

The default profile keeps the default test run short (few examples per property);
``FAULTBED_FUZZ=heavy`` (or the slow-marked heavy tests) runs many more. The TSPulse
weights property builds a model per example and stays at 12 examples unless
``FAULTBED_FUZZ_TSPULSE=N`` raises it (with the heavy profile).
"""

from __future__ import annotations

import os

from hypothesis import HealthCheck, settings

settings.register_profile(
    "fuzz-default",
    max_examples=40,
    deadline=None,
    derandomize=True,  # the default suite is reproducible; the heavy profile explores
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
settings.register_profile(
    "fuzz-heavy",
    max_examples=1000,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

#: Decorators: FUZZ for the default suite (heavy when FAULTBED_FUZZ=heavy), HEAVY for
#: the slow-marked tests.
HEAVY = settings.get_profile("fuzz-heavy")
FUZZ = HEAVY if os.environ.get("FAULTBED_FUZZ") == "heavy" else settings.get_profile("fuzz-default")
