"""Arrivals as a table, and the channel impulse response they make (for arlpy users).

:func:`arrivals_table` turns arrivals (the JSON layout of ``acoustix arrivals``, a ``.arr`` file, or
:class:`~acoustix.rays.eigenrays.Eigenrays` with its receivers) into a NumPy record array with one row
per arrival and arlpy's columns in SI units; :func:`to_dataframe` makes it a pandas DataFrame (pandas is
optional: ``pip install 'acoustix[arlpy]'``). :func:`impulse_response` places each arrival's complex
amplitude at its delay, sampled at ``fs`` (arlpy's ``arrivals_to_impulse_response``).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from acoustix.errors import AcoustixError

__all__ = ["ARRIVAL_FIELDS", "arrivals_table", "impulse_response", "to_dataframe"]

ARRIVAL_FIELDS = [
    ("tx_depth_ndx", "i4"), ("rx_depth_ndx", "i4"), ("rx_range_ndx", "i4"),
    ("tx_depth_m", "f8"), ("rx_depth_m", "f8"), ("rx_range_m", "f8"), ("arrival_number", "i4"),
    ("arrival_amplitude", "c16"), ("time_of_arrival_s", "f8"), ("angle_of_departure_deg", "f8"),
    ("angle_of_arrival_deg", "f8"), ("surface_bounces", "i4"), ("bottom_bounces", "i4"),
]


def arrivals_table(arrivals, source_depth_m: float | None = None) -> np.recarray:
    """One row per arrival (fields :data:`ARRIVAL_FIELDS`; angles from horizontal, positive down;
    ``arrival_amplitude`` = ``|A| exp(i phase)``, the pressure re 1 m of the arrival).

    ``arrivals``: a path to a ``.arr`` (ASCII or binary, every source), a dict in the JSON layout of
    ``acoustix arrivals`` (``{source_depth_m, receivers: [{range_m, depth_m, arrivals: [...]}]}``), or
    such a list of receiver records (with ``source_depth_m``).
    """
    sources = []
    if isinstance(arrivals, (str, Path)):
        from acoustix.io.bellhop_out import read_arr_any

        d = read_arr_any(arrivals)
        sources = list(zip(d["source_depths_m"], d["sources"]))
    elif isinstance(arrivals, dict) and "receivers" in arrivals:
        sources = [(float(arrivals.get("source_depth_m", source_depth_m if source_depth_m is not None else math.nan)), arrivals["receivers"])]
    elif isinstance(arrivals, list):
        sources = [(math.nan if source_depth_m is None else float(source_depth_m), arrivals)]
    else:
        raise AcoustixError(f"arrivals_table: expected a .arr path, an arrivals dict or a list of receiver records, got {type(arrivals).__name__}")
    rows = []
    for js, (zs, recs) in enumerate(sources):
        depths = sorted({float(r["depth_m"]) for r in recs})
        ranges = sorted({float(r["range_m"]) for r in recs})
        for rec in recs:
            kz, kr = depths.index(float(rec["depth_m"])), ranges.index(float(rec["range_m"]))
            for n, a in enumerate(rec["arrivals"]):
                rows.append((js, kz, kr, zs, float(rec["depth_m"]), float(rec["range_m"]), n,
                             a["amplitude"] * np.exp(1j * a["phase_rad"]), a["delay_s"], a["launch_angle_deg"],
                             a["arrival_angle_deg"], a["n_surface"], a["n_bottom"]))
    return np.rec.array(rows, dtype=ARRIVAL_FIELDS) if rows else np.recarray(0, dtype=ARRIVAL_FIELDS)


def to_dataframe(table):
    """The table as a pandas DataFrame (needs pandas: ``pip install 'acoustix[arlpy]'``)."""
    try:
        import pandas as pd
    except ImportError:
        raise AcoustixError("to_dataframe needs pandas; install it with `pip install pandas` (or the extra 'acoustix[arlpy]')") from None
    table = table if isinstance(table, np.ndarray) else arrivals_table(table)
    return pd.DataFrame({name: table[name] for name, _ in ARRIVAL_FIELDS})


def impulse_response(arrivals, fs: float, *, abs_time: bool = False, n_samples: int | None = None) -> np.ndarray:
    """Complex impulse response [n] of the arrivals of one receiver, sampled at ``fs`` (Hz).

    Each arrival's complex amplitude is added at the sample nearest its delay; time 0 is the first
    arrival (or the emission, with ``abs_time``). ``arrivals``: a table (rows of one receiver) or a
    list of arrival dicts. ``n_samples``: length (default: up to the last arrival).
    """
    if not fs > 0:
        raise AcoustixError(f"impulse_response: fs must be > 0 Hz, got {fs}")
    if isinstance(arrivals, np.ndarray):
        t = np.asarray(arrivals["time_of_arrival_s"], float)
        a = np.asarray(arrivals["arrival_amplitude"], complex)
    else:
        t = np.array([x["delay_s"] for x in arrivals], float)
        a = np.array([x["amplitude"] * np.exp(1j * x["phase_rad"]) for x in arrivals], complex)
    if t.size == 0:
        return np.zeros(n_samples or 0, complex)
    t0 = 0.0 if abs_time else float(t.min())
    k = np.rint((t - t0) * fs).astype(np.int64)
    n = int(k.max()) + 1 if n_samples is None else int(n_samples)
    ir = np.zeros(n, complex)
    keep = k < n
    np.add.at(ir, k[keep], a[keep])
    return ir
