"""``borrow``: a view of the same memory, without a reference count."""

import numba as nb
import numpy as np
from llvmlite import ir
from numba.core import types
from numba.extending import intrinsic
from numba.np.arrayobj import make_array

from ffrepro.kernels.borrow import borrow


@intrinsic
def _meminfo_is_null(typingctx, arr):
    def codegen(context, builder, sig, args):
        meminfo = make_array(sig.args[0])(context, builder, args[0]).meminfo
        return builder.icmp_unsigned("==", meminfo, ir.Constant(meminfo.type, None))

    return types.boolean(arr), codegen


@nb.njit
def _counted(a):
    """(borrowed view has no MemInfo, ordinary view has one)"""
    return _meminfo_is_null(borrow(a[1])), _meminfo_is_null(a[1])


@nb.njit
def _write_through(a, i, j, value):
    row = borrow(a[i])
    row[j] = value
    return row.shape[0], row.sum()


@nb.njit
def _column_sum(a, j):
    col = borrow(a[:, j])  # strided: the strides are kept
    return col.sum(), col.strides[0]


def test_a_borrowed_row_reads_and_writes_the_parent():
    a = np.arange(12, dtype=np.int64).reshape(3, 4)
    n, total = _write_through(a, 1, 2, 100)
    assert n == 4 and a[1, 2] == 100 and total == 4 + 5 + 100 + 7
    assert a.sum() == np.arange(12).sum() - 6 + 100


def test_a_borrowed_strided_view_keeps_its_strides():
    a = np.arange(12.0).reshape(3, 4)
    total, stride = _column_sum(a, 1)
    assert total == 1 + 5 + 9 and stride == 4 * 8


def test_a_borrowed_view_is_not_reference_counted():
    assert _counted(np.zeros((2, 3))) == (True, False)
