"""Shared test configuration: a deterministic hypothesis profile (same examples on every run, nothing stored)."""

from hypothesis import HealthCheck, settings

settings.register_profile("deterministic", derandomize=True, database=None, deadline=None, max_examples=50,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("deterministic")
