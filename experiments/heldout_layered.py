"""Held-out checks of the closed-form layered delay model (acoustix.localisation.layered), beyond the
unit tests: C-linear profiles it was not built on.

    PYTHONPATH=. .venv/bin/python experiments/heldout_layered.py

1. Against the ray tracer (``rays.arrivals.receiver_arrivals``: exact arcs, Newton-refined, a
   2001-ray fan), three profiles (a surface duct over a deep minimum, four layers, upward
   refraction) at 12 random receivers each: every path of either with at most two reflections is
   found by the other, and the delays agree (prints the worst difference).
2. ``acoustix localise`` (fresh processes, one shared compilation cache) on the shallow-downward
   ``.env`` and on a four-node duct ``.env`` made from it, at positions off the coarse grid, from the
   model's own exact delays (the first five): the fix error (m).
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

jax.config.update("jax_enable_x64", True)

from acoustix.environment import make_environment, ssp  # noqa: E402
from acoustix.experiments import bench  # noqa: E402
from acoustix.io.bellhop import read_env  # noqa: E402
from acoustix.localisation import layered  # noqa: E402
from acoustix.rays.arrivals import receiver_arrivals  # noqa: E402
from acoustix.rays.trace import steps_for  # noqa: E402

PROFILES = {
    "duct": ([0.0, 30.0, 100.0], [1500.0, 1505.0, 1490.0], 25.0),
    "four layers": ([0.0, 12.0, 47.0, 80.0, 120.0], [1510.0, 1502.0, 1495.0, 1499.0, 1507.0], 60.0),
    "upward": ([0.0, 100.0], [1480.0, 1500.0], 40.0),
}


def against_tracer(seed: int = 7) -> None:
    rng = np.random.default_rng(seed)
    for name, (z, c, zs) in PROFILES.items():
        depth = z[-1]
        env = make_environment(ssp.tabulated(np.array(z), np.array(c), "c-linear"), depth)
        model = layered.layered_delay_model(env, zs, span_rad=math.radians(80.0), max_bounces=2)
        rr, zz = rng.uniform(50.0, 2000.0, 12), rng.uniform(0.05 * depth, 0.95 * depth, 12)
        e = jax.device_get(jax.jit(jax.vmap(lambda a, b: layered.layered_eigenrays(model, a, b)))(jnp.asarray(rr), jnp.asarray(zz)))
        fan = np.radians(np.linspace(-80.0, 80.0, 2001))
        eig, _ = receiver_arrivals(env, zs, rr, zz, launch_angles_rad=fan, ds_m=1.0, n_steps=steps_for(env, zs, float(rr.max()), 1.0, fan[-1]),
                                   n_max=64, refine=True)
        eig = jax.device_get(eig)
        worst, lacks_layered, lacks_tracer = 0.0, 0, 0
        for i in range(len(rr)):
            tv = eig.valid[i] & (eig.n_surface[i] + eig.n_bottom[i] <= 2)
            theirs = list(zip(eig.delay_s[i][tv], zip(eig.n_surface[i][tv], eig.n_bottom[i][tv])))
            lv = e["valid"][i]
            ours = list(zip(e["delay_s"][i][lv], zip(e["n_surface"][i][lv], e["n_bottom"][i][lv])))
            for d, s in ours:
                near = [abs(d - t) for t, s2 in theirs if s2 == s]
                lacks_tracer += not near
                worst = max(worst, min(near)) if near else worst
            for d, s in theirs:
                near = [abs(d - t) for t, s2 in ours if s2 == s]
                lacks_layered += not near or min(near) > 1e-6
        print(f"{name}: {int(e['valid'].sum())} paths, worst delay difference {worst:.2e} s, missing from the layered model "
              f"{lacks_layered}, missing from the tracer {lacks_tracer}")


def cli_fixes() -> None:
    ref = bench.reference_dir() / "bellhop"
    sdown = ref / "sdown_A_2001_step1.env"
    tmp = Path(tempfile.mkdtemp(prefix="acoustix-heldout-layered-"))
    duct = tmp / "duct.env"
    duct.write_text(sdown.read_text().replace(
        "    0.0  1520.0 /\n  100.0  1490.0 /", "    0.0  1500.0 /\n   30.0  1505.0 /\n   70.0  1490.0 /\n  100.0  1496.0 /").replace(
        "20.0 /        ! SD", "25.0 /        ! SD"))
    env = dict(os.environ, ACOUSTIX_CACHE_DIR=str(tmp / "cache"), JAX_PLATFORMS="cpu", ACOUSTIX_PROGRESS="0")
    points = [(1000.0, 40.0), (437.3, 71.2), (1733.1, 12.4), (150.2, 55.5), (60.7, 20.3), (1210.9, 93.0), (800.4, 2.2), (333.3, 19.9),
              (25.0, 50.0), (1900.5, 27.0)]
    for path in (sdown, duct):
        case = read_env(path)
        model = layered.layered_delay_model(case.environment, float(case.source_depths_m[0]), span_rad=math.radians(80.0), max_bounces=2)
        for r, z in points:
            e = jax.device_get(layered.layered_eigenrays(model, r, z))
            d = np.sort(e["delay_s"][e["valid"]])[:5].tolist()
            if len(d) < 3:
                print(f"  {path.name} ({r}, {z}): {len(d)} paths, not localisable")
                continue
            (tmp / "d.json").write_text(json.dumps({"delays_s": d}))
            out = subprocess.run([sys.executable, "-m", "acoustix", "localise", str(path), "--delays", str(tmp / "d.json")], env=env,
                                 capture_output=True, text=True)
            res = json.loads(out.stdout) if out.returncode == 0 else {}
            sol = (res.get("solutions") or [None])[0]
            err = None if sol is None else math.hypot(sol["range_m"] - r, sol["depth_m"] - z)
            print(f"  {path.name} ({r}, {z}): {len(d)} delays, converged {res.get('converged')}, error {err} m")


if __name__ == "__main__":
    against_tracer()
    cli_fixes()
