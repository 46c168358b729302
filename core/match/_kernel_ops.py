"""The scalar building blocks of the matching kernels (float32, branch-free, inlined).

Shared by the kernels of :mod:`.kernels` and the generated unrolled evaluation
(:mod:`._unrolled_eval`); each is ``inline="always"`` so that LLVM vectorises the lane loops
that call it.
"""

from __future__ import annotations

import math

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

LANES = 64  # snapshots per lock-step block of the kernels (chosen over 32: bench/README.md)

_JIT = dict(cache=True, fastmath=True, error_model="numpy", nogil=True)  # nogil: the window's search thread never holds up the UI

_f32 = np.float32
_PI = _f32(math.pi)
_HALF_PI = _f32(math.pi / 2)
_TINY = _f32(1e-30)
_INF = _f32(np.inf)
_TWO_PI = _f32(2 * math.pi)
_ZERO = _f32(0.0)
_ONE = _f32(1.0)
# atan(t) on [0, 1], Abramowitz & Stegun 4.4.49, |error| <= 1e-5 rad
_A1, _A3, _A5, _A7, _A9 = (_f32(0.9998660), _f32(-0.3302995), _f32(0.1801410),
                           _f32(-0.0851330), _f32(0.0208351))
# the closed-form start camera (_unrolled_eval.fit_camera): its ridge, relative to the trace of
# the normal matrix, and the squared length under which a view direction counts as none
_FIT_EPS = _f32(1e-5)
_FIT_SMALL = _f32(1e-12)
CODE_UNIT = 2.0 * math.pi / 256.0  # radians per angle code
_CODE_SCALE = _f32(256.0 / (2.0 * math.pi))
_CODE_UNIT32 = _f32(CODE_UNIT)


@njit(inline="always", **_JIT)
def _atan2(y, x):
    """atan2(y, x) in [-pi, pi] with a polynomial, branch-free (float32, |error| <= 1e-5 rad)."""
    ax = abs(x)
    ay = abs(y)
    mx = max(ax, ay)
    mn = min(ax, ay)
    t = mn / (mx + _TINY)
    t2 = t * t
    p = t * (_A1 + t2 * (_A3 + t2 * (_A5 + t2 * (_A7 + t2 * _A9))))
    p = _HALF_PI - p if ay > ax else p
    p = _PI - p if x < _ZERO else p
    return -p if y < _ZERO else p


@njit(inline="always", **_JIT)
def _diff(a, b):
    """|a - b| wrapped to [0, pi] for angles a, b in [-pi, pi]."""
    d = abs(a - b)
    return _TWO_PI - d if d > _PI else d


@njit(inline="always", **_JIT)
def _code(a):
    """Angle (radians, [-pi, pi]) -> code in [-128, 127] (wrapped)."""
    c = np.int32(math.floor(a * _CODE_SCALE + _f32(0.5)))
    return ((c + 128) & 255) - 128


@njit(inline="always", **_JIT)
def _cdiff(c, s):
    """|c - s| of two angle codes (float32, c in [-128, 128), s in [-128, 128)) wrapped to [0, 128]."""
    d = abs(c - s)
    return _f32(256.0) - d if d > _f32(128.0) else d


@njit(inline="always", **_JIT)
def _cwrap(c):
    """An angle code (float32, in [-384, 384)) brought back to [-128, 128)."""
    c = c - _f32(256.0) if c >= _f32(128.0) else c
    return c + _f32(256.0) if c < _f32(-128.0) else c


def _prefetch_intrinsic(locality: int):
    """An intrinsic ``f(arr, idx)`` that emits LLVM's ``llvm.prefetch`` (read, data) of the cache
    line of ``arr[idx]`` with ``locality`` (3: ``prefetcht0``, into L1; 2: ``prefetcht1``, L2)."""

    def prefetch(typingctx, arr, idx):
        if not isinstance(arr, types.Array) or not isinstance(idx, types.BaseTuple) or len(idx) != arr.ndim:
            return None
        sig = types.void(arr, idx)

        def codegen(context, builder, signature, args):
            aryty, idxty = signature.args
            ary = context.make_array(aryty)(context, builder, args[0])
            inds = [context.cast(builder, v, t, types.intp)
                    for v, t in zip(cgutils.unpack_tuple(builder, args[1], len(idxty)), idxty)]
            ptr = cgutils.get_item_pointer(context, builder, aryty, ary, inds, wraparound=False)
            i8p = ir.IntType(8).as_pointer()
            i32 = ir.IntType(32)
            fn = cgutils.get_or_insert_function(builder.module, ir.FunctionType(ir.VoidType(), [i8p, i32, i32, i32]),
                                                "llvm.prefetch.p0")
            builder.call(fn, [builder.bitcast(ptr, i8p), ir.Constant(i32, 0), ir.Constant(i32, locality),
                              ir.Constant(i32, 1)])
            return context.get_dummy_value()

        return sig, codegen

    return prefetch


prefetch_l2 = intrinsic(_prefetch_intrinsic(2))
prefetch_l2.__doc__ = """Hint the CPU to fetch the cache line of ``arr[idx]`` into L2 (``idx`` a tuple of
    integers, one per dimension, not bounds-checked: any address is harmless).

    numba has no prefetch; this emits LLVM's ``llvm.prefetch`` (read, locality 2, data), which
    is ``prefetcht1`` on x86. Why the kernels need it: a block's first camera evaluation
    otherwise waits on its 14 KB of bone vectors coming from memory in 54 interleaved row
    streams, which the hardware prefetcher does not follow, so the kernels ask for the next
    block while they work on the current one. Into L2, not L1: during the coded start views
    the block's data would crowd the scratch out of L1 (bench/README.md has the times).
    """

prefetch_l1 = intrinsic(_prefetch_intrinsic(3))
prefetch_l1.__doc__ = """:func:`prefetch_l2` into L1 (``prefetcht0``).

    The fitted start camera (``kernels._refine_kernel`` with a fit) is the first to read a
    block, in loops that touch 30 rows of it at once, one new cache line of each per 16 lanes:
    the kernel asks for the whole block in L1 first (bench/README.md has the times).
    """


# ---------------------------------------------------------------------------------------------
# The scratch rows of the camera search kernel (kernels._refine_kernel, _unrolled_eval)
#
# Every parallel task owns one flat float32 scratch array ``R`` [rows * LANES] and one int32
# ``I`` (``kernels._scratch``): row ``r`` holds one lane vector of the search state at
# ``R[r * LANES:(r + 1) * LANES]``. Rows are addressed by offsets known at compile time, so LLVM
# sees a constant distance between a row a loop reads and one it writes and vectorises the loop
# without run-time alias checks (with a [rows, LANES] array the distance is the run-time row
# stride, and loops that read and write several rows stay scalar). Rows are never taken as
# views: a view costs an atomic reference count increment and decrement (NRT), and with two
# threads these land on the same cache line.

_R_CUR = 0      # 4 rows: cos az, sin az, cos el, sin el of the current camera
_R_AZ = 4
_R_EL = 5
_R_ERR = 6      # error of the current camera (raw units)
_R_BERR = 7     # best result over the start views refined
_R_BAZ = 8
_R_BEL = 9
_R_BEST = 10    # the best start view's error with its penalty
_R_BCS = 11     # 4 rows: cos/sin of the best camera over the start views
_R_BEST2 = 15   # the second best start view's error with its penalty
_R_VIEWS = 16   # then 2 x nview rows: every start view's error, and with its penalty
_R_FIT = _R_VIEWS  # the fit start of kernels._refine_kernel (no start views): FIT_ROWS rows of the fit's sums
FIT_ROWS = 48
_I_SW = 0       # swap code of the current camera
_I_BSW = 1
_I_BVIEW = 2    # the best start view
_I_BVIEW2 = 3   # the second best start view
_I_VIEWS = 4    # nview rows: swap code of every start view

# Flat offsets of those rows (numba freezes these globals into the kernels as constants).
O_CUR = np.uint64(_R_CUR * LANES)
O_CUR1 = np.uint64((_R_CUR + 1) * LANES)
O_CUR2 = np.uint64((_R_CUR + 2) * LANES)
O_CUR3 = np.uint64((_R_CUR + 3) * LANES)
O_AZ = np.uint64(_R_AZ * LANES)
O_EL = np.uint64(_R_EL * LANES)
O_ERR = np.uint64(_R_ERR * LANES)
O_BERR = np.uint64(_R_BERR * LANES)
O_BAZ = np.uint64(_R_BAZ * LANES)
O_BEL = np.uint64(_R_BEL * LANES)
O_BEST = np.uint64(_R_BEST * LANES)
O_BCS = np.uint64(_R_BCS * LANES)
O_BCS1 = np.uint64((_R_BCS + 1) * LANES)
O_BCS2 = np.uint64((_R_BCS + 2) * LANES)
O_BCS3 = np.uint64((_R_BCS + 3) * LANES)
O_BEST2 = np.uint64(_R_BEST2 * LANES)
O_VIEWS = np.uint64(_R_VIEWS * LANES)
O_FIT = np.uint64(_R_FIT * LANES)
OI_SW = np.uint64(_I_SW * LANES)
OI_BSW = np.uint64(_I_BSW * LANES)
OI_BVIEW = np.uint64(_I_BVIEW * LANES)
OI_BVIEW2 = np.uint64(_I_BVIEW2 * LANES)
OI_VIEWS = np.uint64(_I_VIEWS * LANES)
