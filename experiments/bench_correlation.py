"""Benchmark: batched FFT matched filter (acoustix.signals.correlation) vs scipy.signal.fftconvolve.

3116 received signals (the thesis receiver box) of 10 ms at 1 MHz, correlated with a 10 ms Gold/BPSK
template (100 chips of 100 us), on the same data (same seed) in each case. Cases: acoustix float64 and
float32, scipy ``fftconvolve`` float64 and float32, and the acoustix envelope (float64, float32);
each runs in its own process (protocol: acoustix.experiments.bench), cold = with compile, warm =
median of 5. The ``_2dev`` cases split the batch over two host devices, i.e. both cores of a 2-core
machine (``correlate(..., devices=2)``; scipy's ``fftconvolve`` has no such option). Accuracy: the first 64 signals against scipy ``fftconvolve`` in float64 (correlation)
and ``scipy.signal.hilbert`` of the zero-padded correlation (envelope); ``max_rel_diff`` is relative
to the largest reference value. Targets (issue 18): >= 2x scipy in both precisions, max_abs_diff
<= 1e-12 (float64), max_rel_diff <= 1e-5 (float32), peak memory <= 1 GB.

    .venv/bin/python experiments/bench_correlation.py [--out DIR] [--case NAME] [--list]
"""

from __future__ import annotations

import numpy as np

from acoustix.experiments import bench

N_SIGNALS, N_SAMPLES, FS_HZ = 3116, 10_000, 1e6


def _blocks(dtype, step=64):
    """The batch in blocks of ``step`` signals (start, [step, N_SAMPLES]) and the template [10000]."""
    import jax

    jax.config.update("jax_enable_x64", True)
    from acoustix.signals import channel, codes, modulation

    template = modulation.modulate(codes.gold(n_chips=100), "bpsk", FS_HZ)  # 10000 samples
    rng = np.random.default_rng(0)
    delays = rng.uniform(0, 5e-3, (N_SIGNALS, 1))  # a copy at a random delay plus noise

    def gen():
        for i in range(0, N_SIGNALS, step):
            clean = np.asarray(channel.synthesize(template, FS_HZ, delays[i:i + step], n_out=N_SAMPLES))
            yield i, (clean + rng.standard_normal(clean.shape)).astype(dtype)

    return gen(), np.asarray(template).astype(dtype)


def _data(dtype):
    """The batch as one numpy array [N_SIGNALS, N_SAMPLES] and the template."""
    blocks, template = _blocks(dtype)
    received = np.empty((N_SIGNALS, N_SAMPLES), dtype)
    for i, block in blocks:  # in blocks: the synthesis must not set the peak memory measured
        received[i:i + len(block)] = block
    return received, template


def _jax_setup(dtype, what="correlate", devices=1):
    def setup():
        from functools import partial

        import jax
        import jax.numpy as jnp

        from acoustix.signals import correlation

        @partial(jax.jit, donate_argnums=0)
        def put(y, block, i):
            return jax.lax.dynamic_update_slice_in_dim(y, block, i, axis=0)

        # the batch is written block by block into one device array (donated: in place), so it is
        # held once, never as a host copy beside the device copy; only what the accuracy check needs
        # stays on the host
        blocks, x = _blocks(dtype)
        y = jnp.zeros((N_SIGNALS, N_SAMPLES), dtype)
        head = []
        for i, block in blocks:
            y = put(y, jnp.asarray(block), i)
            if i < 64:
                head.append(block[:64 - i])
        fn = partial(getattr(correlation, what), devices=devices)
        if devices > 1:  # the batch laid out over the devices, as a receiver writing each core's share would
            from jax.sharding import Mesh, NamedSharding, PartitionSpec

            y = jax.device_put(y, NamedSharding(Mesh(np.array(jax.devices()[:devices]), ("batch",)), PartitionSpec("batch")))
        return {"fn": fn, "y": y.block_until_ready(), "x": jnp.asarray(x), "y_np": np.concatenate(head)[:64], "x_np": x}

    return setup


def _jax_run(state):
    return state["fn"](state["y"], state["x"]).block_until_ready()


def _scipy_setup(dtype):
    def setup():
        y, x = _data(dtype)
        return {"y_np": y, "x_np": x, "rev": x[::-1][None, :]}

    return setup


def _scipy_run(state):
    import scipy.signal

    return scipy.signal.fftconvolve(state["y_np"], state["rev"], mode="full", axes=1)


def _reference(state):
    import scipy.signal

    x = state["x_np"].astype(float)
    ref = scipy.signal.fftconvolve(state["y_np"][:64].astype(float), x[::-1][None, :], mode="full", axes=1)
    return ref / np.sum(x**2)  # lags -(n_x - 1) .. n_y - 1


def _jax_accuracy(state, out):
    n_x = len(state["x_np"])
    ref = _reference(state)[:, n_x - 1:n_x - 1 + N_SAMPLES]
    err = np.max(np.abs(np.asarray(out)[:64] - ref))
    return {"vs": "scipy.signal.fftconvolve float64 (first 64 signals)",
            "max_abs_diff": float(err), "max_rel_diff": float(err / np.max(np.abs(ref)))}


def _envelope_accuracy(state, out):
    import scipy.signal

    from acoustix.signals.correlation import plan

    n_x = len(state["x_np"])
    n_fft = plan(N_SAMPLES, n_x).n_fft
    full = _reference(state)
    circ = np.zeros((full.shape[0], n_fft))
    lags = np.arange(-(n_x - 1), N_SAMPLES)
    circ[:, lags % n_fft] = full
    ref = np.abs(scipy.signal.hilbert(circ, axis=1))[:, :N_SAMPLES]
    err = np.max(np.abs(np.asarray(out)[:64] - ref))
    return {"vs": "|scipy.signal.hilbert| of the zero-padded float64 correlation (first 64 signals)",
            "max_abs_diff": float(err), "max_rel_diff": float(err / np.max(ref))}


_P = {"n_signals": N_SIGNALS, "signal_samples": N_SAMPLES, "template_samples": 10_000, "sample_rate_hz": FS_HZ}
CASES = [
    bench.Case("correlation_jax_float64", "acoustix batched FFT correlation, 3116 x 10 ms at 1 MHz, float64",
               _jax_setup(np.float64), _jax_run, accuracy=_jax_accuracy, params={**_P, "precision": "float64"}),
    bench.Case("correlation_scipy_float64", "scipy.signal.fftconvolve on the same batch, float64",
               _scipy_setup(np.float64), _scipy_run, params={**_P, "precision": "float64"}),
    bench.Case("correlation_jax_float32", "acoustix batched FFT correlation, float32",
               _jax_setup(np.float32), _jax_run, accuracy=_jax_accuracy, params={**_P, "precision": "float32"}),
    bench.Case("correlation_scipy_float32", "scipy.signal.fftconvolve, float32",
               _scipy_setup(np.float32), _scipy_run, params={**_P, "precision": "float32"}),
    # both cores: the batch split over two host devices (JAX started with two CPU devices)
    bench.Case("correlation_jax_float64_2dev", "acoustix batched FFT correlation, float64, batch split over 2 host devices (both cores)",
               _jax_setup(np.float64, devices=2), _jax_run, accuracy=_jax_accuracy, params={**_P, "precision": "float64", "devices": 2},
               host_devices=True),
    bench.Case("correlation_jax_float32_2dev", "acoustix batched FFT correlation, float32, batch split over 2 host devices (both cores)",
               _jax_setup(np.float32, devices=2), _jax_run, accuracy=_jax_accuracy, params={**_P, "precision": "float32", "devices": 2},
               host_devices=True),
    bench.Case("envelope_jax_float64", "acoustix analytic-signal envelope of the correlation, float64",
               _jax_setup(np.float64, "envelope"), _jax_run, accuracy=_envelope_accuracy,
               params={**_P, "precision": "float64"}),
    bench.Case("envelope_jax_float32", "acoustix analytic-signal envelope of the correlation, float32",
               _jax_setup(np.float32, "envelope"), _jax_run, accuracy=_envelope_accuracy,
               params={**_P, "precision": "float32"}),
]

def finish(records: list[dict], out_dir) -> list[str]:
    """Add ``speedup_vs_scipy`` (scipy warm median / ours, same precision, same run) to each acoustix record."""
    import sys

    warm = {r["case"]: r.get("warm_s_median") for r in records}
    for r in records:
        if r["case"].startswith("correlation_jax_"):
            ref = warm.get(r["case"].replace("_jax_", "_scipy_").removesuffix("_2dev"))
            if ref and r.get("warm_s_median"):
                r["speedup_vs_scipy"] = ref / r["warm_s_median"]
                print(f"[bench_correlation] {r['case']}: {r['speedup_vs_scipy']:.2f}x scipy fftconvolve "
                      f"(load {r.get('loadavg_1_5_15')})", file=sys.stderr)
    return []


if __name__ == "__main__":
    raise SystemExit(bench.main(CASES, __file__, finish=finish))
