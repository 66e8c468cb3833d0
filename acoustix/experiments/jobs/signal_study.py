"""Job ``signal_study``: the thesis's chapter 5 signal comparison, and its Monte-Carlo extension.

Chapter 5 adds four copies of one 10 ms signal (100 chips of 100 us), delayed 0, 2, 3 and 15 ms,
sampled at 1 us, and correlates the sum with the signal: square pulse, MLS and Gold, each BFSK and
BPSK. Here every combination of ``signal_study.codes`` x ``signal_study.modulations`` is evaluated

* noise-free (the thesis's figures 5.1-5.4 and our table: detected delays vs true, peak-to-sidelobe
  ratio, false peaks above the threshold), in :func:`noise_free_table`, written to summary.json,
  printed, and drawn (``correlation_<code>_<modulation>.png``);
* with white noise at each ``signal_study.snr_db`` over ``trials`` Monte-Carlo trials: the items the
  runner batches, chunks and resumes are (combination, trial) pairs, each evaluated at every SNR in
  one compiled program (the matched filter is linear: one noise FFT per trial, see
  :func:`_monte_carlo_fn`). ``results.csv`` has one row per (code, modulation, SNR): the
  probability that every delay is found within ``tolerance_samples`` (``p_detect``), the probability
  that the N strongest peaks are exactly the N delays (``p_strongest``), and the mean number of false
  peaks; ``detection_vs_snr.png`` plots them.

Signal parameters (modulation details, sample rate, detector, threshold) come from ``[signal]``.
"""

from __future__ import annotations

import warnings
from functools import lru_cache
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from acoustix.experiments.jobs import Job, PointResult, per_config_cache, register
from acoustix.signals import channel, codes, correlation, modulation, receiver
from acoustix.signals.peaks import pick_peaks


def code_label(code) -> str:
    return code.label or code.kind


def chips_for(code) -> np.ndarray:
    """Chips of a :class:`~acoustix.experiments.config.CodeConfig` (warnings pass through)."""
    return codes.make_code(code.kind, taps=code.taps, taps2=code.taps2, seed=code.seed, seed2=code.seed2,
                           member=code.member, strict=code.strict, n_chips=code.n_chips)


def template_for(sig, chips, scheme: str) -> np.ndarray:
    """The transmitted (= template) signal for ``chips`` under the ``[signal]`` settings."""
    return modulation.modulate(chips, scheme, sig.sample_rate_hz, form=sig.waveform, symbol_s=sig.symbol_s,
                               freq_one_hz=sig.freq_one_hz, freq_zero_hz=sig.freq_zero_hz, clock_hz=sig.clock_hz)


def combinations(cfg) -> list[tuple[object, str]]:
    st = cfg.signal_study
    return [(c, m) for c in st.codes for m in st.modulations]


def _check(cfg) -> None:
    from acoustix.errors import ConfigError

    st = cfg.signal_study
    if len(st.amplitudes) != len(st.delays_s):
        raise ConfigError(f"expected one amplitude per delay ({len(st.delays_s)}), got {len(st.amplitudes)}",
                          key="signal_study.amplitudes")
    if not st.codes or not st.modulations:
        raise ConfigError("expected at least one code and one modulation", key="signal_study.codes")
    from acoustix.errors import AcoustixError

    for i, code in enumerate(st.codes):
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", codes.CodeWarning)
                chips_for(code)
        except AcoustixError as exc:
            raise ConfigError(str(exc), key=f"signal_study.codes[{i}]") from None


@per_config_cache(max_entries=4)
def _setup(cfg):
    return _build(cfg)


def _build(cfg):
    """Templates [n_combos, n_x] (zero-padded to one length), noise-free receptions [n_combos, n_out],
    reference powers [n_combos], true lags [n_paths] (samples)."""
    _check(cfg)
    sig, st = cfg.signal, cfg.signal_study
    fs = sig.sample_rate_hz
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", codes.CodeWarning)  # the thesis pair warns; reported in the summary
        temps = [template_for(sig, chips_for(c), m) for c, m in combinations(cfg)]
    n_x = max(len(t) for t in temps)
    templates = np.stack([np.pad(t, (0, n_x - len(t))) for t in temps])
    n_out = int(round(st.window_s * fs))
    delays = np.asarray(st.delays_s)
    amps = np.asarray(st.amplitudes)
    clean = np.stack([np.asarray(channel.synthesize(t, fs, delays, amps, n_out=n_out)) for t in temps])
    power = np.array([float(channel.reference_power(t, amps)) for t in temps])
    return templates, clean, power, delays * fs


def _min_sep(sig) -> int:
    return int(round(sig.min_separation_s * sig.sample_rate_hz))


@lru_cache(maxsize=8)
def _monte_carlo_fn(detector: str, threshold_db: float, min_sep: int, max_peaks: int, n_out: int, n_fft: int):
    """One compiled program for a chunk of (combination, trial) items, every SNR at once.

    Per item: white noise ``n`` [n_out] from the trial's key, its spectrum (one real FFT), times the
    combination's template spectrum, one inverse FFT: the noise's matched-filter output ``r_n``. The
    matched filter is linear, so the detector input at each SNR is ``r_clean + sigma_snr r_n``
    (``|.|``, or the analytic version's modulus for the envelope), and the peaks of all SNRs are
    picked in one vmapped pass.
    """
    n_half = n_fft // 2 + 1
    w = np.full(n_half, 2.0)
    w[0] = 1.0
    if n_fft % 2 == 0:
        w[-1] = 1.0

    def item(args, spectra, r_clean):
        key, combo, sigmas = args
        noise = jax.random.normal(key, (n_out,), r_clean.real.dtype)
        prod = jnp.fft.rfft(noise, n=n_fft) * spectra[combo]
        if detector == "envelope":
            r_n = jnp.fft.ifft(jnp.pad(prod * w, (0, n_fft - n_half)))[:n_out]
        else:
            r_n = jnp.fft.irfft(prod, n=n_fft)[:n_out]
        det = jnp.abs(r_clean[combo][None, :] + sigmas[:, None] * r_n[None, :])   # [n_snr, n_out]
        p = pick_peaks(det, threshold_db=threshold_db, max_peaks=max_peaks, min_separation=min_sep)
        return p.index, p.amplitude, p.valid

    @jax.jit
    def run(keys, combos, sigmas, spectra, r_clean):
        return jax.lax.map(lambda a: item(a, spectra, r_clean), (keys, combos, sigmas))

    return run


@per_config_cache(max_entries=4)
def _clean_outputs(cfg):
    """Template spectra [n_combos, n_fft // 2 + 1] (conjugate, energy-normalised) and the noise-free
    matched-filter outputs [n_combos, n_out] (complex analytic ones for the envelope)."""
    templates, clean, _, _ = _setup(cfg)
    detector = cfg.signal.detector
    n_out, n_x = clean.shape[-1], templates.shape[-1]
    n_fft = correlation.plan(n_out, n_x).n_fft
    t = jnp.asarray(templates)
    spectra = jnp.conj(jnp.fft.rfft(t, n=n_fft, axis=-1)) / jnp.sum(t * t, axis=-1, keepdims=True)
    fn = correlation.analytic_correlate if detector == "envelope" else correlation.correlate
    r_clean = jnp.stack([fn(jnp.asarray(clean[i]), t[i]) for i in range(len(clean))])
    return spectra, r_clean, n_fft


def score_peaks(index, amplitude, valid, true_lags, tol):
    """Per signal: (every true lag has a peak within tol, the N strongest peaks are the N lags within
    tol, number of peaks farther than tol from every true lag).

    Args: index/amplitude/valid [..., max_peaks]; true_lags [n_paths].
    """
    index = np.asarray(index)
    valid = np.asarray(valid)
    amp = np.where(valid, np.asarray(amplitude), -np.inf)
    d = np.abs(np.where(valid, index, np.inf)[..., :, None] - np.asarray(true_lags))  # [..., peaks, paths]
    near = d <= tol
    found_all = np.all(np.any(near, axis=-2), axis=-1)
    n_false = np.sum(valid & ~np.any(near, axis=-1), axis=-1)
    k = len(true_lags)
    top = np.argsort(-amp, axis=-1)[..., :k]
    top_idx = np.sort(np.take_along_axis(np.where(valid, index, np.inf), top, axis=-1), axis=-1)
    strongest = np.all(np.abs(top_idx - np.sort(true_lags)) <= tol, axis=-1)
    return found_all, strongest, n_false


def _n_items(cfg) -> int:
    """Items are (combination, trial) pairs; each carries every SNR of the sweep."""
    return len(combinations(cfg)) * cfg.signal_study.trials


def _decode(cfg, idx):
    n_tr = cfg.signal_study.trials
    return idx // n_tr, idx % n_tr


def _compute(cfg, idx: np.ndarray) -> dict[str, np.ndarray]:
    """Monte-Carlo trials ``idx`` (items, see :func:`_n_items`) at every SNR: arrays [chunk] and
    [chunk, n_snr].

    The noise of trial ``t`` comes from ``fold_in(PRNGKey(seed), t)`` and is the same for every SNR and
    every combination (common random numbers: the curves and the code comparison are paired; each
    (combination, SNR) cell still averages ``trials`` independent noise draws)."""
    sig, st = cfg.signal, cfg.signal_study
    templates, clean, power, true_lags = _setup(cfg)
    spectra, r_clean, n_fft = _clean_outputs(cfg)
    combo, trial = _decode(cfg, np.asarray(idx))
    snr = st.snr_db.to_numpy()
    sigma = np.sqrt(power[combo][:, None] / 10.0 ** (snr[None, :] / 10.0))          # [chunk, n_snr]
    base = jax.random.PRNGKey(st.seed)
    keys = jax.vmap(lambda i: jax.random.fold_in(base, i))(jnp.asarray(trial))       # chunking-independent
    fn = _monte_carlo_fn(sig.detector, float(sig.threshold_db), _min_sep(sig), sig.max_peaks, clean.shape[-1], n_fft)
    index, amp, valid = fn(keys, jnp.asarray(combo, jnp.int32), jnp.asarray(sigma), spectra, r_clean)
    found, strongest, n_false = score_peaks(index, amp, valid, true_lags, st.tolerance_samples)
    return {"combo": combo.astype(np.int32), "trial": trial.astype(np.int32),
            "snr_db": np.broadcast_to(snr, sigma.shape).copy(),
            "found_all": found, "strongest": strongest, "n_false": n_false.astype(np.int32)}


def _table(cfg, arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    st = cfg.signal_study
    combos = combinations(cfg)
    rows = {k: [] for k in ("code", "modulation", "snr_db", "trials", "p_detect", "p_strongest", "mean_false_peaks")}
    snr_all = np.asarray(arrays["snr_db"])
    for ci, (code, mod) in enumerate(combos):
        for snr in st.snr_db.values:
            sel = (np.asarray(arrays["combo"])[:, None] == ci) & np.isclose(snr_all, snr)   # [items, n_snr]
            n = int(sel.sum())
            rows["code"].append(code_label(code))
            rows["modulation"].append(mod)
            rows["snr_db"].append(float(snr))
            rows["trials"].append(n)
            rows["p_detect"].append(float(arrays["found_all"][sel].mean()) if n else float("nan"))
            rows["p_strongest"].append(float(arrays["strongest"][sel].mean()) if n else float("nan"))
            rows["mean_false_peaks"].append(float(arrays["n_false"][sel].mean()) if n else float("nan"))
    return {k: np.asarray(v) for k, v in rows.items()}


def noise_free_table(cfg) -> list[dict]:
    """The chapter 5 table: per combination, the detected delays (all peaks above the threshold),
    which true delays were found within ``tolerance_samples``, peak-to-sidelobe ratio and false peaks.

    PSLR (dB) = 20 log10(weakest detector output at a true delay / strongest output farther than
    ``signal.min_separation_s`` from every true delay).
    """
    sig, st = cfg.signal, cfg.signal_study
    templates, clean, _, true_lags = _setup(cfg)
    fs = sig.sample_rate_hz
    sep = _min_sep(sig)
    out = []
    for ci, (code, mod) in enumerate(combinations(cfg)):
        det = np.asarray(receiver.detector_output(jnp.asarray(clean[ci]), jnp.asarray(templates[ci]), sig.detector))
        p = receiver.detect(jnp.asarray(clean[ci]), jnp.asarray(templates[ci]), detector=sig.detector,
                            threshold_db=sig.threshold_db, min_separation=sep, max_peaks=sig.max_peaks)
        idx = np.asarray(p.index)[np.asarray(p.valid)]
        amp = np.asarray(p.amplitude)[np.asarray(p.valid)]
        found, strongest, n_false = score_peaks(p.index, p.amplitude, p.valid, true_lags, st.tolerance_samples)
        lags = np.arange(det.size)
        far = np.all(np.abs(lags[:, None] - true_lags) > sep, axis=1)
        at_true = det[np.clip(np.rint(true_lags).astype(int), 0, det.size - 1)]
        pslr = 20 * np.log10(at_true.min() / det[far].max()) if far.any() else float("inf")
        found_each = [bool(np.any(np.abs(idx - L) <= st.tolerance_samples)) for L in true_lags]
        errors = [float(idx[np.argmin(np.abs(idx - L))] - L) if idx.size else float("nan") for L in true_lags]
        out.append({
            "code": code_label(code), "modulation": mod,
            "true_delays_ms": [float(L / fs * 1e3) for L in true_lags],
            "detected_delays_ms": [float(i / fs * 1e3) for i in idx],
            "detected_amplitudes": [float(a) for a in amp],
            "found": found_each, "error_samples": errors,
            "all_found": bool(found), "strongest_are_true": bool(strongest),
            "pslr_db": float(pslr), "false_peaks": int(n_false),
            "threshold": float(p.threshold), "noise_floor": float(p.floor),
        })
    return out


def _warnings(cfg) -> list[str]:
    msgs = []
    for code in cfg.signal_study.codes:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", codes.CodeWarning)
            chips_for(code)
        msgs += [f"{code_label(code)}: {w.message}" for w in caught if issubclass(w.category, codes.CodeWarning)]
    return msgs


def _summarise(cfg, points: list[PointResult]) -> dict:
    out = []
    for p in points:
        table = _table(p.config, p.arrays)
        curves = {}
        for i in range(len(table["code"])):
            key = f"{table['code'][i]}+{table['modulation'][i]}"
            curves.setdefault(key, []).append({"snr_db": float(table["snr_db"][i]), "p_detect": float(table["p_detect"][i]),
                                               "p_strongest": float(table["p_strongest"][i]),
                                               "mean_false_peaks": float(table["mean_false_peaks"][i])})
        out.append({"parameters": p.values, "noise_free": noise_free_table(p.config), "detection_vs_snr": curves,
                    "warnings": _warnings(p.config)})
    sig = cfg.signal
    return {"detector": sig.detector, "waveform": sig.waveform, "sample_rate_hz": sig.sample_rate_hz,
            "threshold_db": sig.threshold_db, "tolerance_samples": cfg.signal_study.tolerance_samples,
            "trials": cfg.signal_study.trials, "points": out}


def _figures(cfg, points: list[PointResult], run_dir: Path) -> list[str]:
    from acoustix.plotting.signals import plot_correlation, plot_detection_vs_snr

    written = []
    for pi, p in enumerate(points[:4]):
        suffix = f"_p{pi:03d}" if len(points) > 1 else ""
        pcfg = p.config
        sig = pcfg.signal
        templates, clean, _, true_lags = _setup(pcfg)
        table = noise_free_table(pcfg)
        for ci, ((code, mod), row) in enumerate(zip(combinations(pcfg), table)):
            det = np.asarray(receiver.detector_output(jnp.asarray(clean[ci]), jnp.asarray(templates[ci]), sig.detector))
            corr = np.asarray(receiver.correlation.correlate(jnp.asarray(clean[ci]), jnp.asarray(templates[ci])))
            path = run_dir / f"correlation_{code_label(code)}_{mod}{suffix}.png"
            plot_correlation(corr, sig.sample_rate_hz, path, detector=det if sig.detector == "envelope" else None,
                             true_delays_s=true_lags / sig.sample_rate_hz,
                             detected_delays_s=np.array(row["detected_delays_ms"]) / 1e3, threshold=row["threshold"],
                             title=f"{code_label(code)}, {mod.upper()} (noise-free): {'all' if row['all_found'] else 'NOT all'} "
                                   f"delays found, {row['false_peaks']} false peaks, PSLR {row['pslr_db']:.1f} dB")
            written.append(str(path))
        tab = _table(pcfg, p.arrays)
        path = run_dir / f"detection_vs_snr{suffix}.png"
        plot_detection_vs_snr(tab, path, tolerance_samples=pcfg.signal_study.tolerance_samples,
                              trials=pcfg.signal_study.trials)
        written.append(str(path))
    return written


def format_table(rows: list[dict]) -> str:
    """The noise-free table as aligned text (also used in the README / notes)."""
    head = f"  {'code':<12} {'mod':<5} {'detected delays (ms)':<44} {'4 found':<8} {'strongest':<9} {'PSLR dB':>8} {'false':>6}"
    lines = [head]
    for r in rows:
        det = ", ".join(f"{d:g}" for d in r["detected_delays_ms"])
        if len(det) > 42:
            det = det[:39] + "..."
        lines.append(f"  {r['code']:<12} {r['modulation']:<5} {det:<44} {('yes' if r['all_found'] else 'no'):<8} "
                     f"{('yes' if r['strongest_are_true'] else 'no'):<9} {r['pslr_db']:>8.2f} {r['false_peaks']:>6d}")
    return "\n".join(lines)


def _report(summary: dict) -> str:
    lines = []
    for p in summary["points"]:
        params = ", ".join(f"{k}={v}" for k, v in p["parameters"].items())
        if params:
            lines.append(f"  {params}:")
        lines.append(f"  noise-free (true delays {', '.join(f'{d:g}' for d in p['noise_free'][0]['true_delays_ms'])} ms; "
                     f"detector {summary['detector']}, threshold {summary['threshold_db']:g} dB over the median floor):")
        lines.append(format_table(p["noise_free"]))
        lines.append(f"  detection probability (all delays within {summary['tolerance_samples']:g} sample), "
                     f"{summary['trials']} trials per SNR:")
        for key, curve in p["detection_vs_snr"].items():
            pts = " ".join(f"{c['snr_db']:+.0f}:{c['p_detect']:.2f}" for c in curve)
            lines.append(f"    {key:<18} {pts}")
        for w in p["warnings"]:
            lines.append(f"  warning: {w}")
    return "\n".join(lines)


JOB = register(Job("signal_study", "thesis ch. 5: codes x BFSK/BPSK, four delayed copies; table + Monte-Carlo detection vs SNR",
                   _n_items, _compute, _table, _summarise, _figures, _report))
