"""``acoustix analyse REC.wav --code ... --modulation ...``: a recording through the receiver chain
(thesis ch. 8): its spectrum (2048-point FFT, like fig. 8.1), the matched-filter correlation with the
code's template (like fig. 8.2) and the detected arrivals as JSON.

The template is the transmitted signal built by the same model as the simulator (``--waveform``
ideal or hardware), at ``--sample-rate`` (default: the file's rate; a different rate resamples the
recording). Without synchronisation the emission time is unknown: delays are times in the
recording, and ``relative_delay_s`` is measured from the first arrival.
"""

from __future__ import annotations

import json
import time
from pathlib import Path


def add_parser(sub) -> None:
    import argparse

    p = sub.add_parser("analyse", help="spectrum, correlation and detected arrivals of a WAV recording",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("recording", type=Path, help="WAV file (mono or multichannel; 8/16/24/32-bit PCM or float)")
    p.add_argument("--config", type=Path, help="take the [signal] section of this config as defaults")
    p.add_argument("--code", choices=("square", "mls", "gold", "kasami"), help="code family (default gold)")
    p.add_argument("--taps", help="polynomial exponents, e.g. 5,2")
    p.add_argument("--taps2", help="Gold second polynomial, e.g. 5,4,3,2")
    p.add_argument("--seed", help="first register's seed, e.g. 01110")
    p.add_argument("--seed2", help="second register's seed")
    p.add_argument("--member", type=int, help="Kasami set member")
    p.add_argument("--allow-non-preferred", action="store_true", help="Gold: accept a non-preferred pair (thesis pair)")
    p.add_argument("--n-chips", type=int, help="chips transmitted (default 100)")
    p.add_argument("--modulation", choices=("bpsk", "bfsk"), help="default bpsk")
    p.add_argument("--waveform", choices=("ideal", "hardware"), help="template model (default ideal)")
    p.add_argument("--symbol-s", type=float, help="chip duration in s (default 100e-6)")
    p.add_argument("--freq-one-hz", type=float, help="carrier of a 1 (default 25000)")
    p.add_argument("--freq-zero-hz", type=float, help="BFSK carrier of a 0 (default 20000)")
    p.add_argument("--clock-hz", type=float, help="FPGA clock for --waveform hardware (default 3.3e6)")
    p.add_argument("--sample-rate", type=float, help="rate of the template and the analysis (default: the file's)")
    p.add_argument("--channel", default="0", help="channel index, or 'mean' (default 0)")
    p.add_argument("--detector", choices=("correlation", "envelope"), help="default correlation")
    p.add_argument("--threshold-db", type=float, help="peak threshold above the median floor (default 12)")
    p.add_argument("--min-separation-s", type=float, help="minimum time between peaks (default one chip)")
    p.add_argument("--max-peaks", type=int, help="most arrivals reported (default 16)")
    p.add_argument("--out", type=Path, help="output folder (default: <recording>-analysis/)")
    p.add_argument("--no-figures", action="store_true", help="write only arrivals.json")
    p.set_defaults(func=_main)


def _signal_settings(args):
    from dataclasses import replace

    from acoustix.experiments.config import SignalConfig, load_config

    sig = load_config(args.config).signal if args.config else SignalConfig()
    code = sig.code
    code_over = {k: v for k, v in {
        "kind": args.code, "seed": args.seed, "seed2": args.seed2, "member": args.member, "n_chips": args.n_chips,
    }.items() if v is not None}
    if args.taps:
        from acoustix.signals.codes import normalise_taps
        code_over["taps"] = normalise_taps(args.taps)
    if args.taps2:
        from acoustix.signals.codes import normalise_taps
        code_over["taps2"] = normalise_taps(args.taps2)
    elif "taps" in code_over and (args.code or code.kind) == "gold":
        from acoustix.signals.codes import PREFERRED_PAIRS
        pair = PREFERRED_PAIRS.get(code_over["taps"][0])
        if pair and pair[0] == code_over["taps"]:
            code_over["taps2"] = pair[1]
    if args.allow_non_preferred:
        code_over["strict"] = False
    code = replace(code, **code_over)
    over = {k: v for k, v in {
        "modulation": args.modulation, "waveform": args.waveform, "symbol_s": args.symbol_s,
        "freq_one_hz": args.freq_one_hz, "freq_zero_hz": args.freq_zero_hz, "clock_hz": args.clock_hz,
        "detector": args.detector, "threshold_db": args.threshold_db, "min_separation_s": args.min_separation_s,
        "max_peaks": args.max_peaks,
    }.items() if v is not None}
    return replace(sig, code=code, **over)


def analyse_recording(path: Path, sig, *, sample_rate_hz: float | None = None, channel="0") -> dict:
    """Read, (resample), correlate, pick peaks. Returns a dict with the arrays and the arrivals."""
    import warnings

    import jax.numpy as jnp
    import numpy as np

    from acoustix.errors import AcoustixError
    from acoustix.experiments.jobs.signal_study import chips_for, template_for
    from acoustix.io.wav import read_wav, resample, select_channel
    from acoustix.signals import codes, receiver
    from acoustix.signals.correlation import correlate

    wav = read_wav(path)
    x = select_channel(wav, channel)
    fs = float(sample_rate_hz or wav.sample_rate_hz)
    if fs != wav.sample_rate_hz:
        x = resample(x, wav.sample_rate_hz, fs)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", codes.CodeWarning)
        chips = chips_for(sig.code)
    from dataclasses import replace
    template = template_for(replace(sig, sample_rate_hz=fs), chips, sig.modulation)
    if x.size < template.size:
        raise AcoustixError(f"{path}: the recording ({x.size / fs * 1e3:.3g} ms) is shorter than the code "
                            f"({template.size / fs * 1e3:.3g} ms)")
    sep = int(round(sig.min_separation_s * fs))
    y = jnp.asarray(x / np.max(np.abs(x)))
    t = jnp.asarray(template)
    peaks = receiver.detect(y, t, detector=sig.detector, threshold_db=sig.threshold_db, min_separation=sep,
                            max_peaks=sig.max_peaks)
    valid = np.asarray(peaks.valid)
    idx = np.asarray(peaks.index)[valid]
    amp = np.asarray(peaks.amplitude)[valid]
    delays = idx / fs
    first = delays.min() if delays.size else 0.0
    arrivals = [{"delay_s": float(d), "relative_delay_s": float(d - first), "amplitude": float(a),
                 "amplitude_db_re_strongest": float(20 * np.log10(a / amp.max()))} for d, a in zip(delays, amp)]
    return {
        "x": x, "fs": fs, "template": template, "chips": chips,
        "corr": np.asarray(correlate(y, t)),
        "detector": np.asarray(receiver.detector_output(y, t, sig.detector)),
        "summary": {
            "recording": str(path), "file_sample_rate_hz": wav.sample_rate_hz, "analysis_sample_rate_hz": fs,
            "channels": wav.n_channels, "channel": channel, "bits": wav.bits, "encoding": wav.encoding,
            "duration_s": wav.duration_s, "code": sig.code.kind, "n_chips": int(len(chips)),
            "modulation": sig.modulation, "waveform": sig.waveform, "detector": sig.detector,
            "threshold_db": sig.threshold_db, "noise_floor": float(peaks.floor), "threshold": float(peaks.threshold),
            "warnings": [str(w.message) for w in caught],
            "arrivals": arrivals,
        },
    }


def spectrum_db(x, fs: float, n_fft: int = 2048):
    """Averaged 2048-point FFT (Welch: Hann window, 50 % overlap), in dB re its maximum.

    Returns: (freq_hz [n_fft // 2 + 1], power_db [n_fft // 2 + 1]).
    """
    import numpy as np
    from scipy.signal import welch

    nper = min(n_fft, len(x))
    f, pxx = welch(x, fs=fs, nperseg=nper, nfft=n_fft, window="hann")
    return f, 10 * np.log10(np.maximum(pxx / pxx.max(), 1e-30))


def _main(args) -> int:
    import numpy as np

    t0 = time.perf_counter()
    from acoustix.validation import check_analyse_args

    sig = check_analyse_args(args, _signal_settings(args))
    res = analyse_recording(args.recording, sig, sample_rate_hz=args.sample_rate, channel=args.channel)
    out = args.out or args.recording.with_name(args.recording.stem + "-analysis")
    out.mkdir(parents=True, exist_ok=True)
    summary = res["summary"]
    files = ["arrivals.json"]
    if not args.no_figures:
        from acoustix.plotting.signals import plot_correlation, plot_spectrum

        f, p = spectrum_db(res["x"], res["fs"])
        marks = [sig.freq_one_hz] + ([sig.freq_zero_hz] if sig.modulation == "bfsk" else [])
        plot_spectrum(f, p, out / "spectrum.png", marks_hz=marks,
                      title=f"{args.recording.name}: 2048-point FFT ({res['fs']:g} Hz)")
        delays = np.array([a["delay_s"] for a in summary["arrivals"]])
        plot_correlation(res["corr"], res["fs"], out / "correlation.png",
                         detector=res["detector"] if sig.detector == "envelope" else None,
                         detected_delays_s=delays, threshold=summary["threshold"],
                         title=f"{args.recording.name}: {sig.code.kind} {sig.modulation.upper()}, "
                               f"{len(delays)} arrival(s) above the threshold")
        files += ["spectrum.png", "correlation.png"]
    summary["elapsed_s"] = time.perf_counter() - t0
    from acoustix.experiments.io import dumps_strict

    (out / "arrivals.json").write_text(dumps_strict(summary, indent=2))
    for w in summary["warnings"]:
        print(f"acoustix: warning: {w}")
    print(f"{args.recording}: {summary['duration_s'] * 1e3:.1f} ms, {summary['channels']} channel(s) at "
          f"{summary['file_sample_rate_hz']:g} Hz; {len(summary['arrivals'])} arrival(s):")
    for a in summary["arrivals"]:
        print(f"  t = {a['delay_s'] * 1e3:9.4f} ms  (+{a['relative_delay_s'] * 1e3:8.4f} ms)  amplitude {a['amplitude']:.3f} "
              f"({a['amplitude_db_re_strongest']:+.1f} dB)")
    print(f"wrote {', '.join(str(out / f) for f in files)}")
    return 0
