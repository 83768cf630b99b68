"""Suite-wide test settings.

Hypothesis is derandomised: every run draws the same examples (a seed derived
from each test's name), so a failure seen once is seen on every run and on
every machine, and a green run means the same thing twice. ``database=None``
keeps no example store between runs (nothing outside the repository changes
what a run draws), and ``print_blob=True`` prints the blob that replays a
failing example with ``@reproduce_failure``. Each test keeps its own
``max_examples``; these settings only fill in what a test leaves unset.

Set ``HYPOTHESIS_PROFILE=explore`` to draw fresh random examples (for hunting
new failures by hand; pin whatever it finds with ``@example``).
"""

from __future__ import annotations

import os

import pytest
from hypothesis import settings

settings.register_profile("deterministic", derandomize=True, database=None, print_blob=True)
settings.register_profile("explore", derandomize=False, database=None, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "deterministic"))


class FakeClock:
    """``time.monotonic`` and ``time.perf_counter`` replaced by a counter: each read advances ``step_s``.

    A solver's clock-driven decisions (deadline checks, time slices, "does one
    more generation fit") then depend only on how many times it read the
    clock, not on the machine's load: the same code path gives the same times,
    so a same-seed comparison cannot fail because the machine was busy.
    Native solvers (CP-SAT, HiGHS, OR-Tools routing) keep their own clocks;
    they are only handed the fake budget's remaining seconds.
    """

    PACKAGES = ("hybrid_sched", "solvers", "rl")
    """Modules whose aliases of the clock (``_now = time.monotonic``) are replaced too."""

    def __init__(self, step_s: float = 1e-3, start: float = 1000.0) -> None:
        self.step_s, self.start = step_s, start
        self.reset()

    def reset(self) -> None:
        """Back to the start time and zero reads (call before each run to compare)."""
        self.now, self.reads = self.start, 0

    def read(self) -> float:
        self.now += self.step_s
        self.reads += 1
        return self.now


class _FakeRead:
    """One patched clock function (``monotonic`` or ``perf_counter``) reading a :class:`FakeClock`."""

    def __init__(self, clock: FakeClock, real) -> None:
        self.clock, self.real = clock, real

    def __call__(self) -> float:
        return self.clock.read()


def _project_modules():
    import sys

    return [m for name, m in list(sys.modules.items())
            if m is not None and name.partition(".")[0] in FakeClock.PACKAGES]


def _patch_clock_aliases(clock: FakeClock | None) -> None:
    """Point every alias of the clock in the project's modules at ``clock`` (None: the real clock).

    A module imported while a fake clock is installed binds its alias
    (``_now = time.monotonic``) to the fake; this also catches those, so that
    no fake outlives its test.
    """
    import time

    real = (time.monotonic, time.perf_counter) if clock is None else None
    for module in _project_modules():
        for attr, value in list(vars(module).items()):
            if isinstance(value, _FakeRead):
                target = value.real
            elif real is None and (value is time.monotonic or value is time.perf_counter):
                target = value
            else:
                continue
            setattr(module, attr, target if clock is None else _FakeRead(clock, target))


@pytest.fixture
def fake_clock(monkeypatch):
    """A function installing a fresh :class:`FakeClock` for the rest of the test, returning it.

    Call it after the modules under test are imported (modules imported later
    read the fake through :mod:`time` and are put back at the end too); the real
    clock is restored when the test ends.
    """
    import time

    def install(step_s: float = 1e-3) -> FakeClock:
        clock = FakeClock(step_s)
        _patch_clock_aliases(clock)
        monkeypatch.setattr(time, "monotonic", _FakeRead(clock, time.monotonic))
        monkeypatch.setattr(time, "perf_counter", _FakeRead(clock, time.perf_counter))
        return clock

    yield install
    monkeypatch.undo()
    _patch_clock_aliases(None)
