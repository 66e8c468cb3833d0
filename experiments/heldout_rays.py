"""Held-out checks of the ray engine through the CLI (issue 11): a 241-node C-linear thermocline table
(60 m of water, to 1.5 km), a surface duct over a thermocline (the mixed-layer base a sound-speed
maximum, 150 m, to 4 km) and Bellhop's 27-node Munk table from 2 to 20 km, each with its .env's own
2001-beam fan, against the exact circular-arc reference of ``tests/rays/exact_arcs.py``.

    python experiments/heldout_rays.py write DIR            # DIR/thermo241.env, DIR/duct.env, DIR/munk2_20.env
    acoustix arrivals DIR/thermo241.env --json DIR/thermo.json
    python experiments/heldout_rays.py compare DIR/thermo241.env DIR/thermo.json

``compare`` prints missing / duplicate / spurious eigenrays with <= 3 reflections and the delay errors
(median, max). The reference is complete for <= 3 reflections inside its angle bound: a ray whose local
angle never falls below alpha crosses the water column monotonically between reflections, so with <= 3
of them it covers at most 4 D vertically, and R tan(alpha) <= 4 D; by Snell, launch angles beyond
acos(cos(atan(4 D / R)) c_source / c_max) cannot have <= 3 reflections at range R.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _env(title, freq_hz, depth_m, ssp_lines, bottom, sd, n_rd, rd, n_r, r_km, angles, box) -> str:
    """A one-source 2-D Bellhop .env (run type A, 2001 beams) with a C-linear table and a fluid bottom."""
    return f"""'{title}'  ! TITLE
{freq_hz}        ! FREQ (Hz)
1             ! NMEDIA
'CVW'         ! SSPOPT
0  0.0  {depth_m}  ! NMESH SIGMA Z(NSSP)
{ssp_lines}
'A' 0.0
 {depth_m}  {bottom}  0.0 /
1             ! NSD
{sd}        ! SD(1:NSD) (m)
{n_rd}             ! NRD
{rd}    ! RD(1:NRD) (m)
{n_r}             ! NR
{r_km}     ! R(1:NR) (km)
'A'           ! RunType
2001          ! NBEAMS
{angles}  ! ALPHA1, ALPHA2 (degrees)
{box}  ! STEP (m), ZBOX (m), RBOX (km)
"""


def write(out_dir: Path) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    zs = [0.25 * k for k in range(241)]
    lines = "\n".join(f"  {z:.2f}  {1505.0 - 15.0 * math.tanh((z - 25.0) / 6.0) + 0.017 * z:.4f}  /" for z in zs)
    (out_dir / "thermo241.env").write_text(_env("thermocline 241-node C-linear", 5000.0, 60.0, lines, "1650.0  0.0  1.9  0.3",
                                                 "18.0 /", "5", "1.5 12.0 30.0 48.0 58.5 /", "4", "0.2 1.5 /", "-89.0 89.0 /",
                                                 "1.0  70.0  1.51"))
    # a surface duct: the source inside a mixed layer whose base (30 m) is the fastest water, so the rays
    # grazing it split into a ducted and a refracted family (eigenrays beside that ray were lost once)
    duct = "\n".join(f"  {z:.1f}  {c:.1f}  /" for z, c in ((0.0, 1508.0), (30.0, 1509.0), (80.0, 1492.0), (150.0, 1490.0)))
    (out_dir / "duct.env").write_text(_env("surface duct, mixed-layer base a sound-speed maximum", 3500.0, 150.0, duct,
                                           "1700.0  0.0  1.9  0.4", "25.0 /", "8", "5.0 145.0 /", "8", "0.3 4.0 /", "-50.0 50.0 /",
                                           "10.0  165.0  4.05"))
    munk = (ROOT.parent / "shared" / "reference" / "bellhop" / "munk_A_fine.env").read_text()
    for old, new in (("10001\t\t\t! NBEAMS", "2001\t\t\t! NBEAMS"),
                     ("4\t\t\t! NRD\n500.0 1000.0 2000.0 3000.0 /", "5\t\t\t! NRD\n200.0 1000.0 2000.0 3500.0 4800.0 /"),
                     ("3\t\t\t! NR\n10.0 50.0 100.0 /", "4\t\t\t! NR\n2.0 20.0 /"), ("10.0  5500.0  101.0", "10.0  5500.0  21.0")):
        if old not in munk:
            raise SystemExit(f"munk_A_fine.env: expected {old!r}")
        munk = munk.replace(old, new)
    (out_dir / "munk2_20.env").write_text(munk)


def _read(env_path: Path):
    """(node depths, speeds, source depth, fan half-width deg) of a one-medium C-linear .env."""
    lines = env_path.read_text().splitlines()
    z, c, i = [], [], 5
    while not lines[i].strip().startswith("'A'"):
        p = lines[i].split()
        z.append(float(p[0]))
        c.append(float(p[1]))
        i += 1
    sd = float(lines[i + 3].split()[0])
    k = next(j for j, ln in enumerate(lines) if "NBEAMS" in ln)
    fan = max(abs(float(v)) for v in lines[k + 1].split("/")[0].split())
    return np.array(z), np.array(c), sd, fan


def compare(env_path: Path, json_path: Path, n_fan: int = 1201) -> dict:
    sys.path.insert(0, str(ROOT))
    from tests.rays import exact_arcs as ea

    z, c, zs, fan_deg = _read(env_path)
    prof = ea.Layered(z, c)
    data = json.loads(json_path.read_text())
    by_range: dict[float, list] = {}
    for r in data["receivers"]:
        by_range.setdefault(r["range_m"], []).append(r)
    stats, errs, n_ref = np.zeros(3, int), [], 0
    cs, cmax = float(prof.speed(zs)), float(c.max())
    for rng, rs in sorted(by_range.items()):
        bound = math.acos(min(1.0, math.cos(math.atan(4 * prof.depth / rng)) * cs / cmax)) + 1e-3
        lim = min(math.radians(fan_deg), bound)
        t0 = time.time()
        ref = ea.eigenrays_at_range(prof, zs, rng, [r["depth_m"] for r in rs], -lim, lim, n_fan=n_fan)
        for r, want in zip(rs, ref):
            n_ref += len(want)
            got = [(a["delay_s"], a["n_surface"], a["n_bottom"]) for a in r["arrivals"] if a["n_surface"] + a["n_bottom"] <= 3]
            used = set()
            for w in want:
                cand = [k for k, g in enumerate(got) if k not in used and g[1:] == (w["n_surface"], w["n_bottom"])
                        and abs(g[0] - w["delay_s"]) < 1e-5]
                if not cand:
                    stats[0] += 1
                    print(f"  missing at ({rng:g} m, {r['depth_m']:g} m): {w}")
                    continue
                k = min(cand, key=lambda k: abs(got[k][0] - w["delay_s"]))
                used.add(k)
                errs.append(got[k][0] - w["delay_s"])
            for k, g in enumerate(got):
                if k not in used:
                    same = any(g[1:] == (w["n_surface"], w["n_bottom"]) and abs(g[0] - w["delay_s"]) < 1e-5 for w in want)
                    stats[1 if same else 2] += 1
                    print(f"  {'duplicate' if same else 'spurious'} at ({rng:g} m, {r['depth_m']:g} m): {g}")
        print(f"range {rng:g} m: reference to +-{math.degrees(lim):.2f} deg, {len(rs)} receivers, {time.time() - t0:.1f} s", flush=True)
    e = np.abs(np.asarray(errs))
    out = {"reference_eigenrays": n_ref, "missing": int(stats[0]), "duplicate": int(stats[1]), "spurious": int(stats[2]),
           "median_delay_error_ns": float(np.median(e) * 1e9) if e.size else None,
           "max_delay_error_ns": float(e.max() * 1e9) if e.size else None}
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    if len(sys.argv) >= 3 and sys.argv[1] == "write":
        write(Path(sys.argv[2]))
    elif len(sys.argv) >= 4 and sys.argv[1] == "compare":
        compare(Path(sys.argv[2]), Path(sys.argv[3]), *(int(a) for a in sys.argv[4:5]))
    else:
        raise SystemExit(__doc__)
