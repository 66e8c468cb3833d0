"""Bellhop's other outputs: ray files (``.ray``), binary arrivals (``.arr`` of run type 'a'), and the
multi-source ASCII ``.arr``; with readers of our own for tests and users.

``.ray`` (ASCII, run types R and E; the toolbox's ``WriteRay2D`` layout, which arlpy and
``plotray.m`` read)::

    'title'
    freq
    NSx NSy NSz
    NALPHA NBETA
    top depth (m)
    bottom depth (m)
    'rz'
    then per ray: launch angle (deg) / n_points n_top_bounces n_bottom_bounces / n_points lines "r z" (m)

ASCII ``.arr`` (run type A): ``'2D'``, frequency, ``NSz sz...``, ``NRz rz...``, ``NRr rr...`` (m), then per
source: the largest arrival count, then per receiver (depth-major) its count and one line per arrival:
``|A| phase_deg delay_re delay_im src_angle_deg rcv_angle_deg n_top n_bot``. On an irregular grid
(RunType position 5 'I': receiver i at depth i and range i, as many depths as ranges) the header is the
same and each source has one receiver block per pair, in order (Bellhop's ``NRz_per_range = 1``).

Binary ``.arr`` (run type a): the same items as Fortran unformatted sequential records (each framed by
its int32 byte count): ``'2D'`` (4 chars), frequency (float32), ``NSz`` + depths (int32, float32),
``NRz`` + depths, ``NRr`` + ranges (int32, float64 m), per source the largest count (int32), per
receiver its count (int32) and per arrival one record of eight float32: ``|A|, phase_deg``, delay
(complex64: re, im), ``src_angle, rcv_angle`` (deg), ``n_top, n_bot`` (the bounce counts as reals, as the
toolbox's ``WriteArrivalsBinary`` writes them "for fast reading in Matlab"; ``read_arrivals_bin.m``
reads the same fields).
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from acoustix.errors import AcoustixError


def write_ray(path, title: str, frequency_hz: float, n_sources: int, rays, top_depth_m: float, bottom_depth_m: float) -> None:
    """``rays``: list of (launch_angle_deg, range_m [n], depth_m [n], n_top, n_bottom)."""
    out = [f"'{title}'", f"{frequency_hz:.6f}", f"1 1 {n_sources}", f"{len(rays)} 1", f"{top_depth_m:.6f}", f"{bottom_depth_m:.6f}",
           "'rz'"]
    for ang, r, z, nt, nb in rays:
        r, z = np.asarray(r, float), np.asarray(z, float)
        out.append(f"{ang:.6f}")
        out.append(f"{r.size} {int(nt)} {int(nb)}")
        out.extend(f"{a:.6f} {b:.6f}" for a, b in zip(r, z))
    Path(path).write_text("\n".join(out) + "\n")


def read_ray(path) -> list[dict]:
    """Read a 2-D ``.ray``: [{launch_angle_deg, n_top, n_bottom, range_m, depth_m}]."""
    lines = Path(path).read_text().splitlines()
    if len(lines) < 7 or lines[6].strip().strip("'") != "rz":
        raise AcoustixError(f"{path}: not a 2-D .ray file (expected 'rz' on line 7)")
    rays, i = [], 7
    while i < len(lines) and lines[i].strip():
        ang = float(lines[i])
        n, nt, nb = (int(v) for v in lines[i + 1].split()[:3])
        pts = np.array([[float(v) for v in ln.split()[:2]] for ln in lines[i + 2:i + 2 + n]]).reshape(-1, 2)
        rays.append(dict(launch_angle_deg=ang, n_top=nt, n_bottom=nb, range_m=pts[:, 0], depth_m=pts[:, 1]))
        i += 2 + n
    return rays


def _n_receivers(path, rd, rr, irregular: bool) -> int:
    if irregular and rd.size != rr.size:
        raise AcoustixError(f"{path}: an irregular grid needs as many depths as ranges, got {rd.size} and {rr.size}")
    return rd.size if irregular else rd.size * rr.size


def write_arr_ascii(path, frequency_hz: float, source_depths_m, depths_m, ranges_m, per_source: list[list[dict]], *,
                    irregular: bool = False) -> None:
    """Multi-source ASCII ``.arr``; ``per_source[i]`` is depth-major receiver records (as from
    :func:`acoustix.io.bellhop.arrivals_to_records`), or with ``irregular`` one record per
    (depth i, range i) pair."""
    sd, rd, rr = (np.atleast_1d(np.asarray(v, float)) for v in (source_depths_m, depths_m, ranges_m))
    n_rec = _n_receivers(path, rd, rr, irregular)
    lines = ["'2D'", f"{frequency_hz:.6f}", f"{sd.size} " + " ".join(f"{v:.6f}" for v in sd),
             f"{rd.size} " + " ".join(f"{v:.6f}" for v in rd), f"{rr.size} " + " ".join(f"{v:.6f}" for v in rr)]
    for recs in per_source:
        if len(recs) != n_rec:
            raise AcoustixError(f"{path}: {len(recs)} receivers, expected {n_rec}")
        lines.append(str(max((len(r["arrivals"]) for r in recs), default=0)))
        for rec in recs:
            lines.append(str(len(rec["arrivals"])))
            for a in rec["arrivals"]:
                lines.append(f"{a['amplitude']:.8e} {np.degrees(a['phase_rad']):.6f} {a['delay_s']:.12e} 0.0 "
                             f"{a['launch_angle_deg']:.6f} {a['arrival_angle_deg']:.6f} {a['n_surface']} {a['n_bottom']}")
    Path(path).write_text("\n".join(lines) + "\n")


def _record(payload: bytes) -> bytes:
    n = struct.pack("<i", len(payload))
    return n + payload + n


def write_arr_binary(path, frequency_hz: float, source_depths_m, depths_m, ranges_m, per_source: list[list[dict]], *,
                     irregular: bool = False) -> None:
    """Binary ``.arr`` (run type 'a'; layout in the module docstring; ``irregular`` as for
    :func:`write_arr_ascii`)."""
    sd, rd, rr = (np.atleast_1d(np.asarray(v, float)) for v in (source_depths_m, depths_m, ranges_m))
    n_rec = _n_receivers(path, rd, rr, irregular)
    out = [_record(b"'2D'"), _record(np.float32(frequency_hz).tobytes()),
           _record(np.int32(sd.size).tobytes() + sd.astype(np.float32).tobytes()),
           _record(np.int32(rd.size).tobytes() + rd.astype(np.float32).tobytes()),
           _record(np.int32(rr.size).tobytes() + rr.astype(np.float64).tobytes())]
    for recs in per_source:
        if len(recs) != n_rec:
            raise AcoustixError(f"{path}: {len(recs)} receivers, expected {n_rec}")
        out.append(_record(np.int32(max((len(r["arrivals"]) for r in recs), default=0)).tobytes()))
        for rec in recs:
            out.append(_record(np.int32(len(rec["arrivals"])).tobytes()))
            for a in rec["arrivals"]:
                out.append(_record(np.array([a["amplitude"], np.degrees(a["phase_rad"])], np.float32).tobytes()
                                   + np.array([a["delay_s"], 0.0], np.float32).tobytes()
                                   + np.array([a["launch_angle_deg"], a["arrival_angle_deg"], a["n_surface"], a["n_bottom"]],
                                              np.float32).tobytes()))
    Path(path).write_bytes(b"".join(out))


def _positions(rd, rr, irregular: bool) -> list[tuple[float, float]]:
    """(depth, range) of each receiver block in file order."""
    return list(zip(rd, rr)) if irregular else [(z, r) for z in rd for r in rr]


def read_arr_any(path, irregular: bool | None = None) -> dict:
    """Read an ASCII or binary 2-D ``.arr`` (every source): {frequency_hz, source_depths_m,
    receiver_depths_m, receiver_ranges_m, irregular, sources: [[{depth_m, range_m, arrivals: [...]}]]}.

    ``irregular``: the receiver grid (True: receiver i at depth i and range i, Bellhop's 'I'); None
    (default): rectilinear, or irregular where the file holds exactly one block per (depth, range)
    pair and not a block per depth x range (the header does not say which)."""
    if irregular is None:
        try:
            return read_arr_any(path, False)
        except AcoustixError:
            try:
                return read_arr_any(path, True)
            except AcoustixError:
                pass
            raise
    b = Path(path).read_bytes()
    if b[:4] == struct.pack("<i", 4) and b[4:8] == b"'2D'":
        try:
            return _read_arr_binary(path, b, irregular)
        except (struct.error, IndexError, ValueError) as e:
            raise AcoustixError(f"{path}: truncated or malformed binary .arr ({e})") from None
    toks = b.decode("ascii", "replace").split()
    if not toks or toks[0].strip("'") != "2D":
        raise AcoustixError(f"{path}: expected a 2-D arrivals file starting with '2D'")
    i = 1
    freq = float(toks[i]); i += 1
    vec = []
    for _ in range(3):
        n = int(toks[i]); vec.append([float(t) for t in toks[i + 1:i + 1 + n]]); i += 1 + n
    sd, rd, rr = vec
    if irregular and len(rd) != len(rr):
        raise AcoustixError(f"{path}: an irregular grid needs as many depths as ranges, got {len(rd)} and {len(rr)}")
    sources = []
    try:
        for _ in sd:
            i += 1
            recs = []
            for z, r in _positions(rd, rr, irregular):
                n = int(float(toks[i])); i += 1
                arr = []
                for _ in range(n):
                    v = toks[i:i + 8]; i += 8
                    if len(v) < 8:
                        raise IndexError("arrival line cut short")
                    arr.append(dict(amplitude=float(v[0]), phase_rad=float(np.radians(float(v[1]))), delay_s=float(v[2]),
                                    launch_angle_deg=float(v[4]), arrival_angle_deg=float(v[5]), n_surface=int(float(v[6])),
                                    n_bottom=int(float(v[7]))))
                recs.append(dict(depth_m=z, range_m=r, arrivals=arr))
            sources.append(recs)
    except (IndexError, ValueError) as e:
        raise AcoustixError(f"{path}: truncated or malformed .arr for a {'irregular' if irregular else 'rectilinear'} grid ({e})") from None
    if i != len(toks):
        raise AcoustixError(f"{path}: {len(toks) - i} values left after the last receiver of a "
                            f"{'irregular' if irregular else 'rectilinear'} grid")
    return dict(frequency_hz=freq, source_depths_m=sd, receiver_depths_m=rd, receiver_ranges_m=rr, irregular=irregular, sources=sources)


def _read_arr_binary(path, b: bytes, irregular: bool) -> dict:
    pos = 0

    def rec() -> bytes:
        nonlocal pos
        (n,) = struct.unpack_from("<i", b, pos)
        body = b[pos + 4:pos + 4 + n]
        pos += 8 + n
        return body

    rec()
    freq = float(np.frombuffer(rec(), np.float32)[0])
    vecs = []
    for dt in (np.float32, np.float32, np.float64):
        r = rec()
        n = int(np.frombuffer(r[:4], np.int32)[0])
        vecs.append(np.frombuffer(r[4:], dt)[:n].astype(float).tolist())
    sd, rd, rr = vecs
    if irregular and len(rd) != len(rr):
        raise AcoustixError(f"{path}: an irregular grid needs as many depths as ranges, got {len(rd)} and {len(rr)}")
    sources = []
    for _ in sd:
        rec()
        recs = []
        for z, r in _positions(rd, rr, irregular):
            n = int(np.frombuffer(rec(), np.int32)[0])
            arr = []
            for _ in range(n):
                body = rec()
                if len(body) != 32:
                    raise AcoustixError(f"{path}: arrival record of {len(body)} bytes, expected 32 (eight float32)")
                f = np.frombuffer(body, np.float32)
                arr.append(dict(amplitude=float(f[0]), phase_rad=float(np.radians(f[1])), delay_s=float(f[2]),
                                launch_angle_deg=float(f[4]), arrival_angle_deg=float(f[5]), n_surface=int(round(float(f[6]))),
                                n_bottom=int(round(float(f[7])))))
            recs.append(dict(depth_m=z, range_m=r, arrivals=arr))
        sources.append(recs)
    if pos != len(b):
        raise AcoustixError(f"{path}: {len(b) - pos} bytes left after the last receiver of a {'irregular' if irregular else 'rectilinear'} grid")
    return dict(frequency_hz=freq, source_depths_m=sd, receiver_depths_m=rd, receiver_ranges_m=rr, irregular=irregular, sources=sources)
