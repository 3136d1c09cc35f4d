"""The branch-free sin, cos and atan2 of the vectorised rollout against libm (the oracle).

:mod:`windward.planning.detmath` must stay within 2 ulp of ``math.sin``/``math.cos``/
``math.atan2`` (glibc, through numba's ``math``) on millions of points of the ranges the
closed loop meets (pitch within a few rad, thrust directions with fz mostly > 0) and far
beyond them, and give libm's exact values (signed zeros, +-pi, +-pi/2, NaN) at the
special points. Beyond 2**19 pi/2 rad (a pitch no rollout reaches: the moment is
clipped) sincos is only deterministic.
"""

import math

import numba
import numpy as np
import pytest

from windward.planning.detmath import _int64_round_trip, atan2, select, sincos


@numba.njit(error_model="numpy")
def _mine(y, x, s, c, a):
    for i in range(x.shape[0]):
        s[i], c[i] = sincos(x[i])
        a[i] = atan2(y[i], x[i])


@numba.njit
def _libm(y, x, s, c, a):
    for i in range(x.shape[0]):
        s[i] = math.sin(x[i])
        c[i] = math.cos(x[i])
        a[i] = math.atan2(y[i], x[i])


def _ulp(a, b):
    """|a - b| in units in the last place (0 where both are NaN)."""
    ia, ib = a.view(np.int64), b.view(np.int64)
    ia = np.where(ia < 0, np.int64(-(2**63)) - ia, ia)  # monotone in the float's value
    ib = np.where(ib < 0, np.int64(-(2**63)) - ib, ib)
    return np.where(np.isnan(a) & np.isnan(b), 0, np.abs(ia - ib))


def _both(y, x):
    out = [[np.empty_like(x) for _ in range(3)] for _ in range(2)]
    _mine(y, x, *out[0])
    _libm(y, x, *out[1])
    return out


RNG = np.random.default_rng(0)
N = 300_000
CASES = {
    "pitch": (RNG.normal(0, 3, N), RNG.uniform(-1.2, 1.2, N)),  # atan2 args: fz > 0 too
    "thrust": (RNG.normal(0, 3, N), RNG.uniform(0.01, 10, N)),
    "wide": (RNG.normal(0, 1, N) * 10.0 ** RNG.uniform(-300, 300, N),
             RNG.normal(0, 1, N) * 10.0 ** RNG.uniform(-6, 5, N)),
    "near k pi/2": (RNG.normal(0, 1, N),
                    RNG.integers(-60, 60, N) * (np.pi / 2) + RNG.normal(0, 1e-9, N)),
    "ratio near +-1": (RNG.choice([-1.0, 1.0], N) * (1 + RNG.normal(0, 1e-3, N)),
                       RNG.choice([-1.0, 1.0], N) * 10.0 ** RNG.uniform(-2, 2, N)),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_within_two_ulp_of_libm(case):
    y, x = CASES[case]
    (s, c, a), (s0, c0, a0) = _both(y, x)
    assert _ulp(s, s0).max() <= 2 and _ulp(c, c0).max() <= 2
    assert _ulp(a, a0).max() <= 2
    assert (s == s0).mean() > 0.7 and (a == a0).mean() > 0.7  # mostly exact, not just close


def test_special_values_are_libm_s_exactly():
    sp = np.array([0.0, -0.0, np.inf, -np.inf, np.nan, 1.0, -1.0, 5e-324, -1e-310, 1e300,
                   -1e300, np.pi, -np.pi / 2])
    y, x = (g.ravel().copy() for g in np.meshgrid(sp, sp))
    (s, c, a), (s0, c0, a0) = _both(y, x)
    ok = ~(np.abs(x) > 2.0**19 * np.pi / 2) | ~np.isfinite(x)  # sincos's accurate range
    special = (x == 0) | (y == 0) | ~np.isfinite(x) | ~np.isfinite(y)
    for got, want in ((s[ok], s0[ok]), (c[ok], c0[ok]), (a[special], a0[special])):
        same = (got.view(np.int64) == want.view(np.int64)) | (np.isnan(got) & np.isnan(want))
        assert same.all(), (got[~same], want[~same])
    assert _ulp(a, a0).max() <= 2


@numba.njit(error_model="numpy")
def _selects(cond, a, b, out):
    for i in range(a.shape[0]):
        out[i] = select(cond[i], a[i], b[i])


def test_select_is_the_conditional_expression_bit_for_bit():
    """``select`` against Python's ``a if c else b``, signed zeros and NaN payloads too."""
    rng = np.random.default_rng(1)
    a = rng.choice([0.0, -0.0, np.nan, -np.inf, 1.5], 1000) * rng.choice([1.0, -1.0], 1000)
    a[::7] = np.frombuffer(rng.bytes(8 * len(a[::7])), dtype=np.float64)  # any bits
    b = a[::-1].copy()
    cond = rng.random(1000) < 0.5
    out = np.empty_like(a)
    _selects(cond, a, b, out)
    want = np.array([x if c else y for c, x, y in zip(cond, a, b, strict=True)])
    np.testing.assert_array_equal(out.view(np.int64), want.view(np.int64))


@numba.njit
def _truncated(f, out):
    for i in range(f.shape[0]):
        out[i] = float(int(f[i]))  # the int64 conversion sincos's reduction first used


@numba.njit(error_model="numpy")
def _emulated(f, out):
    for i in range(f.shape[0]):
        out[i] = _int64_round_trip(f[i])


def test_int64_round_trip_is_the_conversion_out_of_range_and_for_nan():
    """sincos's multiple of pi/2 as ``float(int(floor(.)))`` gave it (x86: -2**63 out of
    int64's range and for NaN), computed without the conversion."""
    edge = 2.0**63
    f = np.array([0.0, -0.0, 1.0, -1.0, 2.0**52 + 1, 2.0**53, -(2.0**62), edge, -edge,
                  np.nextafter(edge, 0), np.nextafter(-edge, 0), np.nextafter(-edge, -np.inf),
                  1e300, -1e300, np.inf, -np.inf, np.nan])
    f = np.concatenate([f, np.floor(np.random.default_rng(2).normal(0, 1, 1000) * 10.0
                                    ** np.random.default_rng(3).uniform(0, 25, 1000))])
    got, want = np.empty_like(f), np.empty_like(f)
    _emulated(f, got)
    _truncated(f, want)
    np.testing.assert_array_equal(got.view(np.int64), want.view(np.int64))
