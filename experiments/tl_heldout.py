"""Held-out checks of ``acoustix bellhop`` on cases that are not in the Bellhop reference set, each against
a truth independent of acoustix's tracer and beam sums (used by ``bench_tl.py``'s ``heldout_*`` cases).

* ``thermocline``: a piecewise-linear profile (mixed layer, thermocline, deep layer; 150 m water,
  fluid bottom), 3.5 kHz, source 25 m. Truth: exact circular arcs (``tests/rays/exact_arcs.py``).
  - run type ``A``: every eigenray with at most 3 reflections against the exact eigenrays (signature
    and delay), at 6 depths x 6 ranges;
  - run type ``I``: incoherent TL against the exact rays' incoherent sum
    ``sum |A|^2``, ``|A|^2 = c_r cos(theta_0) / (c_s r |dz/dtheta_0| cos(theta_r)) |R_b|^(2 n_bottom)``
    (ray-tube spreading, Jensen et al. 2011 eq. 3.64, with ``dz/dtheta_0`` by central differences of
    the exact rays, and the Rayleigh coefficient of the fluid bottom), rays up to 12 reflections.
* ``arlpy_default_check``: arlpy's default environment through arlpy itself and the shim, against the
  coherent image sum with Thorp absorption (``python experiments/tl_heldout.py arlpy``; needs arlpy).
* ``iso``: isovelocity water 60 m deep, fluid bottom, 8 kHz, source 18 m. Truth: the coherent image
  sum ``p = sum (-1)^{n_s} R_b(theta)^{n_b} exp(i k L) / L`` over images up to 60 reflections.

The Rayleigh coefficient of a fluid half-space (e^{-i omega t} convention): ``R = (rho_b k_zw - rho_w
k_zb) / (rho_b k_zw + rho_w k_zb)``, ``k_zb = sqrt(k_b^2 - k_x^2)`` with ``Im >= 0`` and ``k_b = omega /
c_b (1 + i alpha / 54.575)`` for ``alpha`` dB per wavelength (``20 log10(e) 2 pi = 54.575``).
"""

from __future__ import annotations

import numpy as np

THERMOCLINE = dict(z=[0.0, 30.0, 80.0, 150.0], c=[1508.0, 1509.0, 1492.0, 1490.0], source_m=25.0, freq_hz=3500.0,
                   bottom=(1700.0, 1.9, 0.4), depths=(5.0, 145.0, 15), ranges_km=(0.2, 4.0, 20), beams=(1501, -50.0, 50.0))
ISO = dict(z=[0.0, 60.0], c=[1490.0, 1490.0], source_m=18.0, freq_hz=8000.0, bottom=(1650.0, 1.7, 0.3),
           depths=(3.0, 57.0, 28), ranges_km=(0.03, 0.6, 58), beams=(1501, -80.0, 80.0))


def env_text(case: dict, run_type: str) -> str:
    """A Bellhop .env of the case, run type ``run_type`` (e.g. 'A', 'IG', 'CG')."""
    cb, rho, att = case["bottom"]
    ssp = "\n".join(f"  {z:.1f} {c:.2f} /" for z, c in zip(case["z"], case["c"]))
    d0, d1, nd = case["depths"]
    r0, r1, nr = case["ranges_km"]
    nb, a0, a1 = case["beams"]
    depth = case["z"][-1]
    return (f"'held-out {run_type}'\n{case['freq_hz']}\n1\n'CVW'\n0 0.0 {depth}\n{ssp}\n'A' 0.0\n"
            f" {depth} {cb} 0.0 {rho} {att} 0.0 /\n1\n{case['source_m']} /\n{nd}\n{d0} {d1} /\n{nr}\n{r0} {r1} /\n"
            f"'{run_type}'\n{nb}\n{a0} {a1} /\n0.0 {depth * 1.1} {r1 * 1.01}\n")


def rayleigh(case: dict, cos_grazing):
    """Complex bottom reflection coefficient at grazing angles with these cosines (e^{-i omega t})."""
    cb, rho_b, att = case["bottom"]
    cw = float(case["c"][-1])
    w = 2.0 * np.pi * case["freq_hz"]
    kw = w / cw
    kb = w / cb * (1.0 + 1j * att / 54.575)
    kx = kw * np.asarray(cos_grazing, float)
    kzw = np.sqrt(np.maximum(kw * kw - kx * kx, 0.0))
    kzb = np.sqrt(kb * kb - kx * kx + 0j)
    kzb = np.where(kzb.imag < 0, -kzb, kzb)
    return (rho_b * kzw - 1.0 * kzb) / (rho_b * kzw + 1.0 * kzb)


def image_field(case: dict, depths_m, ranges_m, max_reflections: int = 60, alpha_db_per_km: float = 0.0):
    """Coherent image-method pressure [n_depths, n_ranges] of an isovelocity case (|p| = 1/L per path,
    times ``10^(-alpha L / 20000)`` volume absorption)."""
    return _image_field_absorbing(case, depths_m, ranges_m, alpha_db_per_km, max_reflections)


def _exact():
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    from tests.rays import exact_arcs

    return exact_arcs


def exact_eigenrays(case: dict, depth_m: float, range_m: float, max_reflections: int, n_fan: int = 2001):
    """Exact eigenrays (list of dicts theta, delay_s, n_surface, n_bottom) within the case's fan."""
    ea = _exact()
    prof = ea.Layered(case["z"], case["c"])
    _, a0, a1 = case["beams"]
    return ea.eigenrays(prof, case["source_m"], range_m, depth_m, np.radians(a0), np.radians(a1), n_fan=n_fan,
                        max_reflections=max_reflections)


def exact_incoherent_tl(case: dict, depth_m: float, range_m: float, max_reflections: int = 12, h_rad: float = 1e-7) -> float:
    """Incoherent TL (dB) at one receiver: the sum of the exact eigenrays' intensities (see the module)."""
    ea = _exact()
    prof = ea.Layered(case["z"], case["c"])
    zs = case["source_m"]
    cs = float(prof.speed(zs))
    cr = float(prof.speed(depth_m))
    c_bot = float(prof.c[-1])
    total = 0.0
    for e in exact_eigenrays(case, depth_m, range_m, max_reflections):
        th = e["theta"]
        up, dn = ea.shoot(prof, zs, th + h_rad, range_m), ea.shoot(prof, zs, th - h_rad, range_m)
        if up[2:] != dn[2:]:
            continue  # an eigenray within h of a signature change (grazing): no tube to measure
        dzdth = (up[0] - dn[0]) / (2.0 * h_rad)
        cos0 = np.cos(th)
        cos_r = cos0 * cr / cs
        a2 = cr * cos0 / (cs * range_m * abs(dzdth) * cos_r)
        if e["n_bottom"]:
            a2 *= abs(rayleigh(case, cos0 * c_bot / cs)) ** (2 * e["n_bottom"])
        total += a2
    return float(-10.0 * np.log10(total)) if total > 0 else float("inf")


def node_grazing_angles_rad(case: dict) -> list[float]:
    """Launch angles (rad, both signs) of the rays that graze an interior sound-speed node from above or
    below (``cos(theta) = c_source / c_node``): the boundaries between ray families, where an
    'eigenray' of the exact reference is a limit ray of zero amplitude and a beam fan brackets two
    families (``bench_tl`` counts the arrivals within ``1e-3`` rad of them; the exact-arc reference refuses the
    depth jump between the two families, and the tracer seeds rays beside these angles, so none is left out)."""
    ea = _exact()
    prof = ea.Layered(case["z"], case["c"])
    cs = float(prof.speed(case["source_m"]))
    out = []
    for cn in prof.c[1:-1]:
        if cn > cs:
            a = float(np.arccos(cs / cn))
            out += [a, -a]
    return out


# Held-out refracting cases for the TL step rule (acoustix.tl.smooth_step_m): the rule's step against a
# fine step (a fortieth of the water depth), same beams and grid.
STEP_CASES = {
    "thermocline_C": """'held-out thermocline, 2 kHz, coherent hat beams'
2000.0
1
'CVW'
0 0.0 200.0
    0.0 1512.0 /
   25.0 1513.0 /
   75.0 1490.0 /
  200.0 1488.0 /
'A' 0.0
 200.0 1650.0 0.0 1.9 0.5 0.0 /
1
40.0 /
50
2.0 198.0 /
160
0.05 8.0 /
'CG'
1001
-60.0 60.0 /
0.0 220.0 8.1
""",
    "upward_CB": """'held-out upward-refracting deep water, 200 Hz, Gaussian beams'
200.0
1
'CVW'
0 0.0 1500.0
    0.0 1480.0 /
 1500.0 1504.0 /
'A' 0.0
 1500.0 1700.0 0.0 2.0 0.3 0.0 /
1
100.0 /
60
10.0 1490.0 /
150
0.2 30.0 /
'CB'
1001
-30.0 30.0 /
0.0 1600.0 30.5
""",
}


# arlpy's default environment (arlpy.uwapm.create_env2d(), arlpy 1.9.3): isovelocity 1500 m/s, 25 m deep,
# source 5 m, 25 kHz, fluid bottom 1600 m/s, 1600 kg/m3, 0.1 dB/wavelength, Thorp volume attenuation.
ARLPY_DEFAULT = dict(z=[0.0, 25.0], c=[1500.0, 1500.0], source_m=5.0, freq_hz=25000.0, bottom=(1600.0, 1.6, 0.1))


def arlpy_default_check(depths_m=np.arange(1.0, 25.0, 1.0), ranges_m=np.arange(50.0, 1001.0, 25.0)) -> dict:
    """arlpy's default environment through arlpy itself (``compute_transmission_loss``, coherent, with
    ``bellhop.exe`` on PATH being acoustix's shim) against the coherent image sum with Thorp volume
    attenuation: median / p90 / max |dTL| (dB) where the truth's TL < 80 dB and the range > 100 m."""
    import os
    import shutil
    import sys
    import tempfile
    from pathlib import Path

    import arlpy.uwapm as pm

    from acoustix.environment.absorption import thorp_db_per_km

    tmp = Path(tempfile.mkdtemp(prefix="acoustix-arlpy-"))
    import subprocess

    subprocess.run([sys.executable, "-m", "acoustix.cli.main", "bellhop", "--install-shim", str(tmp / "bin")], check=True,
                   capture_output=True)
    os.environ["PATH"] = f"{tmp / 'bin'}:{os.environ['PATH']}"
    os.environ.setdefault("ACOUSTIX_BELLHOP_QUIET", "1")
    env = pm.create_env2d(rx_depth=np.asarray(depths_m, float), rx_range=np.asarray(ranges_m, float))
    tl = pm.compute_transmission_loss(env, mode=pm.coherent)
    p = np.asarray(tl.values)  # [depths, ranges] complex pressure as arlpy reads the .shd
    shutil.rmtree(tmp, ignore_errors=True)
    case = dict(ARLPY_DEFAULT)
    ref_p = image_field(case, depths_m, ranges_m, max_reflections=80, alpha_db_per_km=float(thorp_db_per_km(case["freq_hz"])))
    tl_ref = -20.0 * np.log10(np.abs(ref_p))
    got = -20.0 * np.log10(np.abs(p))
    lit = (tl_ref < 80.0) & (np.asarray(ranges_m)[None, :] > 100.0)
    err = np.abs(got - tl_ref)[lit]
    return {"vs": "coherent image sum, Rayleigh bottom, Thorp", "n_compared": int(lit.sum()), "median_abs_dtl_db": float(np.median(err)),
            "p90_abs_dtl_db": float(np.percentile(err, 90)), "max_abs_dtl_db": float(err.max())}


def _image_field_absorbing(case, depths_m, ranges_m, alpha_db_per_km, max_reflections):
    """:func:`image_field` with volume absorption ``10^(-alpha L / 20000)`` on each path."""
    d, zs, c = float(case["z"][-1]), float(case["source_m"]), float(case["c"][0])
    k = 2.0 * np.pi * case["freq_hz"] / c
    z = np.asarray(depths_m, float)[:, None]
    r = np.asarray(ranges_m, float)[None, :]
    p = np.zeros(np.broadcast_shapes(z.shape, r.shape), complex)
    for m in range(max_reflections // 2 + 1):
        for ns, nb, dz in ((m, m, 2 * m * d + zs - z), (m, m + 1, 2 * (m + 1) * d - zs - z), (m + 1, m, 2 * m * d + zs + z),
                           (m + 1, m + 1, 2 * (m + 1) * d - zs + z)):
            if ns + nb > max_reflections:
                continue
            dist = np.hypot(r, dz)
            rb = rayleigh(case, r / dist) ** nb if nb else 1.0
            p = p + (-1.0) ** ns * rb * np.exp(1j * k * dist) / dist * 10.0 ** (-alpha_db_per_km * dist / 20000.0)
    return p


if __name__ == "__main__":
    import json
    import sys

    if sys.argv[1:] == ["arlpy"]:
        print(json.dumps(arlpy_default_check()))
