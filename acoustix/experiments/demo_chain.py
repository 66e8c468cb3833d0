"""The whole chain for one receiver: eigenrays -> transmission -> channel -> correlation -> peaks ->
both localisers (what ``acoustix demo`` runs after the box-wide eigenrays).

1. Eigenrays of the receiver by the ray tracer (:func:`acoustix.rays.eigenrays`, bracketing + root
   refinement) in the config's environment, up to ``arrivals.max_bounces`` reflections.
2. The ``[signal]`` code modulated (BPSK at 25 kHz, 100 us chips) at the SR-1 hydrophone's
   101,562 Hz (thesis ch. 8), through the eq. 6.1 channel with the eigenrays' amplitudes (real
   part: 0 or pi reflection phases in this environment), plus white noise. The demo uses a degree-7
   Gold code of 127 chips: the thesis's degree-5 code (31 chips) repeated to 100 chips correlates with
   itself every 3.1 ms, which puts false peaks between the multipath arrivals.
3. Matched filter, peaks (``[signal]`` detector settings), delays since emission.
4. The gradient-refined and the exhaustive localisers on those delays.
"""

from __future__ import annotations

import dataclasses
import math
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

HYDROPHONE_RATE_HZ = 101_562.0


def run_chain(cfg, receiver_range_m: float, receiver_depth_m: float, *, snr_db: float = 20.0, seed: int = 0,
              sample_rate_hz: float = HYDROPHONE_RATE_HZ, relative_threshold_db: float = 15.0) -> dict:
    """Run the chain; returns a dict of arrays (for figures) and a JSON-able ``summary``.

    ``relative_threshold_db``: peaks more than this below the strongest are dropped. The correlation
    sidelobes of a 127-chip Gold code sit 16-19 dB below its mainlobe (about 1/sqrt(127)), above the
    noise-floor threshold of the peak picker, so without this they would outnumber the arrivals.
    """
    import jax
    import jax.numpy as jnp

    from acoustix.experiments import build
    from acoustix.experiments.fix import compile_and_run, stored_program
    from acoustix.experiments.jobs.localise import max_delay_s
    from acoustix.experiments.jobs.signal_study import chips_for, template_for
    from acoustix.localisation import exhaustive as ex
    from acoustix.localisation import gradient as gr
    from acoustix.rays.image import image_arrivals

    env_cfg = cfg.environment
    env = build.environment(cfg)
    zs = cfg.source.depth_m
    r, z = receiver_range_m - cfg.source.range_m, receiver_depth_m
    times = {}

    # 1. eigenrays (ray tracer: the localisers' eigenray search, refined by re-tracing), kept to
    # max_bounces reflections like the localisers' model
    # The exhaustive localiser's fan depends on the config alone: it compiles in a second thread while
    # the eigenray search compiles here (XLA compiles without the GIL; two cores, two programs).
    one = dataclasses.replace(cfg, receivers=dataclasses.replace(cfg.receivers, ranges_m=None, depths_m=None,
                                                                  positions_m=((receiver_range_m, receiver_depth_m),)))
    pool = ThreadPoolExecutor(max_workers=1)
    lcfg_fan = _localiser_config(cfg, sample_rate_hz)
    pending_fan = pool.submit(build.exhaustive_fan, lcfg_fan, max_delay_s(one), env=env)
    t0 = time.perf_counter()
    search = build.eigenray_delay_model(env, zs, r, cfg.rays.ds_m, max_bounces=cfg.arrivals.max_bounces)
    e = stored_program(_eigenrays_at)(dataclasses.replace(search, refine=True), jnp.asarray(r, float), jnp.asarray(z, float))
    keep = np.asarray(e.valid) & (np.asarray(e.n_surface) + np.asarray(e.n_bottom) <= cfg.arrivals.max_bounces)
    delay_true = np.asarray(e.delay_s)[keep]
    amp = np.asarray(e.complex_amplitude)[keep]
    rays = {k: np.asarray(getattr(e, k))[keep] for k in ("launch_angle_rad", "arrival_angle_rad", "n_surface", "n_bottom")}
    times["eigenrays_s"] = time.perf_counter() - t0
    image = np.sort(np.asarray(image_arrivals(zs, r, z, env_cfg.water_depth_m, env_cfg.sound_speed_m_s, max_bounces=cfg.arrivals.max_bounces).delay_s))

    # 2. transmission and channel, sampled at the hydrophone rate: the (ideal) BPSK waveform is band-
    # limited well below 50 kHz, so fractional delays by the FFT phase ramp are exact at 101,562 Hz.
    t0 = time.perf_counter()
    sig = dataclasses.replace(cfg.signal, sample_rate_hz=sample_rate_hz)
    chips = chips_for(sig.code)
    x = template_for(sig, chips, sig.modulation)
    n_out = int(math.ceil((delay_true.max() + len(x) / sample_rate_hz + 5e-3) * sample_rate_hz))
    y = np.asarray(stored_program(_received, ("sample_rate_hz", "n_out"))(
        jnp.asarray(x), jnp.asarray(delay_true), jnp.asarray(amp.real), jnp.asarray(np.abs(amp)), jax.random.PRNGKey(seed),
        jnp.asarray(snr_db, float), sample_rate_hz=float(sample_rate_hz), n_out=n_out))
    times["channel_s"] = time.perf_counter() - t0

    # 3. matched filter and peaks, with the template at the hydrophone rate
    t0 = time.perf_counter()
    template = x
    yn = jnp.asarray(y / np.max(np.abs(y)))
    sep = int(round(sig.min_separation_s * sample_rate_hz))
    peaks, det = stored_program(_detect, ("detector", "threshold_db", "min_separation", "max_peaks"))(
        yn, jnp.asarray(template), detector=sig.detector, threshold_db=float(sig.threshold_db), min_separation=sep,
        max_peaks=int(sig.max_peaks))
    det = np.asarray(det)
    amp_pk = np.asarray(peaks.amplitude)
    valid = np.asarray(peaks.valid)
    valid = valid & (amp_pk >= amp_pk[valid].max() * 10.0 ** (-relative_threshold_db / 20.0))
    observed = np.sort(np.asarray(peaks.index)[valid] / sample_rate_hz)
    times["correlation_peaks_s"] = time.perf_counter() - t0

    # 4. both localisers; sigma from the sampling: a peak refined to ~1/10 sample
    t0 = time.perf_counter()
    lcfg = lcfg_fan
    sigma = lcfg.localise.sigma_s
    model, box, st = build.delay_model(lcfg), build.search_box(lcfg), build.gradient_settings(lcfg)
    obs, mask = jnp.asarray(observed), jnp.ones(observed.shape, bool)
    compile_g, run_g, gfix = compile_and_run(gr.localise_one_jit, model, box, st, obs, mask)
    fan, xst = pending_fan.result()
    pool.shutdown()
    compile_x, run_x, xfix = compile_and_run(ex.localise_one_jit, fan, xst, obs, mask)
    times["localisers_s"] = time.perf_counter() - t0
    cov = np.asarray(gfix.covariance_m2[0])
    out_g = {"converged": bool(gfix.converged), "ambiguous": bool(gfix.ambiguous),
             "range_m": float(gfix.range_m[0]), "depth_m": float(gfix.depth_m[0]),
             "std_range_m": float(math.sqrt(cov[0, 0])), "std_depth_m": float(math.sqrt(cov[1, 1])),
             "n_inliers": int(gfix.n_inliers[0]), "runtime_s": run_g, "compile_s": compile_g}
    out_x = {"converged": bool(xfix.converged), "ambiguous": bool(xfix.ambiguous),
             "range_m": float(xfix.range_m[0]), "depth_m": float(xfix.depth_m[0]), "runtime_s": run_x, "compile_s": compile_x,
             "ray_amount": cfg.localise.exhaustive_ray_amount, "ds_m": cfg.localise.exhaustive_ds_m, "x_t_m": cfg.localise.intersection_threshold_m}
    for o in (out_g, out_x):
        if not o["converged"]:
            o["range_m"] = o["depth_m"] = None
        else:
            o["e_r_m"] = receiver_range_m - o["range_m"]
            o["e_z_m"] = receiver_depth_m - o["depth_m"]
    if not out_g["converged"]:
        out_g["std_range_m"] = out_g["std_depth_m"] = None
    summary = {
        "receiver": {"range_m": receiver_range_m, "depth_m": receiver_depth_m},
        "eigenrays": [{"delay_s": float(d), "image_delay_s": float(image[np.argmin(np.abs(image - d))]),
                       "n_surface": int(s), "n_bottom": int(b), "launch_angle_deg": math.degrees(float(la)),
                       "amplitude": float(abs(a))}
                      for d, s, b, la, a in zip(delay_true, rays["n_surface"], rays["n_bottom"], rays["launch_angle_rad"], amp)],
        "signal": {"code": sig.code.kind, "n_chips": int(len(chips)), "modulation": sig.modulation, "sample_rate_hz": sample_rate_hz,
                   "snr_db": snr_db, "detector": sig.detector,
                   "relative_threshold_db": relative_threshold_db},
        "detected_delays_s": [float(d) for d in observed],
        "sigma_s": sigma, "gradient": out_g, "exhaustive": out_x, "times_s": times,
    }
    return {"summary": summary, "received": y, "sample_rate_hz": sample_rate_hz, "detector": det, "peaks_s": observed,
            "true_delays_s": delay_true, "launch_angle_rad": rays["launch_angle_rad"], "env": env,
            "model": model, "settings": st, "observed": obs, "fan": fan}


def _localiser_config(cfg, sample_rate_hz: float):
    """``cfg`` with the localisers' settings of the chain: exact scenario, synchronised, and sigma no
    finer than a tenth of a sample (a peak is refined to about that)."""
    sigma = max(cfg.localise.sigma_s, 0.1 / sample_rate_hz)
    return dataclasses.replace(cfg, localise=dataclasses.replace(cfg.localise, sigma_s=sigma, scenario="exact", unsynchronised=False))


def _eigenrays_at(model, range_m, depth_m):
    """The model's full eigenray search at one position (one stored program: :func:`stored_program`)."""
    return model.eigenrays(range_m, depth_m)


def _received(x, delay_s, amplitude, abs_amplitude, key, snr_db, *, sample_rate_hz: float, n_out: int):
    """The eq. 6.1 channel output of ``x`` plus white noise at ``snr_db`` re the strongest copy (one
    compiled program)."""
    from acoustix.signals import channel

    y = channel.synthesize(x, sample_rate_hz, delay_s, amplitude, n_out=n_out, method="fft")
    return channel.add_noise(key, y, snr_db, channel.reference_power(x, abs_amplitude))


def _detect(received, template, *, detector: str, threshold_db: float, min_separation: int, max_peaks: int):
    """(peaks, detector output) of the matched filter (one compiled program)."""
    from acoustix.signals import receiver

    out = receiver.detector_output(received, template, detector)
    return receiver.pick_peaks(out, threshold_db=threshold_db, max_peaks=max_peaks, min_separation=min_separation), out


def mismatch_surface(model, observed_s, ranges_m, depths_m, cap_s: float = float("inf")):
    """The coarse-grid objective of the gradient localiser over a (depth, range) grid: the sum over
    observed delays of the distance to the nearest predicted delay, each capped at ``cap_s`` (the
    localiser caps at ``GradientSettings.coarse_cap_s``; uncapped by default, so a figure of it does
    not flatten into a plateau away from the answer).

    Returns: mismatch_s [n_z, n_r].
    """
    import jax.numpy as jnp

    from acoustix.experiments.fix import stored_program

    zz, rr = np.meshgrid(depths_m, ranges_m, indexing="ij")
    out = stored_program(_mismatch)(model, jnp.asarray(observed_s), jnp.asarray(rr.ravel()), jnp.asarray(zz.ravel()),
                                    jnp.asarray(cap_s, dtype=jnp.asarray(observed_s).dtype))
    return np.asarray(out).reshape(zz.shape)


def _mismatch(model, observed_s, ranges_m, depths_m, cap_s):
    """:func:`mismatch_surface` at the points ``(ranges_m[i], depths_m[i])`` (one compiled program)."""
    import jax
    import jax.numpy as jnp

    from acoustix.localisation.association import associate

    def one(r, z):
        pred, valid = model(r, z)
        _, res = associate(observed_s, pred, valid)
        return jnp.sum(jnp.minimum(jnp.abs(res), cap_s))

    return jax.vmap(one)(ranges_m, depths_m)
