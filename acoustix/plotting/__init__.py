"""Figures. Plotting sits at the edge: it takes arrays computed by the core and draws them.

One module per subject (:mod:`~acoustix.plotting.rays`, :mod:`~acoustix.plotting.maps`, :mod:`~acoustix.plotting.tl`, :mod:`~acoustix.plotting.arrivals`,
:mod:`~acoustix.plotting.signals`, :mod:`~acoustix.plotting.localisation`,
:mod:`~acoustix.plotting.chain`, :mod:`~acoustix.plotting.calibration`, :mod:`~acoustix.plotting.navigation`); each is imported on use (matplotlib is slow to import).
"""

__all__ = ["arrivals", "calibration", "chain", "localisation", "maps", "navigation", "rays", "signals", "tl"]
