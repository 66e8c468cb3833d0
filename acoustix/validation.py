"""Physical and structural bounds shared by every entry point (config, Bellhop ``.env``, CLI flags,
delay JSON): one place that says what a possible ocean, receiver or run name is.

Each ``check_*`` function raises :class:`~acoustix.errors.AcoustixError` (or its
:class:`~acoustix.errors.ConfigError` subclass, naming file and key) with a message that says what
was expected and what was given; none of them clips or repairs a value. They work on plain NumPy
values (no JAX compilation), so ``acoustix validate`` stays quick.

Bounds chosen here (the issue is silent on exact numbers):

* sound speed of the water: finite, within ``SOUND_SPEED_BOUNDS_M_S`` = 300..6000 m/s (below any
  liquid, above any sediment's compressional speed), at every node *and* wherever the profile is
  extrapolated to reach the bottom;
* source strictly inside the water column at its range (0 < z_s < bottom), receivers within
  0 <= z <= bottom at their own range (range-dependent bathymetry included), ranges >= 0;
* counts (``NBEAMS``, ``NR``, ...) are integers in their range, and no vector may exceed
  ``MAX_VECTOR_VALUES`` entries (a 1e8-value receiver list is refused before it is allocated).
"""

from __future__ import annotations

import math
from contextlib import contextmanager
from pathlib import PurePath

import numpy as np

from acoustix.errors import AcoustixError, ConfigError

__all__ = [
    "SOUND_SPEED_BOUNDS_M_S",
    "MAX_VECTOR_VALUES",
    "check_run_name",
    "read_errors",
    "load_json",
    "check_count",
    "check_finite_number",
    "check_sound_speeds",
    "check_profile_column",
    "check_bellhop_case",
    "check_config_physics",
    "check_signal_settings",
    "check_sample_rate",
    "check_analyse_args",
]

SOUND_SPEED_BOUNDS_M_S = (300.0, 6000.0)
MAX_VECTOR_VALUES = 10_000_000
MAX_SSP_LOOKUP_CELLS = 4_000_000  # a table's uniform lookup grid has span / (shortest gap / 2) int32 cells


def _err(msg: str, file, key, config: bool):
    return ConfigError(msg, file=file, key=key) if config else AcoustixError(
        ": ".join(p for p in (str(file) if file else "", key or "", msg) if p))


def check_run_name(name: str, file: str | None = None, key: str = "name") -> str:
    """A run name becomes one folder inside ``output.dir``: refuse separators, ``..``, absolute paths,
    control characters and names a file system cannot hold."""
    bad = None
    if not name or not name.strip():
        bad = "an empty name"
    elif any(sep in name for sep in ("/", "\\")) or PurePath(name).is_absolute():
        bad = "a path (it contains a directory separator)"
    elif name in (".", "..") or name.startswith("."):
        bad = "a name starting with '.'"
    elif any(ord(ch) < 32 or ord(ch) == 127 for ch in name):
        bad = "control characters"
    elif len(name.encode("utf-8")) > 200:
        bad = f"{len(name.encode('utf-8'))} bytes (at most 200)"
    if bad:
        raise ConfigError(f"expected a plain folder name (letters, digits, '-', '_', '.'; no '/', no '..'), got {name!r}: {bad}",
                          file=file, key=key)
    return name


@contextmanager
def read_errors(path, expected: str):
    """Inside it, reading ``path`` fails with a one-line AcoustixError naming the file: missing, a
    folder, not UTF-8 text, or another OS error. ``expected`` names what the file should be
    (``"a WAV file"``)."""
    try:
        yield
    except FileNotFoundError:
        raise AcoustixError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise AcoustixError(f"{path}: is a directory, expected {expected}") from None
    except UnicodeDecodeError as exc:
        raise AcoustixError(f"{path}: not UTF-8 text ({exc.reason} at byte {exc.start}); expected {expected}") from None
    except OSError as exc:
        raise AcoustixError(f"{path}: cannot read: {exc.strerror}") from None


def load_json(path, what: str = "JSON"):
    """Parse a JSON file strictly: a clear error for a missing file, a folder, bytes that are not
    UTF-8, a syntax error, NaN/Infinity tokens, integers too long to convert, or nesting deeper
    than Python's recursion limit (100 k brackets)."""
    import json
    from pathlib import Path

    p = Path(path)
    with read_errors(p, f"a {what} file"):
        text = p.read_text(encoding="utf-8")

    def constant(name):
        raise ValueError(f"{name} is not a JSON number")

    try:
        return json.loads(text, parse_constant=constant)
    except json.JSONDecodeError as exc:
        raise AcoustixError(f"{p}: not valid JSON ({exc})") from None
    except RecursionError:
        raise AcoustixError(f"{p}: not valid JSON (nested too deeply)") from None
    except ValueError as exc:  # NaN/Infinity tokens, integers past Python's digit limit
        raise AcoustixError(f"{p}: not valid JSON ({exc})") from None


def check_count(value, what: str, *, lo: int = 0, hi: int = MAX_VECTOR_VALUES, where: str = "") -> int:
    """An integer count in ``lo..hi`` (a float such as ``5.0`` is accepted when it is integral)."""
    prefix = f"{where}: " if where else ""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) or not math.isfinite(value) \
            or float(value) != int(value):
        raise AcoustixError(f"{prefix}{what}: expected an integer, got {value!r}")
    n = int(value)
    if not lo <= n <= hi:
        raise AcoustixError(f"{prefix}{what}: expected an integer in {lo}..{hi:,}, got {n:,}")
    return n


def check_finite_number(value, what: str, *, gt: float | None = None, ge: float | None = None, where: str = "") -> float:
    """A finite float, optionally ``> gt`` / ``>= ge`` (the CLI flags' and JSON values' check)."""
    prefix = f"{where}: " if where else ""
    try:
        v = float(value)
    except (TypeError, ValueError, OverflowError):
        raise AcoustixError(f"{prefix}{what}: expected a number, got {value!r}") from None
    if not math.isfinite(v):
        raise AcoustixError(f"{prefix}{what}: expected a finite number, got {value!r}")
    if gt is not None and not v > gt:
        raise AcoustixError(f"{prefix}{what}: expected a value > {gt:g}, got {v:g}")
    if ge is not None and not v >= ge:
        raise AcoustixError(f"{prefix}{what}: expected a value >= {ge:g}, got {v:g}")
    return v


def check_sound_speeds(speeds_m_s, what: str, *, file=None, key=None, config: bool = False) -> None:
    """Every speed finite and within :data:`SOUND_SPEED_BOUNDS_M_S`."""
    lo, hi = SOUND_SPEED_BOUNDS_M_S
    c = np.asarray(speeds_m_s, dtype=float).ravel()
    for i, v in enumerate(c):
        if not (math.isfinite(v) and lo <= v <= hi):
            raise _err(f"{what}[{i}]: expected a sound speed of water, finite and in {lo:g}..{hi:g} m/s, got {v:g}", file, key, config)


def check_profile_column(profile, bottom_m: float, what: str, *, file=None, key=None, config: bool = False) -> None:
    """The profile evaluated over the whole water column ``0..bottom_m`` (nodes and extrapolated end
    segments alike) stays within :data:`SOUND_SPEED_BOUNDS_M_S`; an extrapolation below it is named
    as such (it would otherwise surface as rays that never finish)."""
    from acoustix.environment import ssp as _ssp

    if getattr(profile, "kind", "") == "munk":
        return
    nodes = np.asarray(profile.depth_m, float)
    z = np.unique(np.concatenate([np.linspace(0.0, float(bottom_m), 513), nodes[(nodes >= 0) & (nodes <= bottom_m)]]))
    coef = np.asarray(profile.coef, float)
    k = np.clip(np.searchsorted(nodes, z, side="right") - 1, 0, nodes.size - 2)
    u = z - nodes[k]
    c = coef[k, 0] + u * (coef[k, 1] + u * (coef[k, 2] + u * coef[k, 3]))
    lo, hi = SOUND_SPEED_BOUNDS_M_S
    bad = ~np.isfinite(c) | (c < lo) | (c > hi)
    if np.any(bad):
        i = int(np.argmax(bad))
        outside = z[i] < nodes[0] or z[i] > nodes[-1]
        how = (f"extrapolated beyond its nodes ({nodes[0]:g}..{nodes[-1]:g} m) the profile reaches" if outside
               else "the profile reaches")
        raise _err(f"{what}: {how} c = {c[i]:.6g} m/s at {z[i]:g} m (inside the water column 0..{bottom_m:g} m), outside the "
                   f"physical {lo:g}..{hi:g} m/s" + ("; add sound-speed nodes down to the bottom" if outside else ""),
                   file, key, config)
    del _ssp


def _bottom_at(ranges_m: np.ndarray, depths_m: np.ndarray, r) -> np.ndarray:
    """Piecewise-linear bottom, constant beyond its ends (as :mod:`acoustix.environment.bathymetry`)."""
    return np.interp(np.asarray(r, float), ranges_m, depths_m)


def check_bellhop_case(case, path) -> None:
    """Physical checks of a parsed Bellhop ``.env`` (:class:`acoustix.io.bellhop.BellhopCase`)."""
    where = str(path)
    env = case.environment
    f = float(np.asarray(env.frequency_hz))
    if not (math.isfinite(f) and f > 0):
        raise AcoustixError(f"{where}: FREQ: expected a frequency > 0 Hz, got {f:g}")
    br = np.asarray(env.bathymetry.range_m, float)
    bd = np.asarray(env.bathymetry.depth_m, float)
    if not np.all(np.isfinite(bd)) or np.any(bd <= 0):
        raise AcoustixError(f"{where}: bottom depth: expected finite depths > 0 m, got {bd.tolist()[:8]}")
    for side, b in (("top", env.surface), ("bottom", env.bottom)):
        if getattr(b, "kind", "") != "fluid":
            continue
        cp, rho, ap = (float(np.asarray(getattr(b, k))) for k in ("sound_speed_m_s", "density_g_cm3", "attenuation_db_per_wavelength"))
        if not (math.isfinite(cp) and cp > 0 and math.isfinite(rho) and rho > 0 and math.isfinite(ap) and ap >= 0):
            raise AcoustixError(f"{where}: {side} half-space: expected a sound speed > 0 m/s, a density > 0 g/cm^3 and an "
                                f"attenuation >= 0 dB/wavelength, got {cp:g}, {rho:g}, {ap:g}")
    prof = env.ssp
    if getattr(prof, "kind", "") != "munk":
        nodes = np.asarray(prof.depth_m, float)
        c0 = np.asarray(prof.coef, float)[:, 0]
        cl = np.asarray(prof.coef, float)[-1]
        h = nodes[-1] - nodes[-2]
        c_nodes = np.append(c0, cl[0] + h * (cl[1] + h * (cl[2] + h * cl[3])))
        check_sound_speeds(c_nodes, "SSP sound speed", file=where)
        check_profile_column(prof, float(np.max(bd)), "SSP", file=where)
    for name, vals in (("source depths", case.source_depths_m), ("receiver depths", case.receiver_depths_m),
                       ("receiver ranges", case.receiver_ranges_m)):
        v = np.asarray(vals, float)
        if v.size == 0:
            raise AcoustixError(f"{where}: {name}: expected at least one value, got none")
        if not np.all(np.isfinite(v)):
            raise AcoustixError(f"{where}: {name}: expected finite numbers, got {v.tolist()[:8]}")
    rr = np.asarray(case.receiver_ranges_m, float)
    irregular = getattr(case, "receiver_grid", "rectilinear") == "irregular"
    n_rec = rr.size if irregular else np.asarray(case.receiver_depths_m).size * rr.size
    if n_rec > MAX_VECTOR_VALUES:
        raise AcoustixError(f"{where}: receivers: {np.asarray(case.receiver_depths_m).size:,} depths x {rr.size:,} ranges = "
                            f"{n_rec:,} receivers, more than the {MAX_VECTOR_VALUES:,} one run can hold; split the grid")
    if np.any(rr < 0):
        raise AcoustixError(f"{where}: receiver ranges: expected ranges >= 0 km, got {float(rr.min()) / 1000:g} km")
    zb0 = float(_bottom_at(br, bd, 0.0))
    for zs in np.asarray(case.source_depths_m, float):
        if zs <= 0:
            raise AcoustixError(f"{where}: source depth: expected a source below the surface (> 0 m), got {zs:g} m")
        if zs >= zb0:
            raise AcoustixError(f"{where}: source depth: expected a source above the bottom (< {zb0:g} m at range 0), got {zs:g} m")
    rd = np.asarray(case.receiver_depths_m, float)
    if np.any(rd < 0):
        raise AcoustixError(f"{where}: receiver depths: expected depths >= 0 m (below the surface), got {float(rd.min()):g} m")
    bottom = _bottom_at(br, bd, rr)  # [n_r]
    deepest = rd if irregular and rd.size == rr.size else np.full(rr.shape, float(rd.max()))
    under = deepest > bottom
    if np.any(under):
        j = int(np.argmax(under))
        raise AcoustixError(f"{where}: receiver depths: {deepest[j]:g} m lies below the bottom ({bottom[j]:g} m at range "
                            f"{rr[j] / 1000:g} km){' given by the .bty file' if br.size > 2 or bd[0] != bd[-1] else ''}; "
                            "expected every receiver inside the water column")
    for name, v in (("ALPHA1", case.angle_min_deg), ("ALPHA2", case.angle_max_deg)):
        if not (math.isfinite(v) and -90.0 <= v <= 90.0):
            raise AcoustixError(f"{where}: {name}: expected a launch angle in -90..90 degrees, got {v:g}")
    if not case.angle_min_deg < case.angle_max_deg:
        raise AcoustixError(f"{where}: ALPHA1 ALPHA2: expected ALPHA1 < ALPHA2, got {case.angle_min_deg:g} {case.angle_max_deg:g}")
    if case.n_beams < 0:
        raise AcoustixError(f"{where}: NBEAMS: expected a beam count >= 0 (0: Bellhop's default), got {case.n_beams}")
    if not (math.isfinite(case.step_m) and case.step_m > 0):
        raise AcoustixError(f"{where}: STEP: expected a step >= 0 m, got {case.step_m:g}")


def check_config_physics(cfg, file: str | None = None, ctx: str = "") -> None:
    """Config checks beyond single-key bounds: sound speeds of a table profile, and source and
    receivers inside the water column under range-dependent bathymetry."""
    e = cfg.environment
    s = e.ssp
    if s.kind == "table" and s.speeds_m_s:
        check_sound_speeds(s.speeds_m_s, "speeds_m_s", file=file, key="environment.ssp", config=True)
    if s.kind not in ("isovelocity", "munk") and len(s.depths_m) > 1:
        z = np.asarray(s.depths_m, float)
        gaps = np.diff(z)
        if np.any(gaps <= 0):
            raise ConfigError(f"expected strictly increasing depths, got {list(s.depths_m)[:12]}", file=file, key="environment.ssp.depths_m")
        cells = (z[-1] - z[0]) / (gaps.min() / 2.0)
        if cells > MAX_SSP_LOOKUP_CELLS:
            raise ConfigError(f"nodes {gaps.min():.3g} m apart over {z[-1] - z[0]:g} m would need a {cells:.3g}-cell lookup grid "
                              f"(at most {MAX_SSP_LOOKUP_CELLS:,}); merge nodes closer than {2 * (z[-1] - z[0]) / MAX_SSP_LOOKUP_CELLS:.3g} m",
                              file=file, key="environment.ssp.depths_m")
    lo, hi = SOUND_SPEED_BOUNDS_M_S
    if not lo <= e.sound_speed_m_s <= hi:
        raise ConfigError(f"expected a sound speed of water in {lo:g}..{hi:g} m/s, got {e.sound_speed_m_s:g}{ctx}",
                          file=file, key="environment.sound_speed_m_s")
    b = e.bathymetry
    if not b.ranges_m:
        return
    br, bd = np.asarray(b.ranges_m, float), np.asarray(b.depths_m, float)
    if br.size != bd.size:
        raise ConfigError(f"expected {br.size} depths (one per range), got {bd.size}", file=file, key="environment.bathymetry.depths_m")
    if np.any(np.diff(br) <= 0):
        raise ConfigError(f"expected strictly increasing ranges, got {list(b.ranges_m)}", file=file, key="environment.bathymetry.ranges_m")
    if np.any(bd <= 0):
        raise ConfigError(f"expected depths > 0 m, got {list(b.depths_m)}", file=file, key="environment.bathymetry.depths_m")
    zb = float(_bottom_at(br, bd, cfg.source.range_m))
    if not cfg.source.depth_m < zb:
        raise ConfigError(f"expected a source above the bottom ({zb:g} m at range {cfg.source.range_m:g} m from "
                          f"environment.bathymetry), got {cfg.source.depth_m:g} m{ctx}", file=file, key="source.depth_m")
    rng, dep = cfg.receivers.positions() if cfg.receivers.count() <= MAX_VECTOR_VALUES else (np.zeros(0), np.zeros(0))
    bottom = _bottom_at(br, bd, rng)
    under = dep > bottom
    if np.any(under):
        i = int(np.argmax(under))
        raise ConfigError(f"receiver below the bottom: ({rng[i]:g} m, {dep[i]:g} m) lies under the bathymetry's {bottom[i]:g} m "
                          f"there{ctx}", file=file, key="receivers")


MAX_SAMPLE_RATE_HZ = 100e6


def check_signal_settings(sig, *, flags: bool = True, max_memory_gb: float | None = None):
    """Re-validate a :class:`~acoustix.experiments.config.SignalConfig` assembled from CLI flags
    through the same schema as a config's ``[signal]`` table (bounds, finiteness, choices), naming
    the flag (``--min-separation-s``) rather than the key when ``flags``. Returns the settings."""
    from acoustix.experiments import schema
    from acoustix.experiments.config import SignalConfig
    from acoustix.experiments.guards import check_memory

    try:
        checked = schema.from_mapping(SignalConfig, schema.to_mapping(sig), prefix="signal")
    except ConfigError as exc:
        if not flags or not exc.key:
            raise
        leaf = exc.key.split("[")[0].rsplit(".", 1)[-1]
        flag = {"kind": "--code"}.get(leaf, "--" + leaf.replace("_", "-"))
        raise AcoustixError(f"{flag}: {str(exc)[len(exc.key) + 2:]}") from None
    samples = checked.code.n_chips * checked.symbol_s * checked.sample_rate_hz
    check_memory(samples * 8 * 8, f"a template of {checked.code.n_chips} chips x {checked.symbol_s:g} s at "
                 f"{checked.sample_rate_hz:g} Hz ({samples:,.0f} samples)", limit_gb=max_memory_gb)
    return checked


def check_sample_rate(value, what: str = "--sample-rate") -> float | None:
    """An analysis sample rate: None (the file's) or finite, > 0 and at most :data:`MAX_SAMPLE_RATE_HZ`."""
    if value is None:
        return None
    fs = check_finite_number(value, what, gt=0)
    if fs > MAX_SAMPLE_RATE_HZ:
        raise AcoustixError(f"{what}: expected at most {MAX_SAMPLE_RATE_HZ:g} Hz, got {fs:g}")
    return fs


def check_analyse_args(args, sig):
    """``acoustix analyse``'s flags: the ``[signal]`` settings they make, and the sample rate."""
    fs = check_sample_rate(args.sample_rate)
    if getattr(args, "group_gap_s", None) is not None:
        check_finite_number(args.group_gap_s, "--group-gap-s", ge=0)
    if fs is not None:
        import dataclasses

        check_signal_settings(dataclasses.replace(sig, sample_rate_hz=fs))
    return check_signal_settings(sig)


def check_output_file(path, flag: str):
    """An output file can be written: not a folder, its folder exists (it is made if missing) and
    is writable. Checked before the work, so a long computation does not end in a failed write."""
    import os
    from pathlib import Path

    if path is None:
        return None
    p = Path(path)
    if p.is_dir():
        raise AcoustixError(f"{flag} {p}: is a folder, expected a file name")
    parent = p.parent
    while not parent.exists() and parent != parent.parent:
        parent = parent.parent
    if not parent.is_dir():
        raise AcoustixError(f"{flag} {p}: {parent} is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise AcoustixError(f"{flag} {p}: {parent} is not writable")
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise AcoustixError(f"{flag} {p}: cannot make its folder ({exc.strerror})") from None
    return p
