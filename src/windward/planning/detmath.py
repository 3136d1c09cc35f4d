"""sin, cos and atan2 in plain IEEE double arithmetic, branch-free, for vectorised kernels.

``math.sin``/``math.atan2`` in a numba loop are calls into libm, which LLVM cannot
vectorise (without SVML, whose results differ between machines). These are the FreeBSD
msun (fdlibm) algorithms written with :func:`select` (one LLVM ``select``, not numba's
branches of a conditional expression, which LLVM if-converts into costly predicate masks)
instead of branches, and a float floor (no int64 conversion, scalar on AVX2), so a loop
calling them (inlined) is one straight-line body LLVM can run 4 or 8 lanes wide; every
operation is an IEEE add, multiply, divide or compare (fastmath off: no FMA contraction),
so the results are the same on every x86 machine and in scalar or vector code.

* :func:`sincos`: Cody-Waite reduction by pi/2 in three parts (``__ieee754_rem_pio2``'s
  medium case, all three parts always) and the ``__kernel_sin``/``__kernel_cos``
  polynomials on [-pi/4, pi/4]. Accurate (<= 1 ulp of ``math.sin``/``math.cos``, tested
  on millions of points) for |x| < 2**19 pi/2; beyond that a deterministic value.
* :func:`atan2`: ``__ieee754_atan2`` on ``s_atan``'s table of four intervals and its
  11-term polynomial, the special cases (zeros, infinities, NaN) as selects.
"""

from __future__ import annotations

import math

import numpy as np
from numba.core import types
from numba.extending import intrinsic

from windward.jit import jit

__all__ = ["sincos", "atan2", "select"]

_inline = jit(error_model="numpy", inline="always")


@intrinsic
def select(typingctx, cond, a, b):
    """``a if cond else b`` as one LLVM ``select`` (both operands evaluated).

    numba lowers a conditional expression to branches; in a loop LLVM then if-converts
    them into a web of predicate masks (ands and ors of every path's conditions), which
    on AVX2 costs more than the arithmetic it guards. A ``select`` is the same value with
    no control flow (``a`` and ``b`` are plain values here, free of side effects)."""
    if not isinstance(cond, types.Boolean) or a != b:
        return None
    def codegen(context, builder, signature, args):
        return builder.select(args[0], args[1], args[2])
    return a(cond, a, b), codegen

# __ieee754_rem_pio2: 2/pi and pi/2 in three 33-bit parts with their tails
_INVPIO2 = 6.36619772367581382433e-01
_PIO2_1 = 1.57079632673412561417e+00
_PIO2_2 = 6.07710050630396597660e-11
_PIO2_2T = 2.02226624879595063154e-21
_PIO2_3 = 2.02226624871116645580e-21
_PIO2_3T = 8.47842766036889956997e-32
# __kernel_sin, __kernel_cos
_S1, _S2, _S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, \
    -1.98412698298579493134e-04
_S4, _S5, _S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, \
    1.58969099521155010221e-10
_C1, _C2, _C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, \
    2.48015872894767294178e-05
_C4, _C5, _C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, \
    -1.13596475577881948265e-11


_TWO63 = 9.223372036854775808e18


@_inline
def _int64_round_trip(f):
    """``float(int(f))`` of an integral float f as x86 computes it, without the scalar
    conversions LLVM cannot vectorise on AVX2 (the first sincos took ``math.floor``'s int64
    for its multiple of pi/2): f within int64's range (-0.0 as +0.0: ``+ 0.0``), -2**63
    outside it and for NaN (cvttsd2si's "integer indefinite")."""
    return select(f >= -_TWO63, select(f < _TWO63, f + 0.0, -_TWO63), -_TWO63)


@_inline
def sincos(x):
    """(sin x, cos x) of a float (rad), see the module docstring for the accuracy."""
    fn = _int64_round_trip(np.floor(x * _INVPIO2 + 0.5))  # nearest multiple of pi/2 (ties up)
    # three-part reduction: r = x - fn pi/2 as y0 + y1
    r = x - fn * _PIO2_1  # exact: fn * _PIO2_1 has at most 53 bits for |fn| < 2**20
    t = r
    w = fn * _PIO2_2
    r = t - w
    w = fn * _PIO2_2T - ((t - r) - w)
    t = r
    w = fn * _PIO2_3
    r = t - w
    w = fn * _PIO2_3T - ((t - r) - w)
    y0 = r - w
    y1 = (r - y0) - w
    # __kernel_sin(y0, y1, 1) and __kernel_cos(y0, y1)
    z = y0 * y0
    v = z * y0
    zz = z * z
    rs = _S2 + z * (_S3 + z * _S4) + z * zz * (_S5 + z * _S6)
    ks = y0 - ((z * (0.5 * y1 - v * rs) - y1) - v * _S1)
    rc = z * (_C1 + z * (_C2 + z * _C3)) + zz * zz * (_C4 + z * (_C5 + z * _C6))
    hz = 0.5 * z
    wc = 1.0 - hz
    kc = wc + (((1.0 - wc) - hz) + (z * rc - y0 * y1))
    q = fn - 4.0 * np.floor(fn * 0.25)  # fn mod 4, exact
    s = select(q == 0.0, ks, select(q == 1.0, kc, select(q == 2.0, -ks, -kc)))
    c = select(q == 0.0, kc, select(q == 1.0, -ks, select(q == 2.0, -kc, ks)))
    return s, c


# s_atan: atan of the interval ends and the polynomial
_AT0, _AT1, _AT2 = 3.33333333333329318027e-01, -1.99999999998764832476e-01, \
    1.42857142725034663711e-01
_AT3, _AT4, _AT5 = -1.11111104054623557880e-01, 9.09088713343650656196e-02, \
    -7.69187620504482999495e-02
_AT6, _AT7, _AT8 = 6.66107313738753120669e-02, -5.83357013379057348645e-02, \
    4.97687799461593236017e-02
_AT9, _AT10 = -3.65315727442169155270e-02, 1.62858201153657823623e-02
_PI = 3.1415926535897931160e+00
_PI_LO = 1.2246467991473531772e-16
_PIO2 = 1.5707963267948965580e+00
_PIO4 = 7.8539816339744827900e-01


@_inline
def _atan_pos(t):
    """atan(t) of t >= 0 (or NaN): s_atan's reduction to |x| < 7/16 and polynomial."""
    a = t < 0.6875
    b = t < 1.1875
    c = t < 2.4375
    small = t < 0.4375
    num = select(small, t, select(a, 2.0 * t - 1.0, select(b, t - 1.0, select(c, t - 1.5,
                                                                             -1.0))))
    den = select(small, 1.0, select(a, 2.0 + t, select(b, t + 1.0, select(c, 1.0 + 1.5 * t,
                                                                             t))))
    x = num / den
    z = x * x
    w = z * z
    s1 = z * (_AT0 + w * (_AT2 + w * (_AT4 + w * (_AT6 + w * (_AT8 + w * _AT10)))))
    s2 = w * (_AT1 + w * (_AT3 + w * (_AT5 + w * (_AT7 + w * _AT9))))
    hi = select(a, 4.63647609000806093515e-01, select(b, 7.85398163397448278999e-01, select(
        c, 9.82793723247329054082e-01, 1.57079632679489655800e+00)))
    lo = select(a, 2.26987774529616870924e-17, select(b, 3.06161699786838301793e-17, select(
        c, 1.39033110312309984516e-17, 6.12323399573676603587e-17)))
    return select(small, x - x * (s1 + s2), hi - ((x * (s1 + s2) - lo) - x))


@_inline
def atan2(y, x):
    """atan2(y, x) (rad) of two floats (``__ieee754_atan2``)."""
    ay = abs(y)
    ax = abs(x)
    neg_x = math.copysign(1.0, x) < 0.0
    pi_or_0 = select(neg_x, _PI, 0.0)
    # |y / x| > 2**60: pi/2 whatever the sign of x; < 2**-60 with x < 0: pi
    huge = ay > ax * 1.152921504606846976e18
    tiny = ay < ax * 8.673617379884035e-19
    z = select(huge, _PIO2, select(neg_x & tiny, 0.0, _atan_pos(ay / ax)))
    r = select(huge | (not neg_x), z, _PI - (z - _PI_LO))
    # x infinite (y finite: 0 or pi; y infinite: pi/4 or 3 pi/4), y infinite, y zero, x zero
    x_inf = ax == math.inf
    y_inf = ay == math.inf
    r = select(x_inf, select(y_inf, select(neg_x, 3.0 * _PIO4, _PIO4), pi_or_0), r)
    r = select(y_inf & (not x_inf), _PIO2, r)
    r = select(y == 0.0, pi_or_0, r)
    r = select((x == 0.0) & (y != 0.0), _PIO2, r)
    r = math.copysign(r, y)
    return select((x != x) | (y != y), x + y, r)
