"""Bellhop file formats: read 2-D ``.env`` (+ ``.bty``, ``.ati``, ``.sbp``) inputs, write arrivals as
ASCII ``.arr`` and JSON. (``.shd``: :mod:`acoustix.io.shd`; ``.ray``, binary ``.arr``, ``.prt``:
:mod:`acoustix.io.bellhop_out`.)

The ``.env`` subset read is listed in :func:`read_env`; anything else is an :class:`AcoustixError`
naming the file, the line and the option.
"""

from __future__ import annotations

import json
import math
import shlex
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from acoustix.errors import AcoustixError


@dataclass(frozen=True)
class BellhopCase:
    """A parsed ``.env``: the environment plus the run settings.

    run_type: Bellhop's first RunType letter (R, E, A, a, C, S, I); run_options: the whole RunType
    string; beam: 'hat' (beam types G, g) or 'gaussian' (B, b); receiver_grid: 'rectilinear' or
    'irregular' (receiver i at depth i and range i); source_pattern: (angles_deg [n], level_db [n])
    from the ``.sbp`` file, or None; notes: lines for the ``.prt`` log (what was read, how).
    """

    title: str
    environment: object  # acoustix.environment.Environment
    source_depths_m: np.ndarray
    receiver_depths_m: np.ndarray
    receiver_ranges_m: np.ndarray
    run_type: str
    n_beams: int
    angle_min_deg: float
    angle_max_deg: float
    step_m: float
    zbox_m: float
    rbox_m: float
    run_options: str = ""
    beam: str = "hat"
    receiver_grid: str = "rectilinear"
    source_pattern: tuple | None = None
    notes: tuple = ()

    @property
    def coherence(self) -> str:
        """'coherent', 'semicoherent' or 'incoherent' for run types C, S, I."""
        return {"C": "coherent", "S": "semicoherent", "I": "incoherent"}.get(self.run_type, "coherent")


class _Lines:
    def __init__(self, path: Path):
        self.path = path
        try:
            self.lines = path.read_text(encoding="utf-8").splitlines()
        except UnicodeDecodeError as exc:
            raise AcoustixError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start}); expected a Bellhop input file") from None
        except IsADirectoryError:
            raise AcoustixError(f"{path}: is a directory, expected a Bellhop input file") from None
        except OSError as exc:
            raise AcoustixError(f"{path}: cannot read: {exc.strerror}") from None
        self.i = 0

    def next(self, what: str) -> tuple[list[str], int]:
        while self.i < len(self.lines):
            raw = self.lines[self.i]
            self.i += 1
            body = raw.split("!")[0] if "'" not in raw.split("!")[0] or raw.count("'") % 2 == 0 else raw
            body = body.split("/")[0] if "/" in body else body
            if body.strip():
                try:
                    return shlex.split(body.replace(",", " ")), self.i
                except ValueError:
                    return body.split(), self.i
            if raw.strip().startswith("/"):
                return [], self.i
        raise AcoustixError(f"{self.path}: ended early; expected {what}")

    def err(self, line: int, msg: str) -> AcoustixError:
        return AcoustixError(f"{self.path}: line {line}: {msg}")

    def numbers(self, what: str, n_min: int = 1) -> tuple[list[float], int]:
        toks, ln = self.next(what)
        try:
            vals = [float(t) for t in toks]
        except ValueError:
            raise self.err(ln, f"expected {what} (numbers), got {' '.join(toks)!r}") from None
        if len(vals) < n_min:
            raise self.err(ln, f"expected {what}: at least {n_min} number(s), got {len(vals)}")
        return vals, ln


def _fill(vals: list[float], n: int) -> np.ndarray:
    """Bellhop's vector input: n values, or the first and last of a linear ramp ('x1 xn /')."""
    if n <= 0:
        return np.zeros(0)
    if len(vals) >= n:
        return np.asarray(vals[:n], float)
    if len(vals) == 1:
        return np.full(n, vals[0])
    return np.linspace(vals[0], vals[-1], n)


def _vector(lines: _Lines, what: str) -> np.ndarray:
    head, ln = lines.numbers(f"the number of {what}")
    from acoustix.validation import check_count

    n = check_count(head[0], f"the number of {what}", lo=1, where=f"{lines.path}: line {ln}")
    vals = head[1:]
    if len(vals) == 0:
        vals, _ = lines.numbers(what)
    return _fill(vals, n)


def read_bty(path: Path, what: str = "bathymetry"):
    """``.bty`` / ``.ati``: option ('L' linear), count, then ``range_km depth_m`` lines -> (range_m, depth_m)."""
    lines = _Lines(path)
    toks, ln = lines.next(f"the {what} option")
    opt = toks[0].strip("'") if toks else ""
    if not opt.startswith("L"):
        raise lines.err(ln, f"unsupported {what} option {opt!r}; expected 'L' (piecewise linear; curvilinear 'C' is not modelled)")
    (n, *_), ln = lines.numbers("the number of points")
    from acoustix.validation import check_count

    n = check_count(n, f"the number of {what} points", lo=1, where=f"{path}: line {ln}")
    pts = [lines.numbers("range (km) and depth (m)", 2)[0][:2] for _ in range(n)]
    arr = np.asarray(pts, float)
    return arr[:, 0] * 1000.0, arr[:, 1]


def read_sbp(path: Path):
    """``.sbp`` source beam pattern: count, then ``angle_deg level_db`` lines -> (angles_deg, level_db)."""
    lines = _Lines(path)
    (n, *_), ln = lines.numbers("the number of beam-pattern points")
    pts = np.asarray([lines.numbers("angle (deg) and level (dB)", 2)[0][:2] for _ in range(int(n))], float)
    if pts.shape[0] < 1:
        raise lines.err(ln, "expected at least one beam-pattern point")
    order = np.argsort(pts[:, 0], kind="stable")
    return pts[order, 0], pts[order, 1]


# 20 log10(e): dB per neper.
_DB_PER_NEPER = 8.685889638065035


def attenuation_db_per_wavelength(value: float, unit: str, sound_speed_m_s: float, frequency_hz: float) -> float:
    """Convert a half-space attenuation in Bellhop's unit (N, F, M, W, Q, L; Porter, *The BELLHOP
    Manual*, and the toolbox's ``CRCI``) to dB per wavelength at ``frequency_hz``.

    N: nepers/m; F: dB/(km Hz); M: dB/m; W: dB/wavelength; Q: quality factor (loss tangent
    ``1/(2Q)``); L: loss tangent. With ``delta`` the loss tangent, dB/wavelength is ``2 pi 8.686 delta``.
    """
    lam = sound_speed_m_s / frequency_hz
    if unit == "W":
        return value
    if unit == "M":
        return value * lam
    if unit == "N":
        return value * _DB_PER_NEPER * lam
    if unit == "F":
        return value * frequency_hz / 1000.0 * lam
    if unit == "Q":
        return 0.0 if value == 0 else 2.0 * np.pi * _DB_PER_NEPER / (2.0 * value)
    if unit == "L":
        return 2.0 * np.pi * _DB_PER_NEPER * value
    raise ValueError(unit)


_SSP_KINDS = {"C": "c-linear", "P": "pchip", "S": "spline", "A": "munk"}
_BEAMS = {"G": "hat", "g": "hat", "^": "hat", " ": "hat", "B": "gaussian", "b": "gaussian"}


def read_env(path) -> BellhopCase:
    """Read a Bellhop 2-D ``.env`` file into a :class:`BellhopCase`.

    Reads: one medium; SSP interpolation C, P, S (spline) or A (analytic Munk); top V, R or A
    (half-space); attenuation units N, F, M, W, Q, L; volume attenuation T (Thorp) or none; flat
    altimetry (``*`` with an all-zero ``.ati``); bottom V, R or A (fluid half-space), ``*``/``~`` for a
    piecewise-linear ``.bty``; several source and receiver depths; run types R, E, A, a, C, S, I;
    beam types G, g (geometric hat), B, b (Gaussian); a ``.sbp`` source beam pattern (``*`` as the
    third run-type letter); point source; rectilinear or irregular receiver grids. Everything else
    (elastic half-spaces, several media, reflection-coefficient files, line sources, 3-D runs,
    Cerveny beams, ...) is refused with an :class:`AcoustixError` naming the file, line and option.
    """
    from acoustix.environment import absorption, bathymetry, boundaries, make_environment, ssp

    path = Path(path)
    if not path.exists():
        raise AcoustixError(f"{path}: no such file")
    notes = []
    lines = _Lines(path)
    toks, _ = lines.next("the title")
    title = " ".join(toks)
    (freq, *_), ln = lines.numbers("the frequency (Hz)")
    if not freq > 0:
        raise lines.err(ln, f"frequency must be > 0 Hz, got {freq}")
    (nmedia, *_), ln = lines.numbers("NMEDIA")
    from acoustix.validation import check_count

    nmedia = check_count(nmedia, "NMEDIA", lo=1, hi=100, where=f"{path}: line {ln}")
    if nmedia != 1:
        raise lines.err(ln, f"NMEDIA = {int(nmedia)}: only one medium is supported")
    toks, ln = lines.next("the SSP options (e.g. 'CVW')")
    opt = (toks[0].strip("'") if toks else "").ljust(6)
    if not opt.strip() or len(opt.rstrip()) < 2:
        raise lines.err(ln, f"expected an option string like 'CVW', got {opt.strip()!r}")
    interp = _SSP_KINDS.get(opt[0])
    if interp is None:
        hint = " (2-D/3-D range-dependent SSPs are not supported)" if opt[0] in "QH" else ""
        raise lines.err(ln, f"unsupported SSP interpolation option {opt[0]!r}{hint}; supported: C, P, S, A")
    top = opt[1]
    if top not in "VRA":
        hint = " (a reflection-coefficient file .trc is not supported)" if top == "F" else ""
        raise lines.err(ln, f"unsupported top boundary option {top!r}{hint}; supported: V, R, A")
    unit = opt[2] if opt[2] != " " else "W"
    if unit not in "NFMWQL":
        raise lines.err(ln, f"unsupported attenuation unit {unit!r}; supported: N, F, M, W, Q, L")
    vol = opt[3]
    if vol not in " T":
        what = {"F": "Francois-Garrison", "B": "biological"}.get(vol, "")
        raise lines.err(ln, f"unsupported volume-attenuation option {vol!r}{' (' + what + ')' if what else ''}; supported: T (Thorp) or none")
    alt = opt[4]
    if alt not in " *~":
        raise lines.err(ln, f"unsupported altimetry option {alt!r}; supported: '*' (an .ati file) or none")
    if alt in "*~":
        ati = path.with_suffix(".ati")
        if not ati.exists():
            raise lines.err(ln, f"SSP option {opt.strip()!r} asks for an altimetry file, but {ati} does not exist")
        ar, ad = read_bty(ati, "altimetry")
        if np.any(ad != 0):
            raise lines.err(ln, f"{ati}: a non-flat surface (altimetry up to {np.max(np.abs(ad)):g} m) is not modelled "
                                "by the acoustix tracer; only a flat surface (all depths 0) is accepted")
        notes.append(f"altimetry {ati.name}: flat surface")
    top_params = None
    if top == "A":
        top_params, ln = lines.numbers("the top half-space (depth cp cs rho ap)", 4)
        if len(top_params) > 2 and top_params[2] != 0.0:
            raise lines.err(ln, f"elastic top half-space (cs = {top_params[2]}) is not supported; expected cs = 0 (fluid)")
    (nmesh, sigma, depth), ln = lines.numbers("NMESH SIGMA Z(NSSP)", 3)
    z, c, ap = [], [], []
    while True:
        vals, ln = lines.numbers("an SSP point (depth c)", 1)
        if len(vals) < 2 and interp != "munk":
            raise lines.err(ln, f"expected an SSP point 'depth c', got {vals}")
        if len(vals) > 2 and vals[2] != 0.0:
            raise lines.err(ln, f"shear speed {vals[2]} in the water column is not supported")
        z.append(vals[0])
        c.append(vals[1] if len(vals) > 1 else 0.0)
        ap.append(vals[4] if len(vals) > 4 else 0.0)
        if vals[0] >= depth:
            break
    if interp == "munk":
        prof = ssp.munk()
    else:
        if len(z) < 2:
            raise lines.err(ln, "expected at least two SSP points")
        prof = ssp.tabulated(z, c, interp)
    absorb_db_km = 0.0
    if any(v != 0.0 for v in ap):
        if len(set(ap)) > 1:
            raise lines.err(ln, "depth-dependent water attenuation is not supported (give one value at every SSP point)")
        absorb_db_km = attenuation_db_per_wavelength(ap[0], unit, float(np.mean(c)), freq) / (float(np.mean(c)) / freq) * 1000.0
        notes.append(f"water attenuation {ap[0]:g} ({unit}) = {absorb_db_km:.6g} dB/km")
    if vol == "T":
        absorb_db_km += float(absorption.thorp_db_per_km(freq))
        notes.append(f"Thorp volume attenuation: {float(absorption.thorp_db_per_km(freq)):.6g} dB/km at {freq:g} Hz")
    toks, ln = lines.next("the bottom option (e.g. 'A' 0.0)")
    bopt = (toks[0].strip("'") if toks else "").ljust(2)
    if bopt[0] not in "VRA":
        hint = {"F": " (reflection-coefficient file .brc)", "G": " (grain size)", "P": " (precalculated)"}.get(bopt[0], "")
        raise lines.err(ln, f"unsupported bottom boundary option {bopt[:1]!r}{hint}; supported: V, R, A")
    bathy = bathymetry.flat(depth)
    if bopt[1] in "*~":
        bty = path.with_suffix(".bty")
        if not bty.exists():
            raise lines.err(ln, f"bottom option {bopt.strip()!r} asks for a bathymetry file, but {bty} does not exist")
        br, bd = read_bty(bty)
        bathy = bathymetry.piecewise_linear(br, bd)
        notes.append(f"bathymetry {bty.name}: {len(br)} points, piecewise linear")
    elif bopt[1] != " ":
        raise lines.err(ln, f"unsupported bottom option {bopt.strip()!r}")
    if len(toks) > 1:
        try:
            rough = float(toks[1])
        except ValueError:
            rough = 0.0
        if rough != 0.0:
            notes.append(f"bottom roughness {rough:g} m ignored (as Bellhop does)")
    kinds = {"V": "vacuum", "R": "rigid", "A": "fluid"}

    def half_space(vals, where, ln_):
        cs_ = vals[2] if len(vals) > 2 else 0.0
        if cs_ != 0.0:
            raise lines.err(ln_, f"elastic {where} (cs = {cs_} m/s) is not supported; expected cs = 0 (fluid half-space)")
        ap_ = vals[4] if len(vals) > 4 else 0.0
        rho = vals[3] if len(vals) > 3 else 1.0
        return boundaries.boundary("fluid", vals[1], rho, attenuation_db_per_wavelength(ap_, unit, vals[1], freq))

    if bopt[0] == "A":
        vals, ln = lines.numbers("the bottom half-space (depth cp cs rho ap)", 2)
        bottom = half_space(vals, "bottom", ln)
    else:
        bottom = boundaries.boundary(kinds[bopt[0]])
    surface = half_space(top_params, "top half-space", ln) if top == "A" else boundaries.boundary(kinds[top])
    env = make_environment(prof, bathy, surface, bottom, frequency_hz=freq, absorption_db_per_km=absorb_db_km)
    sd = _vector(lines, "source depths (m)")
    rd = _vector(lines, "receiver depths (m)")
    rr = _vector(lines, "receiver ranges (km)") * 1000.0
    toks, ln = lines.next("the run type")
    run_options = toks[0].strip("'") if toks else ""
    ro = run_options.ljust(6)
    run_type = ro[0]
    if run_type not in ("R", "E", "A", "a", "C", "S", "I"):
        raise lines.err(ln, f"unsupported run type {run_type!r}; supported: R, E, A, a, C, S, I")
    beam = _BEAMS.get(ro[1])
    if beam is None:
        raise lines.err(ln, f"unsupported beam type {ro[1]!r} in RunType {run_options!r}; supported: G, g (geometric hat), B, b (Gaussian)")
    if ro[3] not in " R":
        raise lines.err(ln, f"unsupported source type {ro[3]!r} in RunType {run_options!r}; only a point source ('R') is supported")
    if ro[4] not in " RI":
        raise lines.err(ln, f"unsupported receiver grid {ro[4]!r} in RunType {run_options!r}; supported: R (rectilinear), I (irregular)")
    if ro[5] not in " 2":
        raise lines.err(ln, f"RunType {run_options!r} asks for a 3-D run ({ro[5]!r}); only 2-D runs are supported")
    grid = "irregular" if ro[4] == "I" else "rectilinear"
    if grid == "irregular" and len(rd) != len(rr):
        raise lines.err(ln, f"irregular receiver grid needs as many depths as ranges, got {len(rd)} and {len(rr)}")
    pattern = None
    if ro[2] == "*":
        sbp = path.with_suffix(".sbp")
        if not sbp.exists():
            raise lines.err(ln, f"RunType {run_options!r} asks for a source beam pattern, but {sbp} does not exist")
        pattern = read_sbp(sbp)
        notes.append(f"source beam pattern {sbp.name}: {len(pattern[0])} points")
    elif ro[2] != " ":
        raise lines.err(ln, f"unsupported beam-pattern option {ro[2]!r} in RunType {run_options!r}; expected '*' or blank")
    (nbeams, *_), ln = lines.numbers("NBEAMS")
    from acoustix.validation import check_bellhop_case, check_count

    nbeams = check_count(nbeams, "NBEAMS (0: Bellhop's default)", lo=0, where=f"{path}: line {ln}")
    ang, ln = lines.numbers("ALPHA1 ALPHA2 (degrees)", 2)
    box, ln = lines.numbers("STEP ZBOX RBOX", 3)
    bmax = float(np.max(np.asarray(bathy.depth_m)))
    step = box[0] if box[0] > 0 else bmax / 10.0  # Bellhop's default
    if nbeams <= 0:
        # Bellhop's default fan: 0.3 r_max f / c0 beams, at least 300
        c0 = float(np.asarray(ssp.sound_speed(prof, float(sd[0]))))
        nbeams = max(int(0.3 * float(np.max(rr)) * freq / c0), 300)
        notes.append(f"NBEAMS = 0: {nbeams} beams (Bellhop's default)")
    case = BellhopCase(title, env, sd, rd, rr, run_type, nbeams, ang[0], ang[1], step, box[1], box[2] * 1000.0,
                       run_options=run_options, beam=beam, receiver_grid=grid, source_pattern=pattern, notes=tuple(notes))
    check_bellhop_case(case, path)
    return case


def _sorted_arrival_fields(eig):
    """(valid slots [n, slots] in delay order, the seven JSON fields [n, slots] each in that order):
    each receiver's valid slots first, by delay (stable)."""
    d = {k: np.asarray(getattr(eig, k)) for k in ("delay_s", "amplitude", "phase_rad", "launch_angle_rad", "arrival_angle_rad",
                                                  "n_surface", "n_bottom", "valid")}
    valid = d["valid"]
    order = np.argsort(np.where(valid, d["delay_s"], np.inf), axis=1, kind="stable")
    fields = (d["delay_s"], d["amplitude"], d["phase_rad"], np.degrees(d["launch_angle_rad"]), np.degrees(d["arrival_angle_rad"]),
              d["n_surface"].astype(np.int64), d["n_bottom"].astype(np.int64))
    return np.take_along_axis(valid, order, axis=1), [np.take_along_axis(f, order, axis=1) for f in fields]


def _arrival_columns(eig):
    """(valid count [n], per field a list over receivers of Python numbers, each receiver's valid slots
    first in delay order): every field converted in one call (not one NumPy scalar per value)."""
    sel, fields = _sorted_arrival_fields(eig)
    count = sel.sum(axis=1).tolist()
    finite = all(bool(np.isfinite(f[sel]).all()) for f in fields[:5])
    return count, [f.tolist() for f in fields], finite


_ARRIVAL_KEYS = ("delay_s", "amplitude", "phase_rad", "launch_angle_deg", "arrival_angle_deg", "n_surface", "n_bottom")


def arrivals_to_records(eig, ranges_m, depths_m) -> list[dict]:
    """[{range_m, depth_m, arrivals: [...]}] (the JSON layout of ``acoustix arrivals``), sorted by delay."""
    count, cols, _ = _arrival_columns(eig)
    out = []
    for i, (r, z) in enumerate(zip(np.asarray(ranges_m, float).tolist(), np.asarray(depths_m, float).tolist())):
        per = [c[i][:count[i]] for c in cols]
        out.append(dict(range_m=r, depth_m=z, arrivals=[dict(zip(_ARRIVAL_KEYS, a)) for a in zip(*per)]))
    return out


# One arrival as json.dumps writes it (float repr, ", " and ": " separators), for finite numbers only.
_ARRIVAL_JSON = ", ".join(f'"{k}": %r' for k in _ARRIVAL_KEYS[:5]) + ", " + ", ".join(f'"{k}": %d' for k in _ARRIVAL_KEYS[5:])
_ARRIVAL_JSON = "{" + _ARRIVAL_JSON + "}"


def arrivals_json_lines(eig, ranges_m, depths_m, n_found=None) -> list[str]:
    """The receivers of :func:`arrivals_to_records` (plus ``n_found`` of each, if given) as the compact JSON
    text :func:`write_arrivals_json` writes, one string per receiver, byte for byte what ``json.dumps``
    writes for the records; formatted straight from the arrays (several times faster on a grid of
    thousands of receivers than building the dicts and encoding them)."""
    sel, fields = _sorted_arrival_fields(eig)
    ranges, depths = np.asarray(ranges_m, float).ravel(), np.asarray(depths_m, float).ravel()
    n, slots = sel.shape
    if not (all(bool(np.isfinite(f[sel]).all()) for f in fields[:5]) and np.isfinite(ranges).all() and np.isfinite(depths).all()):
        # json's NaN/Infinity spelling: the general encoder
        recs = arrivals_to_records(eig, ranges, depths)
        if n_found is not None:
            for rec, k in zip(recs, np.asarray(n_found).ravel().tolist()):
                rec["n_found"] = int(k)
        return [json.dumps(r) for r in recs]
    # One row per receiver: range, depth, its slots' seven fields (slot-major), n_found; the kept entries
    # (padding slots dropped) in row order are the values of the receiver lines in text order, formatted
    # by one %-operation on a template made of per-count line templates. Every value goes in as a float64
    # (a float32 field widens exactly, so its repr is that of the float32's Python float; the counts are
    # exact integers, written by %d); the lines hold no newline, so the text splits back into lines.
    cols = [ranges[:, None], depths[:, None], np.stack([f.astype(np.float64) for f in fields], axis=-1).reshape(n, slots * 7)]
    keep = [np.ones((n, 2), bool), np.repeat(sel, 7, axis=1)]
    if n_found is not None:
        cols.append(np.asarray(n_found, np.float64).ravel()[:, None])
        keep.append(np.ones((n, 1), bool))
    values = np.concatenate(cols, axis=1)[np.concatenate(keep, axis=1)].tolist()
    tail = "" if n_found is None else ', "n_found": %d'
    templates = {}
    for k in set(sel.sum(axis=1).tolist()):
        templates[k] = '{"range_m": %r, "depth_m": %r, "arrivals": [' + ", ".join([_ARRIVAL_JSON] * k) + "]" + tail + "}"
    text = "\n".join([templates[k] for k in sel.sum(axis=1).tolist()]) % tuple(values)
    return text.split("\n") if n else []


def write_arrivals_json(path, frequency_hz: float, source_depth_m: float, receivers: list, warnings: list[str] | None = None) -> None:
    """Write ``{frequency_hz, source_depth_m, [warnings,] receivers: [{range_m, depth_m, arrivals: [...]}]}``,
    one receiver per line (each line compact JSON: Python's C encoder, where ``indent`` would use the
    pure-Python one, several times slower on a grid of thousands of receivers). ``receivers``: record
    dicts, or their lines already encoded (:func:`arrivals_json_lines`). ``warnings`` (e.g. eigenrays cut
    by too few slots) is written only when given."""
    top = dict(frequency_hz=float(frequency_hz), source_depth_m=float(source_depth_m))
    if warnings is not None:
        top["warnings"] = list(warnings)
    head = json.dumps(top)[:-1]
    body = ",\n".join(r if isinstance(r, str) else json.dumps(r) for r in receivers)
    Path(path).write_text(f'{head}, "receivers": [\n{body}\n]}}\n')


def write_arr(path, frequency_hz: float, source_depth_m: float, depths_m, ranges_m, receivers: list[dict]) -> None:
    """Bellhop's 2-D ASCII arrivals layout (readable by arlpy and the toolbox's read_arrivals_asc).

    ``receivers`` is depth-major over ``depths_m x ranges_m`` (as from :func:`arrivals_to_records` on a
    grid). Per arrival: amplitude, phase (deg), delay (real, imag), launch and arrival angles (deg),
    surface and bottom bounces.
    """
    from acoustix.io.bellhop_out import write_arr_ascii

    depths_m, ranges_m = np.asarray(depths_m, float), np.asarray(ranges_m, float)
    if len(receivers) != len(depths_m) * len(ranges_m):
        raise AcoustixError(f"{path}: .arr needs a rectilinear grid ({len(depths_m)} x {len(ranges_m)}), got {len(receivers)} receivers")
    write_arr_ascii(path, frequency_hz, [source_depth_m], depths_m, ranges_m, [receivers])


def read_arr(path) -> dict:
    """Read a 2-D ``.arr`` (ASCII as written by :func:`write_arr` or Bellhop, or binary) into the JSON
    layout, for its first source (:func:`acoustix.io.bellhop_out.read_arr_any` reads every source)."""
    from acoustix.io.bellhop_out import read_arr_any

    a = read_arr_any(path)
    return dict(frequency_hz=a["frequency_hz"], source_depth_m=a["source_depths_m"][0], receivers=a["sources"][0])
