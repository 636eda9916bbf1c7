"""softraster.backends.numba_passes: copies of invariant arrays shared (and only those), LLVM
inlining on request; the same results as Numba's own pipeline."""

from __future__ import annotations

import re

import numpy as np
import pytest

numba = pytest.importorskip("numba")

from numba import njit  # noqa: E402

from softraster.backends.numba_passes import NoArrayCopies, inline_into_callers  # noqa: E402


@njit(inline="always")
def _values(a, b, extra, v, n):
    """A helper that takes arrays and returns from two branches (as ``_varyings`` does)."""
    if v < n:
        return a[v], b[v]
    return extra[v - n], extra[v - n]


def _kernel(a, b, extra):
    """Sums the values of items ``0 .. len(a) + len(extra) - 1``, a helper call per new item."""
    n = a.shape[0]
    total = x = y = 0.0
    held = j = 0
    while j < n + extra.shape[0]:
        if j != held or j == 0:
            held = j
            x, y = _values(a, b, extra, j, n)
        total += x + y
        j += 1
    return total


def _first_row_kept(rows):
    total = 0.0
    for i in range(rows.shape[0]):
        row = rows[i]  # defined once, but in the loop: a new array each time
        if i == 0:
            kept = row  # a once-assigned copy of it, which must stay row 0
        total += kept[0] + row[1]
    return total


def _refcount_calls(kernel) -> int:
    return sum(len(re.findall(r"call void @NRT_(incref|decref)", ir)) for ir in kernel.inspect_llvm().values())


def test_the_copies_of_an_argument_in_inlined_helpers_are_not_reference_counted():
    a, b, extra = np.array([1.0, 2.0, 3.0]), np.array([10.0, 20.0, 30.0]), np.array([0.5, 0.25])
    plain, shared = njit(_kernel), njit(pipeline_class=NoArrayCopies)(_kernel)
    assert shared(a, b, extra) == plain(a, b, extra) == 66.0 + 2 * 0.75
    assert _refcount_calls(shared) < _refcount_calls(plain)  # (17 against 6 with Numba 0.6x)


def test_a_copy_of_an_array_made_in_a_loop_is_kept():
    """(``kept`` holds row 0 in every pass: an alias of ``row`` would give each row's.)"""
    rows = np.arange(12.0).reshape(4, 3)
    expected = 4 * rows[0, 0] + rows[:, 1].sum()
    assert njit(pipeline_class=NoArrayCopies)(_first_row_kept)(rows) == njit(_first_row_kept)(rows) == expected


@njit(error_model="numpy")
def _scaled(x, s):
    inline_into_callers()
    return np.float32(x) * s if x == x else np.float32(0.0)


@njit
def _scale_all(xs, s, out):
    for i in range(xs.shape[0]):
        out[i] = _scaled(xs[i], s)


def test_a_function_that_asks_to_be_inlined_is_inlined_by_llvm_with_the_same_results():
    xs = np.array([1.5, np.nan, -2.25, 3.0], np.float32)
    out = np.empty_like(xs)
    _scale_all(xs, np.float32(3.0), out)
    assert out.tolist() == [4.5, 0.0, -6.75, 9.0]
    (callee,) = _scaled.inspect_llvm().values()
    assert re.search(r"attributes #\d+ = \{[^}]*\balwaysinline\b", callee)
    (caller,) = _scale_all.inspect_llvm().values()
    assert not [line for line in caller.splitlines() if "call " in line and "_scaled" in line]
