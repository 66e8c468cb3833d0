"""Benchmark the batched ray tracer on the Bellhop reference cases (protocol: acoustix.experiments.bench).

    .venv/bin/python experiments/bench_arrivals.py [--out DIR] [--case NAME] [--list]

Thesis case: 3116 receivers x 2001 rays (-89..89 deg) against Bellhop's 0.085 s (binary output, 2
cores), in float64 and float32; accuracy against the exact image method. The step is 1 km: in
isovelocity water the rays are straight, RK4 with exactly located events is exact, and receiver ranges
cost no steps (dense output), so every step ends at a boundary or the last range.

Munk: 10001 rays (-80..80 deg) to 100 km against Bellhop -O3's 7.7 s (its step 10 m). Ours: RK4 with a
500 m step (every sound-speed node is an exact event), the ray chunks split over one JAX CPU device per
core (``munk_fine``; ``munk_fine_one_device`` is the same on one device). Accuracy against Bellhop's arrivals, and -- since
Bellhop is not the truth -- both ours and Bellhop's against our converged solution (a 100 m step, whose
delays differ from a 250 m step's by a median 0.002 us).
"""

from __future__ import annotations

import numpy as np

from acoustix.experiments import bench

THESIS_STEP_M = 1000.0
MUNK_STEP_M = 500.0
MUNK_REFERENCE_STEP_M = 100.0


def _thesis_setup(dtype, ray_chunk=None):
    def setup():
        import jax

        jax.config.update("jax_enable_x64", dtype == "float64")
        import jax.numpy as jnp

        from acoustix.environment import make_environment, ssp as ssp_mod
        from acoustix.environment.boundaries import boundary
        from acoustix.rays.arrivals import grid_arrivals
        from acoustix.rays.trace import steps_for

        dt = jnp.float64 if dtype == "float64" else jnp.float32
        env = make_environment(ssp_mod.isovelocity(1500.0, 100.0), 100.0, bottom=boundary("fluid", 1600.0, 1.8, 0.2), frequency_hz=25e3)
        ranges, depths = np.arange(50.0, 200.0 + 1e-9, 2.0), np.arange(10.0, 90.0 + 1e-9, 2.0)
        fan = jnp.radians(jnp.linspace(-89.0, 89.0, 2001, dtype=dt))
        ns = steps_for(env, 65.0, 200.0, THESIS_STEP_M, np.radians(89.0))
        fn = lambda: grid_arrivals(env, 65.0, ranges, depths, launch_angles_rad=fan, ds_m=THESIS_STEP_M, n_steps=ns, n_max=32,  # noqa: E731
                                   min_boundary_amplitude=0.005, ray_chunk=ray_chunk)
        return {"fn": fn, "ranges": ranges, "depths": depths, "n_steps": ns}

    return setup


def _run(state):
    import jax

    return jax.block_until_ready(state["fn"]())


def _thesis_accuracy(state, out):
    from acoustix.rays.image import image_arrivals

    arr, n_found = out
    d, r = np.meshgrid(state["depths"], state["ranges"], indexing="ij")
    img = image_arrivals(65.0, r.ravel(), d.ravel(), 100.0, 1500.0, max_bounces=2)
    got_d, got_ns, got_nb, got_la, v = (np.asarray(x) for x in (arr.delay_s, arr.n_surface, arr.n_bottom, arr.launch_angle_rad, arr.valid))
    errs, missing = [], 0
    for k in range(5):
        m = v & (got_ns == np.asarray(img.n_surface[:, k])[:, None]) & (got_nb == np.asarray(img.n_bottom[:, k])[:, None]) \
            & (np.sign(got_la) == np.sign(np.asarray(img.launch_angle_rad[:, k]))[:, None])
        missing += int((~m.any(axis=1)).sum())
        j = np.argmax(m, axis=1)
        errs.append(np.abs(np.take_along_axis(got_d, j[:, None], 1)[:, 0] - np.asarray(img.delay_s[:, k], float))[m.any(axis=1)])
    errs = np.concatenate(errs)
    return {"vs": "exact image method, direct/S/B/SB/BS at 3116 receivers", "max_delay_error_us": float(errs.max() * 1e6),
            "median_delay_error_us": float(np.median(errs) * 1e6), "missing_paths": missing, "n_steps_budget": int(state["n_steps"]),
            "receivers_with_more_eigenrays_than_slots": int((np.asarray(n_found) > arr.delay_s.shape[1]).sum())}


def _munk_setup(n_rays, ds, angle, devices=None):
    def setup():
        import jax

        jax.config.update("jax_enable_x64", True)
        import jax.numpy as jnp

        from acoustix.environment import make_environment, ssp as ssp_mod
        from acoustix.environment.boundaries import boundary
        from acoustix.rays.arrivals import receiver_arrivals
        from acoustix.rays.trace import steps_for

        ref = bench.load_bellhop_arrivals("munk_deep_fine.json")
        if ref is None:
            raise SystemExit("Bellhop reference munk_deep_fine.json not found (set ACOUSTIX_REFERENCE_DIR)")
        e = ref["environment"]
        env = make_environment(ssp_mod.tabulated(e["ssp"]["z_m"], e["ssp"]["c_mps"], "c-linear"), 5000.0,
                               bottom=boundary("fluid", 1600.0, 1.8, 0.8), frequency_hz=50.0)
        rng = np.array([r["range_m"] for r in ref["receivers"]])
        dep = np.array([r["depth_m"] for r in ref["receivers"]])
        fan = jnp.radians(jnp.linspace(-angle, angle, n_rays))

        def arrivals(step_m):
            ns = steps_for(env, 1000.0, 100e3, step_m, np.radians(min(angle, 30.0)))
            return lambda: receiver_arrivals(env, 1000.0, rng, dep, launch_angles_rad=fan, ds_m=step_m, n_steps=ns, n_max=96,
                                             min_boundary_amplitude=0.005, ray_chunk=1024, devices=devices)

        return {"fn": arrivals(ds), "reference_fn": arrivals(MUNK_REFERENCE_STEP_M), "ref": ref, "env": env, "fan": fan, "ds": ds,
                "n_steps": steps_for(env, 1000.0, 100e3, ds, np.radians(min(angle, 30.0)))}

    return setup


def _nearest_same_path(got, i, n_surface, n_bottom, launch_sign, delay_s):
    m = got["valid"][i] & (got["n_surface"][i] == n_surface) & (got["n_bottom"][i] == n_bottom) \
        & (np.sign(got["launch_angle_rad"][i]) == launch_sign)
    return np.min(np.abs(got["delay_s"][i][m] - delay_s)) if m.any() else None


def _munk_accuracy(state, out):
    import jax

    fields = ("delay_s", "launch_angle_rad", "n_surface", "n_bottom", "valid")
    ours = {k: np.asarray(getattr(out[0], k)) for k in fields}
    conv_e = jax.block_until_ready(state["reference_fn"]())[0]
    conv = {k: np.asarray(getattr(conv_e, k)) for k in fields}
    vs_bellhop, bellhop_vs_conv, ours_vs_conv = [], [], []
    for i, rec in enumerate(state["ref"]["receivers"]):
        for a in rec["arrivals"]:
            key = (a["n_top_bounces"], a["n_bot_bounces"], np.sign(a["src_angle_deg"]))
            d = _nearest_same_path(ours, i, *key, a["delay_s"])
            if d is not None:
                vs_bellhop.append(d)
            d = _nearest_same_path(conv, i, *key, a["delay_s"])
            if d is not None:
                bellhop_vs_conv.append(d)
        for k in np.flatnonzero(conv["valid"][i]):
            d = _nearest_same_path(ours, i, conv["n_surface"][i][k], conv["n_bottom"][i][k], np.sign(conv["launch_angle_rad"][i][k]),
                                   conv["delay_s"][i][k])
            if d is not None:
                ours_vs_conv.append(d)
    us = lambda x, q: float(np.percentile(x, q) * 1e6)  # noqa: E731
    return {"vs": "Bellhop munk_deep_fine (10001 beams, 10 m step)", "n_matched": len(vs_bellhop),
            "median_delay_error_us": us(vs_bellhop, 50), "p90_delay_error_us": us(vs_bellhop, 90),
            "converged_reference": f"acoustix, same fan, ds {MUNK_REFERENCE_STEP_M:g} m",
            "ours_vs_converged_median_us": us(ours_vs_conv, 50), "ours_vs_converged_p90_us": us(ours_vs_conv, 90),
            "ours_vs_converged_max_us": us(ours_vs_conv, 100), "n_ours_vs_converged": len(ours_vs_conv),
            "bellhop_vs_converged_median_us": us(bellhop_vs_conv, 50), "bellhop_vs_converged_p90_us": us(bellhop_vs_conv, 90)}


def _munk_ray_steps(state, out):
    # the steps the rays actually took (each boundary hit and sound-speed node counts one)
    import jax.numpy as jnp

    from acoustix.rays.trace import trace_sampled

    fan = trace_sampled(state["env"], 1000.0, state["fan"], state["ds"], state["n_steps"], jnp.asarray([100e3]), stop_range_m=100e3,
                        min_boundary_amplitude=0.005, ray_chunk=1024)
    return int(np.sum(np.asarray(fan.steps_taken)))


def _gradient_setup():
    """The eigenray delay of a reflected path in a downward-refracting C-linear profile (3 nodes, fluid
    bottom, 121-ray fan, 20 m step), as a function of (receiver range, receiver depth, source depth, the
    surface sound speed): the compile of ``jit(grad)`` of it (issue 11: <= 15 s), with JAX's persistent
    cache off so every run compiles."""
    import jax

    jax.config.update("jax_enable_x64", True)
    jax.config.update("jax_enable_compilation_cache", False)
    import jax.numpy as jnp

    from acoustix.environment import make_environment, ssp as ssp_mod
    from acoustix.environment.boundaries import boundary
    from acoustix.rays.eigenrays import eigenrays
    from acoustix.rays.trace import steps_needed

    fan = jnp.radians(jnp.linspace(-60.0, 60.0, 121))
    n_steps = steps_needed(600.0, 20.0, np.radians(60.0), 100.0, 1.03)

    def delay(p):
        r, z, zs, c_top = p
        prof = ssp_mod.tabulated([0.0, 50.0, 100.0], jnp.stack([c_top, jnp.asarray(1505.0), jnp.asarray(1490.0)]), "c-linear")
        env = make_environment(prof, 100.0, bottom=boundary("fluid", 1600.0, 1.8, 0.2), frequency_hz=10e3)
        return eigenrays(env, zs, r, z, launch_angles_rad=fan, ds_m=20.0, n_steps=n_steps, n_max=6).delay_s[2]

    return {"grad": jax.grad(delay), "p0": jnp.asarray([600.0, 40.0, 20.0, 1520.0])}


def _gradient_compile(state):
    """Trace, lower and compile a fresh ``jit(grad)`` (a new function object: nothing is reused), then
    evaluate it once."""
    import time

    import jax

    g = state["grad"]
    t0, c0 = time.perf_counter(), bench.process_cpu_s()
    lowered = jax.jit(lambda p: g(p)).lower(state["p0"])
    t1, c1 = time.perf_counter(), bench.process_cpu_s()
    compiled = lowered.compile()
    t2, c2 = time.perf_counter(), bench.process_cpu_s()
    out = jax.block_until_ready(compiled(state["p0"]))
    state.setdefault("phases", []).append({"trace_lower_s": t1 - t0, "trace_lower_cpu_s": c1 - c0, "compile_s": t2 - t1, "compile_cpu_s": c2 - c1})
    return out


def _gradient_extra(state, out):
    return {"phases": state.get("phases", []), "gradient": [float(v) for v in out], "finite": bool(np.all(np.isfinite(out))),
            "target_s": 15.0}


CASES = [
    bench.Case("thesis_rays_float64", f"ray-traced arrivals, thesis case, 3116 receivers x 2001 rays, ds {THESIS_STEP_M:g} m, float64",
               _thesis_setup("float64"), _run, accuracy=_thesis_accuracy, bellhop=("iso_bin_2001", "iso_A_2001"),
               params={"n_rays": 2001, "n_receivers": 3116, "ds_m": THESIS_STEP_M, "precision": "float64"}, n_warm=7),
    bench.Case("thesis_rays_float64_two_devices", "the same thesis case on two JAX devices (the fan in two chunks of 1024 rays, "
               "one a core)", _thesis_setup("float64", ray_chunk=1024), _run, accuracy=_thesis_accuracy, bellhop=("iso_bin_2001", "iso_A_2001"),
               params={"n_rays": 2001, "n_receivers": 3116, "ds_m": THESIS_STEP_M, "precision": "float64", "devices": "one per core"},
               n_warm=7, host_devices=True),
    bench.Case("thesis_rays_float32", f"ray-traced arrivals, thesis case, 3116 receivers x 2001 rays, ds {THESIS_STEP_M:g} m, float32",
               _thesis_setup("float32"), _run, accuracy=_thesis_accuracy, bellhop=("iso_bin_2001", "iso_A_2001"),
               params={"n_rays": 2001, "n_receivers": 3116, "ds_m": THESIS_STEP_M, "precision": "float32"}, n_warm=7),
    bench.Case("munk_fine", f"Munk deep water, 10001 rays -80..80 deg, ds {MUNK_STEP_M:g} m, to 100 km, 12 receivers",
               _munk_setup(10001, MUNK_STEP_M, 80.0), _run, accuracy=_munk_accuracy, ray_steps=_munk_ray_steps,
               bellhop=("munk_A_fine",), params={"n_rays": 10001, "ds_m": MUNK_STEP_M, "range_km": 100, "devices": "one per core"},
               n_warm=3, host_devices=True),
    bench.Case("munk_fine_one_device", "the same Munk case on one JAX device (one core for the traced loop)",
               _munk_setup(10001, MUNK_STEP_M, 80.0, devices=1), _run, ray_steps=_munk_ray_steps, bellhop=("munk_A_fine",),
               params={"n_rays": 10001, "ds_m": MUNK_STEP_M, "range_km": 100, "devices": 1}, n_warm=3),
    bench.Case("eigenray_gradient_jit_compile", "jit(grad) of one eigenray delay w.r.t. receiver range and depth, source depth "
               "and an SSP value (C-linear, 3 nodes, 121 rays): trace + lower + compile from nothing, each call",
               _gradient_setup, _gradient_compile, extra=_gradient_extra, params={"n_rays": 121, "target_s": 15.0}, n_warm=1),
]

if __name__ == "__main__":
    raise SystemExit(bench.main(CASES, __file__))
