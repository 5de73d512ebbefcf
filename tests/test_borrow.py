"""``borrow``: a view of the same memory, without a reference count."""

import numba as nb
import numpy as np

from ffrepro.kernels.borrow import borrow


@nb.njit
def _write_through(a, i, j, value):
    row = borrow(a[i])
    row[j] = value
    return row.shape[0], row.sum()


@nb.njit
def _column_sum(a, j):
    col = borrow(a[:, j])  # strided: the strides are kept
    return col.sum(), col.strides[0]


@nb.njit
def _borrowed(a):
    return borrow(a)


def test_a_borrowed_row_reads_and_writes_the_parent():
    a = np.arange(12, dtype=np.int64).reshape(3, 4)
    n, total = _write_through(a, 1, 2, 100)
    assert n == 4 and a[1, 2] == 100 and total == 4 + 5 + 100 + 7
    assert a.sum() == np.arange(12).sum() - 6 + 100


def test_a_borrowed_strided_view_keeps_its_strides():
    a = np.arange(12.0).reshape(3, 4)
    total, stride = _column_sum(a, 1)
    assert total == 1 + 5 + 9 and stride == 4 * 8


def test_a_borrowed_view_does_not_own_its_memory():
    a = np.arange(5.0)
    borrowed = _borrowed(a)
    # boxed for Python, a view without a MemInfo has no owner: it does not own its data and has
    # no base object to keep alive (an ordinary view would have one)
    assert borrowed.base is None and not borrowed.flags.owndata
    np.testing.assert_array_equal(borrowed, a)
