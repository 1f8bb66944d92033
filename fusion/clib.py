"""The C library's float32 log10 and float64 exp, operation by operation, as numba functions:
what numpy computes with on x86-64 below AVX-512 (it has no SIMD loop of its own for them
there and calls glibc), written so that a loop of them vectorises where the library call
cannot. ``fusion.estimators.grid_compiled`` uses them, and checks at first use that they give
numpy's bits on the machine.

- ``log10f``: glibc's is fdlibm's wrapper around the table-driven logf of Arm's
  optimized-routines (MIT licence; glibc 2.27 on); the FMA and the plain build of that logf
  give the same float32 for every input. 0 mismatches over every positive float32 against
  glibc 2.36.
- ``exp``: Arm's table-driven exp (glibc 2.28 on) as glibc builds it for CPUs with FMA (the
  build x86-64's dispatch picks on AVX2 + FMA machines): 128-entry table, the fused
  multiply-adds where that build has them. For |x| in [2^-54, 512) (the rest, rare for a
  posterior's log-weights: the library's own call).
"""

from __future__ import annotations

from decimal import Decimal, getcontext

import numpy as np
from numba import njit, types
from numba.extending import intrinsic

# logf's table (x = 2^k z, z near c_i: log x = log1p(z / c_i - 1) + log c_i + k ln 2):
# 1 / c_i and log c_i, i = 0..15, its ln 2 and polynomial, as in optimized-routines' logf_data.c
LOGF_INVC = np.array([float.fromhex(h) for h in (
    "0x1.661ec79f8f3bep+0", "0x1.571ed4aaf883dp+0", "0x1.49539f0f010bp+0",
    "0x1.3c995b0b80385p+0", "0x1.30d190c8864a5p+0", "0x1.25e227b0b8eap+0",
    "0x1.1bb4a4a1a343fp+0", "0x1.12358f08ae5bap+0", "0x1.0953f419900a7p+0", "0x1p+0",
    "0x1.e608cfd9a47acp-1", "0x1.ca4b31f026aap-1", "0x1.b2036576afce6p-1",
    "0x1.9c2d163a1aa2dp-1", "0x1.886e6037841edp-1", "0x1.767dcf5534862p-1")])
LOGF_LOGC = np.array([float.fromhex(h) for h in (
    "-0x1.57bf7808caadep-2", "-0x1.2bef0a7c06ddbp-2", "-0x1.01eae7f513a67p-2",
    "-0x1.b31d8a68224e9p-3", "-0x1.6574f0ac07758p-3", "-0x1.1aa2bc79c81p-3",
    "-0x1.a4e76ce8c0e5ep-4", "-0x1.1973c5a611cccp-4", "-0x1.252f438e10c1ep-5", "0x0p+0",
    "0x1.aa5aa5df25984p-5", "0x1.c5e53aa362eb4p-4", "0x1.526e57720db08p-3",
    "0x1.bc2860d22477p-3", "0x1.1058bc8a07ee1p-2", "0x1.4043057b6ee09p-2")])
LOGF_LN2 = float.fromhex("0x1.62e42fefa39efp-1")
LOGF_A0 = float.fromhex("-0x1.00ea348b88334p-2")
LOGF_A1 = float.fromhex("0x1.5575b0be00b6ap-2")
LOGF_A2 = float.fromhex("-0x1.ffffef20a4123p-2")
# fdlibm's log10f: log10 x = y log10(2) + log(m) / ln 10, log10(2) split in two floats
IVLN10 = np.float32(4.3429449201e-01)  # 0x3ede5bd9
LOG10_2HI = np.float32(3.0102920532e-01)  # 0x3e9a2080
LOG10_2LO = np.float32(7.9034151668e-07)  # 0x355427db
U32, I32 = np.uint32, np.int32


@intrinsic
def float_bits(typingctx, x):
    """The bits of a float32 as a uint32 (a reinterpretation, no conversion)."""
    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], context.get_value_type(types.uint32))
    return types.uint32(types.float32), codegen


@intrinsic
def float_from_bits(typingctx, u):
    """The float32 whose bits are the uint32 ``u``."""
    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], context.get_value_type(types.float32))
    return types.float32(types.uint32), codegen


@njit(inline="always")
def log10f(x):
    """glibc's float32 log10 of a positive normal float32 ``x``, bit for bit.

    x = 2^e m: fdlibm's log10f takes m in [1, 2) (k = e) or [0.5, 1) (e < 0), then
    log10 x = (log(m) / ln 10 + y lo) + y hi, y = k in float32; logf(m) is Arm's:
    m = 2^k' z, z within a sixteenth-octave of c_i, r = z / c_i - 1 in double,
    log m = (y0 + r) + r^2 (A1 r + A2 + A0 r^2), y0 = log c_i + k' ln 2, rounded to float.
    """
    hx = float_bits(x)
    e = I32(hx >> U32(23))
    neg = I32(e < 127)
    y = np.float32(I32(e - I32(127) + neg))
    ix = U32((hx & U32(0x007fffff)) | U32(U32(0x7f - neg) << U32(23)))
    tmp = U32(ix - U32(0x3f330000))
    i = I32(U32(tmp >> U32(19)) & U32(15))
    k = I32(I32(tmp) >> I32(23))
    z = np.float64(float_from_bits(U32(ix - U32(tmp & U32(0xff800000)))))
    r = z * LOGF_INVC[i] - 1.0
    y0 = LOGF_LOGC[i] + np.float64(k) * LOGF_LN2
    r2 = r * r
    p = LOGF_A1 * r + LOGF_A2
    p = LOGF_A0 * r2 + p
    log_m = np.float32(p * r2 + (y0 + r))
    return (IVLN10 * log_m + y * LOG10_2LO) + y * LOG10_2HI


# x >= 1 (every clamped d^2 when d0 >= 1 m): m = x / 2^k in [1, 2), and the table's entry
# and k' (0 or 1) are bits 19..23 of the offset bits, so one 32-entry lookup gives both
# 1 / c_i and y0 = log c_i + k' ln 2 (that sum precomputed is the same rounding)
LOGF_INVC_FROM_ONE = np.concatenate([LOGF_INVC, LOGF_INVC])
LOGF_Y0_FROM_ONE = np.concatenate([LOGF_LOGC + 0.0 * LOGF_LN2, LOGF_LOGC + 1.0 * LOGF_LN2])


@njit(inline="always")
def log10f_from_one(x):
    """``log10f`` of a finite float32 x >= 1, in fewer operations (no branch on x < 1)."""
    hx = float_bits(x)
    y = np.float32(I32(I32(hx >> U32(23)) - I32(127)))
    ix = U32((hx & U32(0x007fffff)) | U32(0x3f800000))
    tmp = U32(ix - U32(0x3f330000))
    t = I32(U32(tmp >> U32(19)) & U32(31))
    z = np.float64(float_from_bits(U32(ix - U32(tmp & U32(0xff800000)))))
    r = z * LOGF_INVC_FROM_ONE[t] - 1.0
    r2 = r * r
    p = LOGF_A1 * r + LOGF_A2
    p = LOGF_A0 * r2 + p
    log_m = np.float32(p * r2 + (LOGF_Y0_FROM_ONE[t] + r))
    return (IVLN10 * log_m + y * LOG10_2LO) + y * LOG10_2HI


@intrinsic
def fma(typingctx, a, b, c):
    """a * b + c rounded once (llvm.fma: the instruction where the CPU has it)."""
    def codegen(context, builder, signature, args):
        return builder.fma(*args)
    return types.float64(types.float64, types.float64, types.float64), codegen


@intrinsic
def double_bits(typingctx, x):
    """The bits of a float64 as a uint64."""
    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], context.get_value_type(types.uint64))
    return types.uint64(types.float64), codegen


@intrinsic
def double_from_bits(typingctx, u):
    """The float64 whose bits are the uint64 ``u``."""
    def codegen(context, builder, signature, args):
        return builder.bitcast(args[0], context.get_value_type(types.float64))
    return types.float64(types.uint64), codegen


def exp_table():
    """(tails, scale bits) (128,): 2^(k/128) = H_k (1 + T_k), H_k and T_k each the nearest
    double (to 60 digits), stored as bits(T_k) and bits(H_k) - k 2^45 (Arm's exp_data)."""
    getcontext().prec = 60
    ln2 = Decimal(2).ln()
    tails, scales = np.empty(128), np.empty(128, np.uint64)
    for k in range(128):
        v = (ln2 * k / 128).exp()
        h = float(v)
        tails[k] = float((v - Decimal(h)) / Decimal(h))
        scales[k] = (int(np.float64(h).view(np.uint64)) - (k << 45)) % (1 << 64)
    return tails, scales


EXP_TAIL, EXP_SCALE_BITS = exp_table()
EXP_INVLN2N = float.fromhex("0x1.71547652b82fep+7")  # 128 / ln 2
EXP_NEGLN2HI_N = float.fromhex("-0x1.62e42fefa0000p-8")  # -ln 2 / 128, in two parts
EXP_NEGLN2LO_N = float.fromhex("-0x1.cf79abc9e3b3ap-47")
EXP_SHIFT = float.fromhex("0x1.8p+52")
EXP_C2, EXP_C3 = float.fromhex("0x1.ffffffffffdbdp-2"), float.fromhex("0x1.555555555543cp-3")
EXP_C4, EXP_C5 = float.fromhex("0x1.55555cf172b91p-5"), float.fromhex("0x1.1111167a4d017p-7")


@njit(inline="always")
def exp_main(x):
    """glibc's exp for |x| in [2^-54, 512), its FMA build: x = k ln2/128 + r,
    exp x = 2^(k/128) (1 + T_k + r + r^2 (C2 + C3 r) + r^4 (C4 + C5 r))."""
    kd = fma(x, EXP_INVLN2N, EXP_SHIFT)
    ki = double_bits(kd)
    kd = kd - EXP_SHIFT
    r = fma(kd, EXP_NEGLN2HI_N, x)
    r = fma(kd, EXP_NEGLN2LO_N, r)
    i = ki & np.uint64(127)
    sbits = EXP_SCALE_BITS[i] + (ki << np.uint64(45))
    r2 = r * r
    tmp = fma(fma(r, EXP_C3, EXP_C2), r2, r + EXP_TAIL[i])
    tmp = fma(r2 * r2, fma(r, EXP_C5, EXP_C4), tmp)
    scale = double_from_bits(sbits)
    return fma(scale, tmp, scale)


@njit(inline="always")
def exp_path(x):
    """0: |x| in [2^-54, 512) (``exp_main``), 1: smaller (1 + x), 2: the rest (the C
    library's: large, inf, nan), from the top bits as glibc tells them apart."""
    top = (double_bits(x) >> np.uint64(52)) & np.uint64(0x7ff)
    return 0 if 969 <= top < 1032 else (1 if top < 969 else 2)


@njit(cache=True, nogil=True)
def log10f_array(x, out, from_one):
    """``log10f`` (``from_one``: ``log10f_from_one``) of every element (the check against
    numpy's float32 log10)."""
    for k in range(x.size):
        out[k] = log10f_from_one(x[k]) if from_one else log10f(x[k])
