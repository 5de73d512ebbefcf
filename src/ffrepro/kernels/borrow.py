"""Array views without a reference count, for the per-step inner loops.

Numba counts references to every array it passes around: an atomic update of the array's
``MemInfo`` each time a value flows into an inlined rule and out again. All lanes' rows are views
of one parent array, so both threads update the *same* counter every step and the cache line
bounces between the cores. :func:`borrow` returns a view with no ``MemInfo``: the counts become
no-ops.

Nothing keeps a borrowed view's memory alive, so the rule is:

- borrow only what an argument of the function holds (a row of ``rt.q``), or a named local copy
  that is used again after the last use of the view (the lane functions write their copies back
  at the end, which is what keeps them alive);
- never borrow a temporary (``borrow(a.copy())`` reads freed memory);
- never return, store or hand a borrowed view to Python.
"""

from __future__ import annotations

from numba.core import types
from numba.extending import intrinsic
from numba.np.arrayobj import make_array, populate_array


@intrinsic
def borrow(typingctx, arr):
    """``arr`` as a view that is not reference-counted (see the module docstring)."""
    if not isinstance(arr, types.Array):
        return None

    def codegen(context, builder, sig, args):
        src = make_array(sig.args[0])(context, builder, args[0])
        out = make_array(sig.return_type)(context, builder)
        populate_array(
            out,
            data=src.data,
            shape=src.shape,
            strides=src.strides,
            itemsize=src.itemsize,
            meminfo=None,
        )
        return out._getvalue()

    return arr(arr), codegen
