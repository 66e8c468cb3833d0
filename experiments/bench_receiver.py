"""Benchmark: the streaming receiver (``acoustix analyse``'s chain) on a long WAV recording.

A PCM16 recording at 101 562 Hz (the SR-1 hydrophone's rate) of ``DURATION_S`` seconds is generated
in blocks into a temporary folder (never held in memory; deleted after the case): white Gaussian
noise, plus in the ``pings`` case the default code (Gold, 100 chips of 100 us, BPSK at 25 kHz) once
per ``PING_PERIOD_S`` at a per-sample SNR of ``SNR_DB`` (signal power / noise power), at integer
sample delays with a random offset. Timed: ``analyse_recording`` (WAV read in blocks, overlap-save
matched filter, CFAR threshold at false-alarm probability 1e-3 over the recording, peaks, grouping),
no figures. Reported: repetitions found vs inserted, their first-arrival errors (samples), arrivals in
pure noise (target 0), time and peak memory (targets for 2 h: <= 60 s, <= 1 GB).

    .venv/bin/python experiments/bench_receiver.py [--out DIR] [--case NAME] [--list]
"""

from __future__ import annotations

import atexit
import os
import shutil
import struct
import tempfile
from pathlib import Path

import numpy as np

from acoustix.experiments import bench

FS_HZ = 101_562
DURATION_S = float(os.environ.get("ACOUSTIX_BENCH_RECEIVER_S", 7200.0))  # shorter for a quick check
PING_PERIOD_S = 1.0
SNR_DB = -10.0
NOISE_RMS = 0.1          # of full scale
_BLOCK = 1 << 22


def _template():
    from dataclasses import replace

    from acoustix.experiments.config import SignalConfig
    from acoustix.experiments.jobs.signal_study import chips_for, template_for

    sig = SignalConfig()
    return sig, template_for(replace(sig, sample_rate_hz=float(FS_HZ)), chips_for(sig.code), sig.modulation)


def _write(path: Path, n: int, template, ping_starts, amp: float, seed: int) -> None:
    """PCM16 mono WAV of ``n`` samples written block by block (header first, then the data)."""
    rng = np.random.default_rng(seed)
    n_x = len(template)
    with open(path, "wb") as f:
        data_bytes = 2 * n
        f.write(b"RIFF" + struct.pack("<I", 36 + data_bytes) + b"WAVE")
        f.write(b"fmt " + struct.pack("<IHHIIHH", 16, 1, 1, FS_HZ, 2 * FS_HZ, 2, 16))
        f.write(b"data" + struct.pack("<I", data_bytes))
        for s in range(0, n, _BLOCK):
            m = min(_BLOCK, n - s)
            y = rng.standard_normal(m) * NOISE_RMS
            lo = np.searchsorted(ping_starts, s - n_x)
            hi = np.searchsorted(ping_starts, s + m)
            for p in ping_starts[lo:hi]:
                a, b = max(p, s), min(p + n_x, s + m)
                if a < b:
                    y[a - s:b - s] += amp * template[a - p:b - p]
            f.write(np.clip(np.rint(y * 32768), -32768, 32767).astype("<i2").tobytes())


def _setup(pings: bool):
    def setup():
        sig, x = _template()
        n = int(DURATION_S * FS_HZ)
        rng = np.random.default_rng(1)
        if pings:
            period = int(PING_PERIOD_S * FS_HZ)
            starts = np.arange(period // 2, n - len(x), period) + rng.integers(0, period // 4, int((n - len(x) - period // 2 - 1) // period) + 1)
            starts = np.sort(starts[starts < n - len(x)])
        else:
            starts = np.zeros(0, np.int64)
        # per-sample SNR: amp^2 mean(x^2) / noise_rms^2
        amp = NOISE_RMS * np.sqrt(10 ** (SNR_DB / 10) / np.mean(x**2))
        folder = Path(tempfile.mkdtemp(prefix="acoustix-bench-receiver-"))
        atexit.register(shutil.rmtree, folder, ignore_errors=True)
        path = folder / "long.wav"
        _write(path, n, x, starts, amp, seed=2)
        return {"path": path, "sig": sig, "starts": starts, "folder": folder}

    return setup


def _run(state):
    import resource

    from acoustix.cli.analyse import analyse_recording

    r0 = resource.getrusage(resource.RUSAGE_SELF)
    summary = analyse_recording(state["path"], state["sig"])["summary"]
    r1 = resource.getrusage(resource.RUSAGE_SELF)
    # CPU seconds of this process (all threads): a figure the machine's load does not inflate
    summary["cpu_s"] = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    return summary


def _nearest(a, sorted_b):
    """|a - nearest element of sorted_b| per element of a."""
    j = np.clip(np.searchsorted(sorted_b, a), 1, len(sorted_b) - 1) if len(sorted_b) > 1 else np.zeros(len(a), int)
    d = np.abs(a - sorted_b[j])
    return np.minimum(d, np.abs(a - sorted_b[j - 1])) if len(sorted_b) > 1 else d


def _accuracy(state, summary):
    starts = state["starts"]
    firsts = np.array([r["time_s"] for r in summary["repetitions"]]) * FS_HZ
    strongest = np.array([max(r["arrivals"], key=lambda a: a["amplitude"])["delay_s"] for r in summary["repetitions"]]) * FS_HZ
    out = {"repetitions_inserted": int(len(starts)), "repetitions_found": int(len(firsts)),
           "arrivals": int(len(summary["arrivals"])), "false_alarm_probability": summary["false_alarm_probability"],
           "threshold_factor_re_floor": summary["threshold_factor_re_floor"],
           "blocks_over_candidate_limit": summary["blocks_over_candidate_limit"], "cpu_s_last_run": summary["cpu_s"]}
    if len(starts) and len(strongest):
        err = _nearest(strongest, starts)
        every = np.sort(np.array([a["delay_s"] for a in summary["arrivals"]]) * FS_HZ)
        # |r| peaks every half carrier cycle, so at low SNR noise can move a ping's peak to the next
        # half cycle: a ping counts as detected with an arrival within one carrier period
        cycle = FS_HZ / state["sig"].freq_one_hz
        out.update({"pings_detected_fraction": float(np.mean(_nearest(starts, np.sort(strongest)) <= 1.0)),
                    "pings_with_an_arrival_within_1_sample": float(np.mean(_nearest(starts, every) <= 1.0)),
                    "pings_with_an_arrival_within_one_carrier_period": float(np.mean(_nearest(starts, every) <= cycle)),
                    "max_abs_error_samples_of_strongest": float(err.max()),
                    "repetitions_not_at_a_ping": int(np.sum(err > 1.0))})
    shutil.rmtree(state["folder"], ignore_errors=True)
    return out


_P = {"duration_s": DURATION_S, "sample_rate_hz": FS_HZ, "encoding": "PCM16", "detector": "correlation",
      "code": "gold, 100 chips of 100 us, BPSK 25 kHz", "false_alarm_probability": 1e-3}
CASES = [
    bench.Case("receiver_stream_2h_pings", f"analyse a {DURATION_S / 3600:g} h recording: a ping per {PING_PERIOD_S:g} s "
               f"at {SNR_DB:g} dB per-sample SNR in white noise", _setup(True), _run, accuracy=_accuracy,
               params={**_P, "ping_period_s": PING_PERIOD_S, "snr_db": SNR_DB}, n_warm=1),
    bench.Case("receiver_stream_2h_noise", f"analyse a {DURATION_S / 3600:g} h recording of white noise only "
               "(target: no arrival)", _setup(False), _run, accuracy=_accuracy, params=_P, n_warm=1),
]

if __name__ == "__main__":
    raise SystemExit(bench.main(CASES, __file__))
