"""A pytree as static data of a compiled function, compared and hashed by value.

A jitted function's static arguments (and a pytree's aux data) key JAX's cache of compiled
programs by equality and hash; arrays have neither. :class:`Static` wraps a pytree of arrays
(a vehicle) so that two wrappers are equal when the trees have the same structure and the
same leaves, bit for bit: the leaves are then constants of the compiled program (folded by
XLA), and equal values share one compilation.
"""

from __future__ import annotations

import jax
import numpy as np

__all__ = ["Static"]


class Static:
    """``tree`` as static data: equal to another :class:`Static` when its structure and every
    leaf's shape, dtype and bytes are equal; the hash is computed once."""

    __slots__ = ("tree", "_key", "_hash")

    def __init__(self, tree):
        leaves, treedef = jax.tree_util.tree_flatten(tree)
        arrays = [np.asarray(a) for a in leaves]
        self.tree = tree
        self._key = (treedef, tuple((a.shape, a.dtype.str, a.tobytes()) for a in arrays))
        self._hash = hash(self._key)

    def __eq__(self, other):
        return isinstance(other, Static) and (other is self or other._key == self._key)

    def __hash__(self):
        return self._hash
