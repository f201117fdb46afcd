"""Shared pytest set-up: a fixed hypothesis profile, so property tests draw the same examples on every run.

``derandomize=True`` makes hypothesis choose its examples from each test's own source (no random
seed, no example database), so a run cannot fail on an unlucky draw that the next run never sees.
Select another registered profile with ``--hypothesis-profile=NAME`` (e.g. ``dev`` to explore at random).
"""

from __future__ import annotations

from hypothesis import HealthCheck, settings

settings.register_profile(
    "ci",
    derandomize=True,
    database=None,
    deadline=None,
    print_blob=True,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile("dev", derandomize=False, deadline=None)
settings.load_profile("ci")
