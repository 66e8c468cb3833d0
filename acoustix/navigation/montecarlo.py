"""One mission end to end (simulate, dead-reckon, filter) and its Monte-Carlo batch."""

from __future__ import annotations


import jax
import jax.numpy as jnp

from acoustix.navigation.ekf import FilterSettings, initial_state, run_ekf
from acoustix.navigation.metrics import nees
from acoustix.navigation.mission import Mission, PingModel, SensorModel, simulate


def run_mission(truth_model, model, m: Mission, sensors: SensorModel, pings: PingModel, st: FilterSettings, key, reuse=None,
                waveform=None) -> dict:
    """Simulate one run with ``truth_model`` and filter it with ``model``.

    Returns a dict of arrays over the pings ``[n_pings, ...]``: ``truth_m``, ``filter_m``,
    ``dead_reckoning_m`` [.., 3]; ``covariance_m2`` [.., 3, 3]; ``nees`` (3-D position); ``n_used``,
    ``nis``; ``observed_s``, ``observed_mask`` (the pings, for independent fixes); ``clock_offset_s``
    and the filter's ``clock_offset_est_s``.

    ``reuse``: a :class:`~acoustix.navigation.rayreuse.ReuseSettings` for eigenray delay models (both
    models are then ``EigenrayDelayModel``): truth and filter carry their eigenrays from ping to ping
    (the result gains ``fresh_truth``, ``fresh_filter``: pings with a fresh fan search;
    ``recentred_filter``: pings whose update was redone about the posterior; ``traces_truth``: the
    truth's Newton traces per ping). Run such
    missions unbatched (:func:`run_single`).
    """
    extra = {}
    if reuse is None:
        paths = None
        if waveform is not None:
            from acoustix.navigation.waveform import model_paths

            paths = model_paths(truth_model, waveform.env, m)
        truth, meas = simulate(truth_model, m, sensors, pings, key, waveform=waveform, paths=paths)
        x0, P0 = initial_state(meas.dr_start_m, sensors)
        track = run_ekf(model, st, meas, x0, P0)
    else:
        from acoustix.navigation.rayreuse import received_delays_reuse, run_ekf_reuse

        d, v, amp, slow, fresh_truth, traces = received_delays_reuse(truth_model, m, reuse)
        truth, meas = simulate(truth_model, m, sensors, pings, key, true_delays=(d, v), waveform=waveform, paths=(amp, slow))
        x0, P0 = initial_state(meas.dr_start_m, sensors)
        track, fresh_filter, recentred = run_ekf_reuse(model, st, meas, x0, P0, reuse)
        extra = {"fresh_truth": fresh_truth, "fresh_filter": fresh_filter, "recentred_filter": recentred, "traces_truth": traces}
    err = track.position_m - truth.position_m
    return {
        "truth_m": truth.position_m, "filter_m": track.position_m, "dead_reckoning_m": meas.dead_reckoning_m(),
        "covariance_m2": track.position_covariance_m2, "nees": nees(err, track.position_covariance_m2),
        "n_used": track.n_used, "nis": track.nis, "observed_s": meas.delay_s, "observed_mask": meas.mask,
        "clock_offset_s": truth.clock_offset_s, "clock_offset_est_s": track.state[:, 8] * 1e-6, **extra,
    }


@jax.jit
def run_batch(truth_model, model, m: Mission, sensors: SensorModel, pings: PingModel, st: FilterSettings, keys, waveform=None) -> dict:
    """:func:`run_mission` vmapped over ``keys [n_runs, 2]``: every array gains a leading run axis."""
    return jax.vmap(lambda k: run_mission(truth_model, model, m, sensors, pings, st, k, waveform=waveform))(keys)


@jax.jit
def run_single(truth_model, model, m: Mission, sensors: SensorModel, pings: PingModel, st: FilterSettings, key, reuse=None,
               waveform=None) -> dict:
    """:func:`run_mission` of one key, jitted (the ray-reuse missions: their fresh searches are a
    ``lax.cond`` that a ``vmap`` would turn into a search at every ping)."""
    return run_mission(truth_model, model, m, sensors, pings, st, key, reuse, waveform)


def run_keys(seed: int, runs) -> jnp.ndarray:
    """The PRNG key of each Monte-Carlo run index (independent of how runs are chunked)."""
    base = jax.random.PRNGKey(seed)
    return jax.vmap(lambda i: jax.random.fold_in(base, i))(jnp.asarray(runs))
