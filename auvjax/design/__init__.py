"""Design: batched sweeps of vehicle variants, design by gradient, and their plots.

A layer above the core (``auvjax`` itself) and beside ``identification``: ``sweep`` (variants
from ``--vary`` grids or tables, sharded batch-last runs, resumable CSV), ``gradient`` (design
variables optimised by BFGS through the simulator, grid search), ``plots``. Importing this
package imports none of them.
"""
