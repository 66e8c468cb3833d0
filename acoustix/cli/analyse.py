"""``acoustix analyse REC.wav --code ... --modulation ...``: a recording through the receiver chain
(thesis ch. 8): its spectrum (2048-point FFT, like fig. 8.1), the matched-filter correlation with the
code's template (like fig. 8.2) and the detected arrivals as JSON, grouped per code repetition.

The recording is processed block by block (read from the file in blocks, overlap-save correlation
across them), so its length costs time but no memory; progress goes to stderr on long files. The
detection threshold is set for a false-alarm probability over the whole recording (``--pfa``, else
the config's ``signal.pfa``, default 1e-3: noise alone gives no arrival 999 times in 1000) from the noise floor (CFAR, see
``acoustix.signals.stream``); ``--threshold-db`` sets a fixed threshold above the median floor instead.

The template is the transmitted signal built by the same model as the simulator (``--waveform``
ideal or hardware), at ``--sample-rate`` (default: the file's rate; a different rate resamples the
recording block by block, band-limited: ``acoustix.io.wav.resampling_reader``). Without synchronisation the emission time is unknown: delays
are times in the recording; arrivals closer than ``--group-gap-s`` (default: one code duration) to
the previous one belong to the same repetition, and ``relative_delay_s`` is measured from its first
arrival.
"""

from __future__ import annotations

import logging
import time
from pathlib import Path


def add_parser(sub) -> None:
    import argparse

    from acoustix.cli.sequence import add_register_options

    p = sub.add_parser("analyse", help="spectrum, correlation and detected arrivals of a WAV recording",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("recording", type=Path, help="WAV file (mono or multichannel; 8/16/24/32-bit PCM or float)")
    p.add_argument("--config", type=Path, help="take the [signal] section of this config as defaults")
    p.add_argument("--code", choices=("square", "mls", "gold", "kasami"), help="code family (default gold)")
    add_register_options(p, taps_default="the config's, else 5,2", taps2_default="the preferred partner of --taps, else the config's")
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
    p.add_argument("--pfa", type=float, metavar="P",
                   help="false-alarm probability over the whole recording for the CFAR threshold "
                        "(default: the config's signal.pfa, else 1e-3)")
    p.add_argument("--threshold-db", type=float, help="fixed peak threshold above the median floor instead of --pfa")
    p.add_argument("--group-gap-s", type=float, metavar="S",
                   help="arrivals closer than this to the previous one form one code repetition (default: the code's duration)")
    p.add_argument("--min-separation-s", type=float, help="minimum time between peaks (default one chip)")
    p.add_argument("--max-peaks", type=int, help="most arrivals reported per repetition, the strongest (default 16)")
    p.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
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
        "max_peaks": args.max_peaks, "pfa": args.pfa,
    }.items() if v is not None}
    return replace(sig, code=code, **over)


def analyse_recording(path: Path, sig, *, sample_rate_hz: float | None = None, channel="0", p_fa: float = 1e-3,
                      threshold_db: float | None = None, group_gap_s: float | None = None,
                      progress: bool = False, figures: bool = False, block_samples: int = 1 << 20) -> dict:
    """Stream a recording through the receiver (see the module docstring).

    Returns a dict: ``summary`` (JSON-able: file, settings, CFAR threshold, ``repetitions`` and the flat
    ``arrivals`` list) and, with ``figures``, ``excerpt`` (samples around the strongest repetition),
    ``excerpt_start`` (its first sample), ``fs``, ``template`` and ``spectrum`` (freq_hz, power_db).
    """
    import sys
    import time
    import warnings
    from dataclasses import replace

    import numpy as np

    from acoustix.errors import AcoustixError
    from acoustix.experiments.jobs.signal_study import chips_for, template_for
    from acoustix.io.wav import open_wav, resampling_reader
    from acoustix.signals import codes, stream

    if not 0.0 < p_fa < 1.0:
        raise AcoustixError(f"--pfa: expected a false-alarm probability in (0, 1), got {p_fa:g}")
    wav = open_wav(path)
    wav.read(0, 1, channel)  # a bad channel fails here, before any work
    fs = float(sample_rate_hz or wav.sample_rate_hz)
    if fs != wav.sample_rate_hz:
        # resampled block by block as the receiver reads (memory independent of the length)
        read_res, n = resampling_reader(lambda a, b: wav.read(a, b, channel), wav.n_frames, wav.sample_rate_hz, fs)

        def read(a, b):
            return read_res(a, b).astype(np.float32)
    else:
        n = wav.n_frames

        def read(a, b):
            return wav.read(a, b, channel, dtype=np.float32)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", codes.CodeWarning)
        chips = chips_for(sig.code)
    template = template_for(replace(sig, sample_rate_hz=fs), chips, sig.modulation)
    if n < template.size:
        raise AcoustixError(f"{path}: the recording ({n / fs * 1e3:.3g} ms) is shorter than the code "
                            f"({template.size / fs * 1e3:.3g} ms)")
    gap = int(round((group_gap_s if group_gap_s is not None else template.size / fs) * fs))
    settings = stream.StreamSettings(detector=sig.detector, p_fa=p_fa, threshold_db=threshold_db,
                                     min_separation=int(round(sig.min_separation_s * fs)), group_gap=gap,
                                     block_samples=block_samples)
    t0 = time.perf_counter()
    last = [t0]

    def report(done, total, n_found):
        now = time.perf_counter()
        if progress and total > 4 * block_samples and (now - last[0] >= 2.0 or done == total):
            last[0] = now
            print(f"acoustix analyse: {path.name}: {100 * done / total:5.1f} % ({done / fs:.0f} of {total / fs:.0f} s), "
                  f"{n_found} candidate(s), {now - t0:.0f} s", file=sys.stderr, flush=True)

    res = stream.detect_stream(read, n, template, settings, progress=report)
    if res.peak_abs == 0.0:
        raise AcoustixError(f"{path}: the recording is silent (all {n} samples are zero)")
    reps, flat = [], []
    for ri, rep in enumerate(res.repetitions):
        arr = sorted(rep.arrivals, key=lambda a: -a.amplitude)[:sig.max_peaks]
        arr = sorted(arr, key=lambda a: a.index)
        first, strongest = arr[0].index / fs, max(a.amplitude for a in arr)
        items = [{"repetition": ri, "delay_s": a.index / fs, "relative_delay_s": a.index / fs - first,
                  "amplitude": a.amplitude, "amplitude_db_re_strongest": float(20 * np.log10(a.amplitude / strongest))}
                 for a in arr]
        reps.append({"index": ri, "time_s": first, "strongest_amplitude": strongest, "arrivals": items})
        flat += items
    summary = {
        "recording": str(path), "file_sample_rate_hz": wav.sample_rate_hz, "analysis_sample_rate_hz": fs,
        "channels": wav.n_channels, "channel": channel, "bits": wav.bits, "encoding": wav.encoding,
        "duration_s": wav.duration_s, "code": sig.code.kind, "n_chips": int(len(chips)),
        "modulation": sig.modulation, "waveform": sig.waveform, "detector": sig.detector,
        "threshold_mode": "fixed_db" if threshold_db is not None else "cfar",
        "threshold_db": threshold_db, "false_alarm_probability": None if threshold_db is not None else p_fa,
        "threshold_factor_re_floor": res.factor, "independent_cells": res.n_cells if threshold_db is None else None,
        "noise_floor": float(np.median(res.floors)), "threshold": float(np.median(res.thresholds)),
        "blocks": len(res.floors), "blocks_over_candidate_limit": res.overflow_blocks,
        "group_gap_s": gap / fs,
        "warnings": [str(w.message) for w in caught],
        "repetitions": reps,
        "arrivals": flat,
    }
    out = {"summary": summary, "fs": fs, "template": template, "chips": chips}
    if figures:
        n_x = template.size
        if reps:
            best = max(reps, key=lambda r: r["strongest_amplitude"])
            a0 = int(best["arrivals"][0]["delay_s"] * fs)
            a1 = int(best["arrivals"][-1]["delay_s"] * fs)
            e0, e1 = max(0, a0 - n_x), min(n, a1 + 2 * n_x)
        else:
            e0, e1 = 0, min(n, max(4 * n_x, int(fs)))
        out["excerpt_start"] = e0
        out["excerpt"] = read(e0, e1 + n_x)
        out["spectrum"] = spectrum_excerpts(read, n, fs)
    return out


def spectrum_excerpts(read, n: int, fs: float, n_excerpts: int = 32, excerpt: int = 1 << 16):
    """:func:`spectrum_db` averaged over up to ``n_excerpts`` evenly spaced excerpts of ``excerpt``
    samples (the whole recording when it is shorter): a long recording's spectrum at bounded cost."""
    import numpy as np

    if n <= n_excerpts * excerpt:
        return spectrum_db(read(0, n), fs)
    starts = np.linspace(0, n - excerpt, n_excerpts).astype(int)
    acc = None
    for s0 in starts:
        f, p = spectrum_db(read(int(s0), int(s0) + excerpt), fs, normalise=False)
        acc = p if acc is None else acc + p
    return f, 10 * np.log10(np.maximum(acc / acc.max(), 1e-30))


def spectrum_db(x, fs: float, n_fft: int = 2048, normalise: bool = True):
    """Averaged 2048-point FFT (Welch: Hann window, 50 % overlap), in dB re its maximum (``normalise``;
    else the linear power spectral density).

    Returns: (freq_hz [n_fft // 2 + 1], power_db [n_fft // 2 + 1]).
    """
    import numpy as np
    from scipy.signal import welch

    nper = min(n_fft, len(x))
    f, pxx = welch(x, fs=fs, nperseg=nper, nfft=n_fft, window="hann")
    if not normalise:
        return f, pxx
    return f, 10 * np.log10(np.maximum(pxx / pxx.max(), 1e-30))


def _main(args) -> int:
    import numpy as np

    t0 = time.perf_counter()
    from acoustix.validation import check_analyse_args

    sig = check_analyse_args(args, _signal_settings(args))
    res = analyse_recording(args.recording, sig, sample_rate_hz=args.sample_rate, channel=args.channel, p_fa=sig.pfa,
                            threshold_db=args.threshold_db, group_gap_s=args.group_gap_s, progress=not args.quiet,
                            figures=not args.no_figures)
    out = args.out or args.recording.with_name(args.recording.stem + "-analysis")
    out.mkdir(parents=True, exist_ok=True)
    summary = res["summary"]
    files = ["arrivals.json"]
    if not args.no_figures:
        import jax.numpy as jnp

        from acoustix.plotting.signals import plot_correlation, plot_spectrum
        from acoustix.signals import receiver
        from acoustix.signals.correlation import correlate

        f, p = res["spectrum"]
        marks = [sig.freq_one_hz] + ([sig.freq_zero_hz] if sig.modulation == "bfsk" else [])
        plot_spectrum(f, p, out / "spectrum.png", marks_hz=marks,
                      title=f"{args.recording.name}: 2048-point FFT ({res['fs']:g} Hz)")
        x, t, e0 = res["excerpt"], jnp.asarray(res["template"]), res["excerpt_start"]
        n_show = max(1, x.size - t.size)
        corr = np.asarray(correlate(jnp.asarray(x), t))[:n_show]
        det = np.asarray(receiver.detector_output(jnp.asarray(x), t, sig.detector))[:n_show]
        delays = np.array([a["delay_s"] for a in summary["arrivals"]])
        delays = delays[(delays * res["fs"] >= e0) & (delays * res["fs"] < e0 + n_show)]
        n_rep = len(summary["repetitions"])
        plot_correlation(corr, res["fs"], out / "correlation.png",
                         detector=det if sig.detector == "envelope" else None,
                         detected_delays_s=delays, threshold=summary["threshold"], lag0=-e0,
                         title=f"{args.recording.name}: {sig.code.kind} {sig.modulation.upper()}, "
                               f"{len(summary['arrivals'])} arrival(s) in {n_rep} repetition(s)"
                               + (" (the strongest shown)" if n_rep > 1 else ""))
        files += ["spectrum.png", "correlation.png"]
    summary["elapsed_s"] = time.perf_counter() - t0
    from acoustix.experiments.io import dumps_strict

    (out / "arrivals.json").write_text(dumps_strict(summary, indent=2))
    for w in summary["warnings"]:
        logging.getLogger(__name__).warning("%s", w)
    mode = (f"CFAR, false-alarm probability {summary['false_alarm_probability']:g} over the recording"
            if summary["threshold_mode"] == "cfar" else f"{summary['threshold_db']:g} dB above the median floor")
    print(f"{args.recording}: {summary['duration_s']:.3f} s, {summary['channels']} channel(s) at "
          f"{summary['file_sample_rate_hz']:g} Hz; threshold {summary['threshold']:.4g} ({mode}); "
          f"{len(summary['arrivals'])} arrival(s) in {len(summary['repetitions'])} repetition(s):")
    for rep in summary["repetitions"][:50]:
        print(f"  repetition {rep['index']} at t = {rep['time_s']:.6f} s:")
        for a in rep["arrivals"]:
            print(f"    t = {a['delay_s'] * 1e3:12.4f} ms  (+{a['relative_delay_s'] * 1e3:8.4f} ms)  amplitude {a['amplitude']:.4g} "
                  f"({a['amplitude_db_re_strongest']:+.1f} dB)")
    if len(summary["repetitions"]) > 50:
        print(f"  ... {len(summary['repetitions']) - 50} more repetition(s) in arrivals.json")
    print(f"wrote {', '.join(str(out / f) for f in files)}")
    return 0
