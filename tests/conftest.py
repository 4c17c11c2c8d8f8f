"""Shared test configuration: a deterministic hypothesis profile (same examples on every run, nothing stored)."""

from hypothesis import HealthCheck, settings

settings.register_profile("deterministic", derandomize=True, database=None, deadline=None, max_examples=50,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("deterministic")


def pytest_collection_modifyitems(config, items):
    """Tests marked `warp` are opt-in: they run only when the marker expression names them (`pytest -m warp`),
    since their first run compiles MuJoCo Warp's kernels for minutes on a CPU."""
    import pytest

    if "warp" in (config.getoption("markexpr") or ""):
        return
    skip = pytest.mark.skip(reason="opt-in: run with pytest -m warp (needs the warp extra)")
    for item in items:
        if "warp" in item.keywords:
            item.add_marker(skip)
