"""Bellhop file formats: read 2-D ``.env`` (+ ``.bty``) inputs, write arrivals as ASCII ``.arr`` and JSON.

Supported ``.env`` subset (Acoustics Toolbox conventions): one medium; SSP options C (C-linear),
P (PCHIP), S (spline) and A (analytic Munk); top options V, R, A; bottom options V, R, A, with ``*``
for a ``.bty`` file (piecewise linear, 'L'); attenuation in dB/wavelength (W); run types R, E, A;
rectilinear receivers (depths in m, ranges in km). Anything else is an :class:`AcoustixError` naming
the file, the line and the option.
"""

from __future__ import annotations

import json
import shlex
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from acoustix.errors import AcoustixError


@dataclass(frozen=True)
class BellhopCase:
    """A parsed ``.env``: the environment plus the run settings."""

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


def read_bty(path: Path):
    """``.bty``: option ('L' linear), count, then ``range_km depth_m`` lines -> (range_m, depth_m)."""
    lines = _Lines(path)
    toks, ln = lines.next("the bathymetry option")
    opt = toks[0].strip("'") if toks else ""
    if not opt.startswith("L"):
        raise lines.err(ln, f"unsupported bathymetry option {opt!r}; expected 'L' (piecewise linear)")
    (n, *_), ln = lines.numbers("the number of points")
    from acoustix.validation import check_count

    n = check_count(n, "the number of bathymetry points", lo=1, where=f"{path}: line {ln}")
    pts = [lines.numbers("range (km) and depth (m)", 2)[0][:2] for _ in range(n)]
    arr = np.asarray(pts, float)
    return arr[:, 0] * 1000.0, arr[:, 1]


def read_env(path) -> BellhopCase:
    """Read a Bellhop 2-D ``.env`` file into a :class:`BellhopCase` (see module docstring)."""
    from acoustix.environment import bathymetry, boundaries, make_environment, ssp

    path = Path(path)
    if not path.exists():
        raise AcoustixError(f"{path}: no such file")
    lines = _Lines(path)
    toks, _ = lines.next("the title")
    title = " ".join(toks)
    (freq, *_), _ = lines.numbers("the frequency (Hz)")
    (nmedia, *_), ln = lines.numbers("NMEDIA")
    from acoustix.validation import check_count

    nmedia = check_count(nmedia, "NMEDIA", lo=1, hi=100, where=f"{path}: line {ln}")
    if nmedia != 1:
        raise lines.err(ln, f"NMEDIA = {int(nmedia)}: only one medium is supported")
    toks, ln = lines.next("the SSP options (e.g. 'CVW')")
    opt = toks[0].strip("'") if toks else ""
    if len(opt) < 2:
        raise lines.err(ln, f"expected an option string like 'CVW', got {opt!r}")
    interp = {"C": "c-linear", "P": "pchip", "S": "spline", "A": "munk"}.get(opt[0])
    if interp is None:
        raise lines.err(ln, f"unsupported SSP interpolation option {opt[0]!r}; supported: C, P, S, A")
    top = opt[1]
    if top not in "VRA":
        raise lines.err(ln, f"unsupported top boundary option {top!r}; supported: V, R, A")
    if len(opt) > 2 and opt[2] not in "W ":
        raise lines.err(ln, f"unsupported attenuation unit {opt[2]!r}; supported: W (dB/wavelength)")
    if len(opt) > 3 and opt[3].strip() and opt[3] not in " ":
        raise lines.err(ln, f"unsupported volume-attenuation option {opt[3]!r}")
    top_params = None
    if top == "A":
        top_params, _ = lines.numbers("the top half-space (depth cp cs rho ap)", 4)
    (nmesh, sigma, depth), ln = lines.numbers("NMESH SIGMA Z(NSSP)", 3)
    z, c = [], []
    while True:
        vals, ln = lines.numbers("an SSP point (depth c)", 1)
        if len(vals) < 2 and interp != "munk":
            raise lines.err(ln, f"expected an SSP point 'depth c', got {vals}")
        z.append(vals[0])
        c.append(vals[1] if len(vals) > 1 else 0.0)
        if vals[0] >= depth:
            break
    if interp == "munk":
        prof = ssp.munk()
    else:
        if len(z) < 2:
            raise lines.err(ln, "expected at least two SSP points")
        prof = ssp.tabulated(z, c, interp)
    toks, ln = lines.next("the bottom option (e.g. 'A' 0.0)")
    bopt = toks[0].strip("'") if toks else ""
    if not bopt or bopt[0] not in "VRA":
        raise lines.err(ln, f"unsupported bottom boundary option {bopt[:1]!r}; supported: V, R, A")
    bathy = bathymetry.flat(depth)
    if len(bopt) > 1 and bopt[1] == "*":
        bty = path.with_suffix(".bty")
        if not bty.exists():
            raise lines.err(ln, f"bottom option {bopt!r} asks for a bathymetry file, but {bty} does not exist")
        br, bd = read_bty(bty)
        bathy = bathymetry.piecewise_linear(br, bd)
    elif len(bopt) > 1 and bopt[1].strip() and bopt[1] != " ":
        raise lines.err(ln, f"unsupported bottom option {bopt!r}")
    kinds = {"V": "vacuum", "R": "rigid", "A": "fluid"}
    if bopt[0] == "A":
        vals, ln = lines.numbers("the bottom half-space (depth cp cs rho ap)", 4)
        cs_ = vals[2] if len(vals) > 2 else 0.0
        if cs_ != 0.0:
            raise lines.err(ln, f"elastic bottom (cs = {cs_}) is not supported; expected cs = 0 (fluid)")
        bottom = boundaries.boundary("fluid", vals[1], vals[3], vals[4] if len(vals) > 4 else 0.0)
    else:
        bottom = boundaries.boundary(kinds[bopt[0]])
    if top == "A":
        surface = boundaries.boundary("fluid", top_params[1], top_params[3], top_params[4] if len(top_params) > 4 else 0.0)
    else:
        surface = boundaries.boundary(kinds[top])
    env = make_environment(prof, bathy, surface, bottom, frequency_hz=freq)
    sd = _vector(lines, "source depths (m)")
    rd = _vector(lines, "receiver depths (m)")
    rr = _vector(lines, "receiver ranges (km)") * 1000.0
    toks, ln = lines.next("the run type")
    run_type = toks[0].strip("'")[:1] if toks else ""
    if toks and len(toks[0].strip("'")) >= 6 and toks[0].strip("'")[5] == "3":
        raise lines.err(ln, f"run type {toks[0]!r} asks for a 3-D (BELLHOP3D) run; only 2-D runs are supported")
    if run_type not in ("R", "E", "A", "a"):
        raise lines.err(ln, f"unsupported run type {run_type!r}; supported: R, E, A")
    (nbeams, *_), ln_beams = lines.numbers("NBEAMS")
    ang, ln = lines.numbers("ALPHA1 ALPHA2 (degrees)", 2)
    box, ln = lines.numbers("STEP ZBOX RBOX", 3)
    from acoustix.validation import check_bellhop_case, check_count

    nbeams = check_count(nbeams, "NBEAMS (0: Bellhop's default)", lo=0, where=f"{path}: line {ln_beams}")
    step = box[0] if box[0] > 0 else float(np.max(np.asarray(bathy.depth_m))) / 10.0  # Bellhop's default
    case = BellhopCase(title, env, sd, rd, rr, run_type.upper(), nbeams, ang[0], ang[1], step, box[1], box[2] * 1000.0)
    check_bellhop_case(case, path)
    return case


def arrivals_to_records(eig, ranges_m, depths_m) -> list[dict]:
    """[{range_m, depth_m, arrivals: [...]}] (the JSON layout of ``acoustix arrivals``), sorted by delay."""
    d = {k: np.asarray(getattr(eig, k)) for k in ("delay_s", "amplitude", "phase_rad", "launch_angle_rad", "arrival_angle_rad",
                                                  "n_surface", "n_bottom", "valid")}
    out = []
    for i, (r, z) in enumerate(zip(np.asarray(ranges_m, float), np.asarray(depths_m, float))):
        v = d["valid"][i]
        order = np.argsort(np.where(v, d["delay_s"][i], np.inf))
        arr = [
            dict(delay_s=float(d["delay_s"][i][j]), amplitude=float(d["amplitude"][i][j]), phase_rad=float(d["phase_rad"][i][j]),
                 launch_angle_deg=float(np.degrees(d["launch_angle_rad"][i][j])),
                 arrival_angle_deg=float(np.degrees(d["arrival_angle_rad"][i][j])),
                 n_surface=int(d["n_surface"][i][j]), n_bottom=int(d["n_bottom"][i][j]))
            for j in order if v[j]
        ]
        out.append(dict(range_m=float(r), depth_m=float(z), arrivals=arr))
    return out


def write_arrivals_json(path, frequency_hz: float, source_depth_m: float, receivers: list[dict]) -> None:
    """Write ``{frequency_hz, source_depth_m, receivers: [{range_m, depth_m, arrivals: [...]}]}``."""
    data = dict(frequency_hz=float(frequency_hz), source_depth_m=float(source_depth_m), receivers=receivers)
    Path(path).write_text(json.dumps(data, indent=1) + "\n")


def write_arr(path, frequency_hz: float, source_depth_m: float, depths_m, ranges_m, receivers: list[dict]) -> None:
    """Bellhop's 2-D ASCII arrivals layout (readable by arlpy and the toolbox's read_arrivals_asc).

    ``receivers`` is depth-major over ``depths_m x ranges_m`` (as from :func:`arrivals_to_records` on a
    grid). Per arrival: amplitude, phase (deg), delay (real, imag), launch and arrival angles (deg),
    surface and bottom bounces.
    """
    depths_m, ranges_m = np.asarray(depths_m, float), np.asarray(ranges_m, float)
    if len(receivers) != len(depths_m) * len(ranges_m):
        raise AcoustixError(f"{path}: .arr needs a rectilinear grid ({len(depths_m)} x {len(ranges_m)}), got {len(receivers)} receivers")
    lines = ["'2D'", f"{frequency_hz:.6f}", f"1 {source_depth_m:.6f}",
             f"{len(depths_m)} " + " ".join(f"{z:.6f}" for z in depths_m),
             f"{len(ranges_m)} " + " ".join(f"{r:.6f}" for r in ranges_m)]
    lines.append(str(max((len(r["arrivals"]) for r in receivers), default=0)))
    for rec in receivers:
        lines.append(str(len(rec["arrivals"])))
        for a in rec["arrivals"]:
            lines.append(f"{a['amplitude']:.8e} {np.degrees(a['phase_rad']):.6f} {a['delay_s']:.10e} 0.0 "
                         f"{a['launch_angle_deg']:.6f} {a['arrival_angle_deg']:.6f} {a['n_surface']} {a['n_bottom']}")
    Path(path).write_text("\n".join(lines) + "\n")


def read_arr(path) -> dict:
    """Read a 2-D ASCII ``.arr`` (as written by :func:`write_arr` or Bellhop) into the JSON layout."""
    toks = Path(path).read_text().split()
    i = 0
    if toks[0].strip("'") != "2D":
        raise AcoustixError(f"{path}: expected a 2-D arrivals file starting with '2D'")
    freq = float(toks[1])
    nsd = int(toks[2])
    sd = [float(t) for t in toks[3:3 + nsd]]
    i = 3 + nsd
    nrd = int(toks[i]); rd = [float(t) for t in toks[i + 1:i + 1 + nrd]]; i += 1 + nrd
    nr = int(toks[i]); rr = [float(t) for t in toks[i + 1:i + 1 + nr]]; i += 1 + nr
    i += 1  # max arrivals
    recs = []
    for z in rd:
        for r in rr:
            n = int(float(toks[i])); i += 1
            arr = []
            for _ in range(n):
                v = toks[i:i + 8]; i += 8
                arr.append(dict(delay_s=float(v[2]), amplitude=float(v[0]), phase_rad=float(np.radians(float(v[1]))),
                                launch_angle_deg=float(v[4]), arrival_angle_deg=float(v[5]), n_surface=int(float(v[6])),
                                n_bottom=int(float(v[7]))))
            recs.append(dict(range_m=r, depth_m=z, arrivals=arr))
    return dict(frequency_hz=freq, source_depth_m=sd[0], receivers=recs)
