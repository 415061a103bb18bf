"""sin, cos, exp and log for the hot loops, written so that LLVM vectorises loops over agents.

numba calls libm for `math.sin`/`math.exp` one value at a time and
ships no vector math library, so a loop that calls them never uses SIMD. These are the
classic fdlibm reductions and polynomials (Cody-Waite argument reduction; the kernel_sin /
kernel_cos minimax coefficients; a degree-13 Taylor polynomial on |r| <= ln 2 / 2 for exp;
e_log's reduction to [sqrt(2)/2, sqrt(2)) and its Lg1-Lg7 polynomial),
branch-free so that a loop of them compiles to AVX code: about 1 ulp from libm, checked over
wide ranges in tests/test_agent_physics.py. They round with np.floor, which stays a float:
numba's math.floor returns an int64, and AVX2 has no vector conversion between float64 and
int64, so each one made LLVM unpack the vector into scalars and back.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np
from llvmlite import ir
from numba import types
from numba.extending import intrinsic

# pi/2 in three parts: k * PIO2_1 is exact for |k| < 2^20 (|x| < 1.6e6 rad).
_PIO2_1 = 1.57079632673412561417e+00
_PIO2_2 = 6.07710050630396597660e-11
_PIO2_3 = 2.02226624871116645580e-21
_TWO_OVER_PI = 0.63661977236758134308
_S1, _S2, _S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04
_S4, _S5, _S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10
_C1, _C2, _C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
_C4, _C5, _C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11

_LN2_HI = 6.93147180369123816490e-01
_LN2_LO = 1.90821492927058770002e-10
_INV_LN2 = 1.44269504088896338700e+00
# The fast-math flag of numba's kernels that use these: only contraction (a * b + c in one FMA
# instruction, one rounding instead of two; twice the polynomial throughput). No reassociation
# or finite-math assumptions, so results stay bit-reproducible run to run.
# Every kernel that is not inlined names its flags (this or fastmath=False): numba compiles a
# kernel first met as a callee with its caller's flags unless it has its own, and caches that,
# so results would depend on which kernel a fresh install compiled first.
FMA = {"contract"}

_INV_FACT13 = 1.0 / 6227020800.0  # a product: a division would dominate the polynomial
_EXP_MIN = -708.0  # below, exp(x) < 3.3e-308: returned as 0
_EXP_MAX = 709.0


@nb.njit(cache=True, error_model="numpy", inline="always")
def sincos(x):
    """(sin x, cos x) for |x| < 1.6e6."""
    k = np.floor(x * _TWO_OVER_PI + 0.5)
    r = ((x - k * _PIO2_1) - k * _PIO2_2) - k * _PIO2_3
    z = r * r
    s = r + r * z * (_S1 + z * (_S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))))
    c = 1.0 - 0.5 * z + z * z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6)))))
    # Quadrant k mod 4 from floats (an integer & 3 stops the vectoriser).
    odd = k * 0.5 != np.floor(k * 0.5)
    upper = k * 0.25 - np.floor(k * 0.25) >= 0.5  # quadrant 2 or 3
    a = c if odd else s
    b = s if odd else c
    sin_x = -a if upper else a
    cos_x = -b if upper != odd else b
    return sin_x, cos_x


# 2^52 + 1023: an integer-valued k in [-1022, 1023] plus this is exact, and its low 52 bits
# are the biased exponent k + 1023.
_EXPONENT_SHIFTER = 4503599627371519.0


@intrinsic
def _pow2(typingctx, k):
    """2.0 ** k for an integer-valued float64 k in [-1022, 1023], built from its exponent
    bits without a float-to-int conversion: AVX2 has none for 64-bit integers, so one
    (like a table lookup, a gather) would make SIMD loops of `exp` scalar."""
    def codegen(context, builder, signature, args):
        shifted = builder.fadd(args[0], ir.Constant(ir.DoubleType(), _EXPONENT_SHIFTER))
        bits = builder.bitcast(shifted, ir.IntType(64))
        return builder.bitcast(builder.shl(bits, ir.Constant(ir.IntType(64), 52)),
                               ir.DoubleType())
    return types.float64(types.float64), codegen


@nb.njit(cache=True, error_model="numpy", inline="always")
def exp(x):
    """e^x; 0 below -708, inf above 709."""
    xc = min(max(x, _EXP_MIN), _EXP_MAX)
    k = np.floor(xc * _INV_LN2 + 0.5)
    r = (xc - k * _LN2_HI) - k * _LN2_LO
    p = 1.0 + r * (1.0 + r * (1.0 / 2 + r * (1.0 / 6 + r * (1.0 / 24 + r * (1.0 / 120 + r * (
        1.0 / 720 + r * (1.0 / 5040 + r * (1.0 / 40320 + r * (1.0 / 362880 + r * (
            1.0 / 3628800 + r * (1.0 / 39916800 + r * (1.0 / 479001600
                                                       + r * _INV_FACT13))))))))))))
    e = p * _pow2(k)
    if x < _EXP_MIN:
        e = 0.0
    if x > _EXP_MAX:
        e = math.inf
    return e


@intrinsic
def as_bits(typingctx, x):
    """The IEEE bits of a float64, as a uint64 (a reinterpretation, no conversion)."""
    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.IntType(64))
    return types.uint64(types.float64), codegen


@intrinsic
def from_bits(typingctx, bits):
    """The float64 whose IEEE bits are the uint64 ``bits``."""
    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], ir.DoubleType())
    return types.float64(types.uint64), codegen


_LG1, _LG2, _LG3 = 6.666666666666735130e-01, 3.999999999940941908e-01, 2.857142874366239149e-01
_LG4, _LG5, _LG6 = 2.222219843214978396e-01, 1.818357216161805012e-01, 1.531383769920937332e-01
_LG7 = 1.479819860511658591e-01
_MANTISSA = np.uint64(0x000FFFFFFFFFFFFF)
_ONE_BITS = np.uint64(0x3FF0000000000000)
_BIT_52 = np.uint64(1 << 52)
# Added to the mantissa bits, carries into bit 52 exactly when the mantissa is >= sqrt(2).
_SQRT2_CARRY = np.uint64(0x00095F6400000000)
_SHIFT_52 = np.uint64(52)
_TWO_52_BITS = np.uint64(0x4330000000000000)  # 2^52: an integer e < 2^52 or'ed in is 2^52 + e


@nb.njit(cache=True, error_model="numpy", inline="always")
def log(x):
    """ln x for a positive normal float64 x (no checks: subnormals, zero, negatives, inf and NaN
    give garbage). Integer work on the bits only, so that it stays SIMD on AVX2."""
    bits = as_bits(x)
    mantissa = bits & _MANTISSA
    upper = (mantissa + _SQRT2_CARRY) & _BIT_52  # bit 52 set: m >= sqrt(2), halve it
    m = from_bits(mantissa | (upper ^ _ONE_BITS))  # in [sqrt(2)/2, sqrt(2))
    # the unbiased exponent, plus one if halved, as a float without an int-to-float conversion
    k = (from_bits((bits >> _SHIFT_52) + (upper >> _SHIFT_52) | _TWO_52_BITS)
         - (4503599627370496.0 + 1023.0))
    f = m - 1.0
    s = f / (2.0 + f)
    z = s * s
    w = z * z
    r = z * (_LG1 + w * (_LG3 + w * (_LG5 + w * _LG7))) + w * (_LG2 + w * (_LG4 + w * _LG6))
    half_f2 = 0.5 * f * f
    return k * _LN2_HI - ((half_f2 - (s * (half_f2 + r) + k * _LN2_LO)) - f)
