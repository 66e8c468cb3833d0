"""Bellhop's binary shade file (``.shd``): a transmission-loss field, in the Acoustics Toolbox layout.

Direct-access records of ``LRecl`` 4-byte words (little-endian), ``LRecl = max(41, 2 Nfreq,
2 Ntheta, NSx, NSy, NSz, NRz, 2 NRr)``:

=========  =======================================================================================
record 0   ``LRecl`` (int32), title (80 characters)
record 1   plot type (10 characters: ``'rectilin  '`` or ``'irregular '``)
record 2   ``Nfreq, Ntheta, NSx, NSy, NSz, NRz, NRr`` (int32), ``freq0``, ``atten`` (float64)
record 3   frequencies (float64 [Nfreq])
record 4   bearings theta (float64 [Ntheta], degrees; 0 in 2-D)
record 5-7 source x, y (float32, km; 0 in 2-D) and source depths (float32 [NSz], m)
record 8   receiver depths (float32 [NRz], m)
record 9   receiver ranges (**float64** [NRr], m; this Bellhop version, commit 4751085)
record 10+ one record per (source depth, receiver depth), source-major: ``2 NRr`` float32, the
           complex pressure as (re, im) pairs (an irregular grid: one record per source)
=========  =======================================================================================

(The layout of the reference files in ``shared/reference/bellhop/tl``; arlpy's reader takes the
ranges as float32 and gets them wrong.)
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from acoustix.errors import AcoustixError


@dataclass(frozen=True)
class ShadeFile:
    """A decoded ``.shd``: pressure complex64 [n_sources, n_depths, n_ranges] (Bellhop's sign
    convention), depths and ranges in m, source depths in m, frequency in Hz."""

    title: str
    plot_type: str
    frequency_hz: float
    source_depths_m: np.ndarray
    receiver_depths_m: np.ndarray
    receiver_ranges_m: np.ndarray
    pressure: np.ndarray
    attenuation: float = 0.0

    @property
    def tl_db(self) -> np.ndarray:
        """``-20 log10 |p|`` [n_sources, n_depths, n_ranges] (inf where p = 0)."""
        a = np.abs(self.pressure).astype(float)
        with np.errstate(divide="ignore"):
            return -20.0 * np.log10(a)


def write_shd(path, title: str, frequency_hz: float, source_depths_m, receiver_depths_m, receiver_ranges_m, pressure,
              plot_type: str = "rectilin", attenuation: float = 0.0) -> None:
    """Write a 2-D ``.shd`` (layout in the module docstring). ``pressure`` [n_sources, n_depths, n_ranges]
    (or [n_depths, n_ranges] for one source), complex."""
    sz = np.atleast_1d(np.asarray(source_depths_m, np.float32))
    rz = np.atleast_1d(np.asarray(receiver_depths_m, np.float32))
    rr = np.atleast_1d(np.asarray(receiver_ranges_m, np.float64))
    p = np.asarray(pressure, np.complex64)
    if p.ndim == 2:
        p = p[None]
    # an irregular grid (receiver i at depth i, range i) holds one record per source
    n_rows = 1 if plot_type.startswith("irregular") else rz.size
    if p.shape != (sz.size, n_rows, rr.size):
        raise AcoustixError(f"{path}: pressure has shape {p.shape}, expected (sources, depths, ranges) = "
                            f"({sz.size}, {n_rows}, {rr.size})")
    lrecl = max(41, 2, 2, 1, 1, sz.size, rz.size, 2 * rr.size)
    nbytes = 4 * lrecl

    def rec(payload: bytes) -> bytes:
        if len(payload) > nbytes:
            raise AcoustixError(f"{path}: record of {len(payload)} bytes exceeds the record length {nbytes}")
        return payload + b"\0" * (nbytes - len(payload))

    text = lambda s, n: s.encode("ascii", "replace")[:n].ljust(n)  # noqa: E731
    out = [
        rec(np.int32(lrecl).tobytes() + text(title, 80)),
        rec(text(plot_type, 10)),
        rec(np.array([1, 1, 1, 1, sz.size, rz.size, rr.size], np.int32).tobytes()
            + np.array([frequency_hz, attenuation], np.float64).tobytes()),
        rec(np.array([frequency_hz], np.float64).tobytes()),
        rec(np.zeros(1, np.float64).tobytes()),
        rec(np.zeros(1, np.float32).tobytes()),
        rec(np.zeros(1, np.float32).tobytes()),
        rec(sz.tobytes()),
        rec(rz.tobytes()),
        rec(rr.tobytes()),
    ]
    inter = np.empty((sz.size, n_rows, 2 * rr.size), np.float32)
    inter[..., 0::2] = p.real
    inter[..., 1::2] = p.imag
    out += [rec(row.tobytes()) for row in inter.reshape(-1, 2 * rr.size)]
    Path(path).write_bytes(b"".join(out))


def read_shd(path) -> ShadeFile:
    """Read a 2-D ``.shd`` written by Bellhop or :func:`write_shd` (one frequency and bearing)."""
    path = Path(path)
    if not path.exists():
        raise AcoustixError(f"{path}: no such file")
    b = path.read_bytes()
    if len(b) < 4 * 41 * 10:
        raise AcoustixError(f"{path}: too short for a .shd file ({len(b)} bytes)")
    lrecl = int(np.frombuffer(b[:4], np.int32)[0])
    if lrecl < 41 or len(b) % (4 * lrecl):
        raise AcoustixError(f"{path}: not a .shd file (record length {lrecl} words does not divide {len(b)} bytes)")
    n = 4 * lrecl
    rec = lambda i: b[i * n:(i + 1) * n]  # noqa: E731
    title = rec(0)[4:84].decode("ascii", "replace").strip()
    plot_type = rec(1)[:10].decode("ascii", "replace").strip()
    counts = np.frombuffer(rec(2)[:28], np.int32)
    nfreq, ntheta, nsx, nsy, nsz, nrz, nrr = (int(v) for v in counts)
    freq0, atten = (float(v) for v in np.frombuffer(rec(2)[28:44], np.float64))
    if nfreq != 1 or ntheta != 1 or nsx != 1 or nsy != 1:
        raise AcoustixError(f"{path}: only 2-D single-frequency files are read (Nfreq={nfreq}, Ntheta={ntheta}, "
                            f"NSx={nsx}, NSy={nsy})")
    sz = np.frombuffer(rec(7)[:4 * nsz], np.float32).astype(float)
    rz = np.frombuffer(rec(8)[:4 * nrz], np.float32).astype(float)
    rr = np.frombuffer(rec(9)[:8 * nrr], np.float64).astype(float)
    n_rec = len(b) // n
    n_rows = 1 if plot_type.startswith("irregular") else nrz
    if n_rec < 10 + nsz * n_rows:
        raise AcoustixError(f"{path}: {n_rec} records, expected {10 + nsz * n_rows} for {nsz} sources x {n_rows} depths")
    rows = np.stack([np.frombuffer(rec(10 + i)[:8 * nrr], np.float32) for i in range(nsz * n_rows)])
    p = (rows[:, 0::2] + 1j * rows[:, 1::2]).astype(np.complex64).reshape(nsz, n_rows, nrr)
    return ShadeFile(title, plot_type, freq0, sz, rz, rr, p, atten)
