"""Studies of the seed report: the calibration of AUViking's unknowns to the seed's figures
(``calibration``) and the reproduction of its results (``reproduction``, ``reproduction_plots``).

The highest library layer: it builds on the core, ``identification`` and ``auvjax.design``;
only ``auvjax.commands`` sits above it. Importing this package imports none of them.
"""
