"""Fuzzing every loader and the scene parser (targets in ``tests/_fuzz.py``).

The normal run takes a short deterministic sample of each target (``derandomize=True``, a few
seconds in all): 15 drawn inputs, each followed by 5 random mutations of it. ``python -m pytest tests/test_fuzz.py --fuzz-minutes 10`` is the long mode:
each target runs for its share of the minutes (at least ``LONG_MIN_INPUTS`` inputs), with fresh
random inputs (each drawn one followed by 40 mutations of it), and the counts of every outcome are printed. Either way an input must end as a
valid result or one of the project's documented errors, within ``SECONDS_PER_INPUT``.
"""

from __future__ import annotations

import resource
import time
from collections import Counter

import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from _fuzz import TARGETS, scene_folder

SHORT_EXAMPLES, SHORT_VARIANTS = 15, 5
LONG_VARIANTS, LONG_MIN_INPUTS = 40, 10_000


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    path = tmp_path_factory.mktemp("fuzz")
    scene_folder(path)
    return path


def _run(target, folder, counts: Counter, examples: int, variants: int, derandomize: bool) -> None:
    """``examples`` inputs drawn by hypothesis, each followed by ``variants`` random mutations of it
    (hypothesis draws cost milliseconds; the mutations let the long mode run many more inputs)."""
    strategy, check, vary = target

    @settings(max_examples=examples, derandomize=derandomize, database=None, deadline=None, print_blob=True,
              phases=[Phase.explicit, Phase.generate, Phase.shrink] if derandomize else [Phase.generate, Phase.shrink],
              suppress_health_check=list(HealthCheck))  # fmt: skip
    @given(strategy, st.randoms(use_true_random=False))
    def one(x, rng):
        counts[check(x, folder)] += 1
        for _ in range(variants):
            counts[check(vary(x, rng), folder)] += 1

    one()


@pytest.mark.parametrize("name", list(TARGETS))
def test_fuzz(name, folder, request):
    counts: Counter = Counter()
    minutes = request.config.getoption("--fuzz-minutes")
    if not minutes:
        _run(TARGETS[name], folder, counts, SHORT_EXAMPLES, SHORT_VARIANTS, derandomize=True)
        assert sum(counts.values()) >= SHORT_EXAMPLES * (1 + SHORT_VARIANTS)
        return
    stop = time.monotonic() + 60 * minutes / len(TARGETS)
    start = time.monotonic()
    while time.monotonic() < stop or sum(counts.values()) < LONG_MIN_INPUTS:
        _run(TARGETS[name], folder, counts, 50, LONG_VARIANTS, derandomize=False)
    total = sum(counts.values())
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    outcomes = ", ".join(f"{k} {v:,}" for k, v in counts.most_common())
    with request.config.pluginmanager.getplugin("capturemanager").global_and_fixture_disabled():
        print(f"\nfuzz {name}: {total:,} inputs in {time.monotonic() - start:.0f} s: {outcomes}; peak RSS {rss:.0f} MiB")
