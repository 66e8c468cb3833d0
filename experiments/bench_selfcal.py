"""Benchmark of self-calibrating localisation (protocol: acoustix.experiments.bench; run by ``make bench``).

Cases (shared machines make timings noisy: each record carries the load average):

1. ``warm_joint_fix``: one joint single-ping fix (position + sound speed + water depth, image model,
   10 us noise, the thesis box in 1510 m/s and 101 m water against a 1500 m/s, 100 m model); cold =
   first call with compilation, warm = median of 30 calls on different receivers; target <= 20 ms.
   Its accuracy block: position error and sound-speed error of those fixes against their CRLB.
2. ``warm_nominal_fix``: the same receivers with the nominal model and the plain gradient localiser
   (the cost the joint estimate adds).
3. ``warm_joint_track16``: the multi-ping fit of 16 pings (given the single-ping fixes), warm.
4. ``refracting_group_fit``: the refracting variant (``configs/self_calibration_refracting.toml``):
   one joint fit of 4 receivers' positions with the profile offset, gradient and water depth through
   the ray-traced eigenrays (forward-mode Jacobian through the tracer), started 1 m and the nominal
   ocean away; cold = the compile (minutes), warm = median of 2.
5. ``warm_amplitude_fit``: one ping's position, sound speed, water depth, log-gain and bottom sound
   speed from delays and log-amplitudes (image paths, Rayleigh bottom; 10 us, 0.5 dB).

Usage: ``python experiments/bench_selfcal.py [--out DIR] [--case NAME] [--list]``.
"""

from __future__ import annotations

from pathlib import Path

from acoustix.experiments import bench

ROOT = Path(__file__).resolve().parents[1]


def _setup(which):
    def setup():
        import jax
        import jax.numpy as jnp
        import numpy as np

        jax.config.update("jax_enable_x64", True)
        from acoustix.experiments.config import load_config
        from acoustix.experiments.jobs import self_calibration as job
        from acoustix.localisation import gradient as gr
        from acoustix.localisation import joint as J

        cfg = load_config(ROOT / "configs" / "self_calibration.toml")
        param, truth, box, st, st_nom, js = job._parts(cfg)
        rng = np.random.default_rng(0)
        pos = np.stack([rng.uniform(50, 200, 32), rng.uniform(10, 90, 32)], axis=1)
        obs, mask = job._observe(cfg, truth, pos[:, 0], pos[:, 1], [[1, i] for i in range(32)])
        inputs = [(jnp.asarray(o), jnp.asarray(m)) for o, m in zip(obs, mask)]
        state = {"inputs": inputs, "i": 0, "pos": pos, "truth": cfg.self_calibration.true_sound_speed_m_s, "outs": []}
        if which == "joint":
            state.update(fn=J.joint_localise_one_jit, args=(param, box, st, js))
        elif which == "nominal":
            state.update(fn=gr.localise_one_jit, args=(param.model, box, st_nom))
        else:  # track of 16 pings: single fixes precomputed (not timed), the multi-ping fit timed
            track_r, track_z = job._track_positions(cfg, box, 80.0, 40.0, 16)
            o, m = job._observe(cfg, truth, track_r, track_z, [[2, k] for k in range(16)])
            o, m = jnp.asarray(o), jnp.asarray(m)
            single = jax.block_until_ready(J.joint_localise_batch(param, box, st, js, o, m, batch_size=16))
            fit = jax.jit(lambda o, m, s: J.joint_localise_pings(param, box, st, js, o, m, single=s))
            state.update(fn=fit, args=(), inputs=[(o, m)], single=single)
        return state

    return setup


def _setup_refracting():
    import jax
    import jax.numpy as jnp
    import numpy as np

    jax.config.update("jax_enable_x64", True)
    from acoustix.experiments.config import load_config
    from acoustix.experiments.jobs import self_calibration_refracting as job
    from acoustix.localisation import joint as J

    cfg = load_config(ROOT / "configs" / "self_calibration_refracting.toml")
    param, p_true, _, box, st, _, js = job.parts(cfg)
    r, z = np.array([110.0, 125.0, 140.0, 155.0]), np.full(4, 60.0)
    d, valid, _ = job._truth(param, p_true, jnp.asarray(r), jnp.asarray(z))
    rng = np.random.default_rng(0)
    obs = np.where(np.asarray(valid), np.asarray(d) + rng.normal(0, cfg.self_calibration.noise_s, d.shape), 0.0)
    pos0 = jnp.asarray(np.stack([r + 1.0, z - 1.0, np.zeros(4)], axis=1))
    fit = jax.jit(J.joint_refine_pings)
    return {"fn": fit, "args": (param, box, st, js), "inputs": [(jnp.asarray(obs), jnp.asarray(valid))], "i": 0, "outs": [],
            "tail": (pos0, param.nominal())}


def _setup_amplitude():
    import jax
    import jax.numpy as jnp
    import numpy as np

    jax.config.update("jax_enable_x64", True)
    from acoustix.environment import boundaries as B
    from acoustix.localisation import amplitudes as A
    from acoustix.localisation.models import ImageDelayModel

    model = ImageDelayModel(jnp.asarray(65.0), jnp.asarray(100.0), jnp.asarray(1500.0), max_bounces=2)
    param = A.amplitude_parametrisation(model, B.boundary("vacuum"), B.boundary("fluid", 1600.0, 1.8, 0.2), 25000.0,
                                        ("sound_speed", "water_depth", "bottom_sound_speed"))
    truth = param.apply(jnp.asarray([1510.0, 101.0, 1650.0]))
    rng = np.random.default_rng(0)
    inputs = []
    for k in range(8):
        r, z = rng.uniform(60, 190), rng.uniform(15, 85)
        d, la, _ = truth.arrivals(r, z)
        inputs.append((jnp.asarray(d + rng.normal(0, 1e-5, 5))[None], jnp.asarray(la + 2.0 + rng.normal(0, 0.058, 5))[None],
                       jnp.asarray([[r + 1.0, z - 1.0, 0.0]])))
    fit = jax.jit(A.joint_fit_with_amplitudes, static_argnames=("unsynchronised", "n_iterations"))
    return {"fit": fit, "param": param, "inputs": inputs, "i": 0, "outs": []}


def _run_amplitude(state):
    import jax
    import jax.numpy as jnp

    d, la, pos0 = state["inputs"][state["i"] % len(state["inputs"])]
    state["i"] += 1
    return jax.block_until_ready(state["fit"](state["param"], d, la, jnp.ones(d.shape, bool), pos0, state["param"].nominal(), 1e-5, 0.058))


def _run(state):
    import jax

    d, m = state["inputs"][state["i"] % len(state["inputs"])]
    k = state["i"] % len(state["inputs"])
    state["i"] += 1
    extra = (state["single"],) if "single" in state else state.get("tail", ())
    out = jax.block_until_ready(state["fn"](*state["args"], d, m, *extra))
    state["outs"].append((k, out))
    return out


def _joint_accuracy(state, out):
    import numpy as np

    err, crlb, dc, sc = [], [], [], []
    for k, fx in state["outs"]:
        r, z = state["pos"][k]
        err.append(float(np.hypot(float(fx.range_m[0]) - r, float(fx.depth_m[0]) - z)))
        crlb.append(float(np.sqrt(np.trace(np.asarray(fx.covariance_m2[0])))))
        dc.append(float(fx.environment[0]) - state["truth"])
        sc.append(float(np.sqrt(fx.environment_covariance[0, 0])))
    dc, sc = np.array(dc), np.array(sc)
    return {"n_fixes": len(err), "mean_error_m": float(np.mean(err)), "mean_crlb_m": float(np.mean(crlb)),
            "sound_speed_within_3_sigma_pct": 100.0 * float(np.mean(np.abs(dc) <= 3 * sc)), "target_warm_s": 0.02}


CASES = [
    bench.Case("warm_joint_fix", "one joint fix: position + sound speed + water depth (image model, thesis box, 10 us noise)",
               _setup("joint"), _run, accuracy=_joint_accuracy, params={"estimate": ["sound_speed", "water_depth"]}, n_warm=30),
    bench.Case("warm_nominal_fix", "one gradient fix with the nominal (mismatched) model, same receivers", _setup("nominal"), _run,
               params={"localiser": "gradient"}, n_warm=30),
    bench.Case("warm_joint_track16", "multi-ping joint fit of 16 pings sharing the ocean (single-ping fixes given)", _setup("track"), _run,
               params={"n_pings": 16}, n_warm=5),
    bench.Case("refracting_group_fit", "refracting variant: 4 receivers + profile offset, gradient, water depth through the eigenrays (jacfwd)",
               _setup_refracting, _run, params={"receivers": 4, "estimate": ["ssp_offset", "ssp_gradient", "water_depth"]}, n_warm=2),
    bench.Case("warm_amplitude_fit", "one ping: position, sound speed, water depth, gain, bottom sound speed from delays + amplitudes",
               _setup_amplitude, _run_amplitude, params={"estimate": ["sound_speed", "water_depth", "bottom_sound_speed"]}, n_warm=8),
]

if __name__ == "__main__":
    raise SystemExit(bench.main(CASES, __file__))
