"""Experiment configuration: TOML files loaded into frozen, typed, validated dataclasses.

The defaults in this module *are* the embedded default configuration: the thesis scenario (chapter
7.3) of 100 m of isovelocity water at 1500 m/s, a transmitter at range 0 and depth 65 m, and a
receiver box from (50 m, 10 m) to (200 m, 90 m) in 2 m steps (3116 receivers).

A config file holds any subset of the keys below (see the README's config reference, generated from
the same metadata by :func:`config_reference_markdown`); missing keys take their defaults. The
``[sweep]`` table is special: each key names a parameter (a dotted path such as ``source.depth_m``,
or a leaf name such as ``ray_amount`` when it is unique) and each value is a list; the run covers the
Cartesian product, in the order the keys are written.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from acoustix.errors import ConfigError
from acoustix.experiments import schema
from acoustix.experiments.schema import Axis, setting


def _job_names():
    from acoustix.experiments.jobs import job_names

    return job_names()


@dataclass(frozen=True)
class SurfaceConfig:
    kind: Literal["vacuum", "rigid"] = setting("vacuum", doc="Surface boundary: pressure-release (reflection -1) or rigid (+1)")
    wind_speed_m_s: float = setting(0.0, unit="m/s", ge=0, doc="Wind speed for the Beckmann-Spizzichino roughness loss (ray tracer; 0 = smooth)")


@dataclass(frozen=True)
class SoundSpeedConfig:
    kind: Literal["isovelocity", "table", "munk", "mackenzie", "medwin", "unesco"] = setting(
        "isovelocity", doc="Sound-speed profile for the ray tracer: environment.sound_speed_m_s, a table, analytic Munk, or a formula of T/S/depth")
    depths_m: tuple[float, ...] = setting((), unit="m", doc="Profile depths (table and formula kinds)")
    speeds_m_s: tuple[float, ...] = setting((), unit="m/s", doc="Sound speeds at depths_m (kind 'table')")
    temperatures_c: tuple[float, ...] = setting((), unit="degC", doc="Temperatures at depths_m (formula kinds)")
    salinities_ppt: tuple[float, ...] = setting((), unit="ppt", doc="Salinities at depths_m (formula kinds; one value = constant)")
    interpolation: Literal["c-linear", "pchip", "spline"] = setting("c-linear", doc="Interpolation between depths (Bellhop C, P, S)")


@dataclass(frozen=True)
class BathymetryConfig:
    ranges_m: tuple[float, ...] = setting((), unit="m", doc="Bathymetry ranges (empty: flat bottom at water_depth_m)")
    depths_m: tuple[float, ...] = setting((), unit="m", doc="Bottom depths at ranges_m (piecewise linear)")


@dataclass(frozen=True)
class BottomConfig:
    kind: Literal["fluid", "rigid", "vacuum"] = setting("fluid", doc="Bottom boundary: fluid half-space, rigid or pressure-release")
    sound_speed_m_s: float = setting(1600.0, unit="m/s", gt=0, doc="Compressional sound speed of the fluid half-space")
    density_g_cm3: float = setting(1.8, unit="g/cm^3", gt=0, doc="Density of the fluid half-space")
    attenuation_db_per_wavelength: float = setting(0.2, unit="dB/wavelength", ge=0, doc="Compressional attenuation of the half-space")


@dataclass(frozen=True)
class EnvironmentConfig:
    water_depth_m: float = setting(100.0, unit="m", gt=0, doc="Depth of the flat bottom")
    sound_speed_m_s: float = setting(1500.0, unit="m/s", gt=0, doc="Sound speed of isovelocity water")
    frequency_hz: float = setting(25000.0, unit="Hz", gt=0, doc="Acoustic frequency (bottom loss, absorption)")
    surface: SurfaceConfig = setting(default_factory=SurfaceConfig, doc="Surface boundary")
    bottom: BottomConfig = setting(default_factory=BottomConfig, doc="Bottom boundary")
    ssp: SoundSpeedConfig = setting(default_factory=SoundSpeedConfig, doc="Sound-speed profile")
    bathymetry: BathymetryConfig = setting(default_factory=BathymetryConfig, doc="Bathymetry")
    absorption: Literal["none", "thorp", "francois-garrison"] = setting("none", doc="Volume absorption (ray tracer)")


@dataclass(frozen=True)
class SourceConfig:
    range_m: float = setting(0.0, unit="m", ge=0, doc="Transmitter range (receiver ranges are measured from range 0)")
    depth_m: float = setting(65.0, unit="m", gt=0, doc="Transmitter depth, below the surface and above the bottom")


def _grid_axis(start_m: float, stop_m: float, doc: str):
    """A receiver-grid axis setting defaulting to ``start_m..stop_m`` in 2 m steps."""
    return setting(default_factory=lambda: schema._parse_axis({"start": start_m, "stop": stop_m, "step": 2.0}, "", None),
                   unit="m", ge=0, doc=doc, sweepable=False)


@dataclass(frozen=True)
class ReceiversConfig:
    ranges_m: Axis | None = _grid_axis(50.0, 200.0, "Receiver grid ranges: a list, or {start, stop, step} (stop included) or {start, stop, num}")
    depths_m: Axis | None = _grid_axis(10.0, 90.0, "Receiver grid depths (same forms as ranges_m); the grid is depth-major like Bellhop's")
    positions_m: tuple[tuple[float, float], ...] | None = setting(
        None,
        unit="m",
        doc="Explicit receivers as [[range, depth], ...]; replaces the ranges_m x depths_m grid",
        sweepable=False,
    )

    @classmethod
    def _preprocess(cls, data: dict, file: str | None, prefix: str) -> dict:
        if "positions_m" in data:
            both = [k for k in ("ranges_m", "depths_m") if k in data]
            if both:
                raise ConfigError(
                    f"give either positions_m or the ranges_m/depths_m grid, not both (found {', '.join(both)})",
                    file=file,
                    key=f"{prefix}.positions_m",
                )
            return dict(data, ranges_m=None, depths_m=None)
        return data

    def positions(self) -> tuple[np.ndarray, np.ndarray]:
        """Receiver (range_m [n], depth_m [n]); grids are depth-major (all ranges of one depth first)."""
        if self.positions_m is not None:
            pos = np.asarray(self.positions_m, dtype=float).reshape(-1, 2)
            return pos[:, 0].copy(), pos[:, 1].copy()
        depth, rng = np.meshgrid(self.depths_m.to_numpy(), self.ranges_m.to_numpy(), indexing="ij")
        return rng.ravel(), depth.ravel()

    def count(self) -> int:
        if self.positions_m is not None:
            return len(self.positions_m)
        return len(self.ranges_m) * len(self.depths_m)


@dataclass(frozen=True)
class RaysConfig:
    ray_amount: int = setting(2001, ge=2, doc="Rays in the fan (thesis: ray_amount)")
    angle_min_deg: float = setting(-89.0, unit="deg", ge=-90, le=90, doc="First launch angle (from horizontal, positive down)")
    angle_max_deg: float = setting(89.0, unit="deg", ge=-90, le=90, doc="Last launch angle (from horizontal, positive down)")
    ds_m: float = setting(10.0, unit="m", gt=0, doc="Arc-length step (thesis: ds)")
    max_steps: int = setting(0, ge=0, doc="Step budget per ray (0: enough to reach the farthest receiver)")
    max_arrivals: int = setting(48, ge=1, le=1024, doc="Eigenray slots per receiver")
    min_boundary_amplitude: float = setting(0.005, ge=0, lt=1, doc="Stop a ray when its product of |R| falls below this (Bellhop: 0.005)")
    order: Literal[2, 4] = setting(4, doc="Runge-Kutta order: 2 (midpoint) or 4 (classic)")


@dataclass(frozen=True)
class ArrivalsConfig:
    method: Literal["auto", "image", "rays"] = setting(
        "auto", doc="Eigenray model: 'auto' (image where it is exact, i.e. isovelocity water and a flat bottom; rays otherwise), "
        "'image' (exact image method, isovelocity flat waveguide only) or 'rays' (ray tracer, [rays] settings)")
    max_bounces: int = setting(2, ge=0, le=60, doc="Keep eigenrays with at most this many surface + bottom reflections")


@dataclass(frozen=True)
class TLConfig:
    coherence: Literal["coherent", "incoherent", "semicoherent"] = setting(
        "coherent", doc="Field of job tl: 'coherent' (Bellhop run type C), 'incoherent' (I) or 'semicoherent' (S, Lloyd-mirror source pattern)")
    beam: Literal["hat", "gaussian"] = setting("hat", doc="Beams of job tl: 'hat' (geometric hat beams, Bellhop 'G') or 'gaussian' (Bellhop 'B')")


@dataclass(frozen=True)
class CodeConfig:
    """A spreading code (acoustix.signals.codes); taps are polynomial exponents, x^5+x^2+1 -> [5, 2]."""

    kind: Literal["square", "mls", "gold", "kasami"] = setting("gold", doc="Code family: square pulse, MLS, Gold or Kasami (small set)")
    label: str = setting("", doc="Name in tables and figures (default: the kind)")
    taps: tuple[int, ...] = setting(default_factory=lambda: (5, 2), doc="Feedback polynomial exponents (MLS, Gold first register, Kasami)")
    taps2: tuple[int, ...] = setting(default_factory=lambda: (5, 4, 3, 2), doc="Gold second register's polynomial")
    seed: str = setting("", doc="First register's seed, s[0] first = the first chips (empty: 0...01)")
    seed2: str = setting("", doc="Gold second register's seed (empty: 0...01)")
    member: int = setting(0, ge=0, doc="Kasami: which sequence of the small set")
    strict: bool = setting(True, doc="Gold: require a preferred pair (false accepts e.g. the thesis's non-primitive pair, with a warning)")
    n_chips: int = setting(100, ge=1, doc="Chips transmitted (100 chips of 100 us = the thesis's 10 ms); codes repeat periodically")


@dataclass(frozen=True)
class SignalConfig:
    """Transmitted signal and receiver processing (thesis ch. 4-5)."""

    code: CodeConfig = setting(default_factory=CodeConfig, doc="Spreading code")
    modulation: Literal["bpsk", "bfsk"] = setting("bpsk", doc="BPSK (25 kHz, 180 degree flips) or BFSK (1 -> 25 kHz, 0 -> 20 kHz)")
    waveform: Literal["ideal", "hardware"] = setting("ideal", doc="Ideal sinusoids or the FPGA's hardware-exact square carriers")
    symbol_s: float = setting(100e-6, unit="s", gt=0, doc="Chip (symbol) duration")
    freq_one_hz: float = setting(25000.0, unit="Hz", gt=0, doc="Carrier for a 1 (and the BPSK carrier)")
    freq_zero_hz: float = setting(20000.0, unit="Hz", gt=0, doc="BFSK carrier for a 0")
    clock_hz: float = setting(3300000.0, unit="Hz", gt=0, doc="FPGA clock for the hardware waveform (board 3.3 MHz; thesis measured 3 MHz)")
    sample_rate_hz: float = setting(1000000.0, unit="Hz", gt=0, doc="Sample rate of the template and of the simulated recording")
    snr_db: float | None = setting(None, unit="dB", doc="Per-sample SNR of the strongest arrival for jobs that simulate one reception (signal_study sweeps signal_study.snr_db instead); none = no noise")
    detector: Literal["correlation", "envelope"] = setting("correlation", doc="Peaks of |correlation| (carrier-resolved, as the thesis) or of its envelope")
    threshold_db: float = setting(12.0, unit="dB", doc="Peak threshold above the median noise floor of the detector output")
    pfa: float = setting(1e-3, gt=0, lt=1, doc="Recordings (acoustix analyse, localise --wav): probability that noise alone gives an arrival anywhere in the recording, which sets the CFAR threshold (--pfa overrides it)")
    min_separation_s: float = setting(100e-6, unit="s", ge=0, doc="Minimum time between two reported peaks")
    max_peaks: int = setting(16, ge=1, le=1024, doc="Most peaks reported per signal")


def _default_study_codes():
    return (
        CodeConfig(kind="square", label="square"),
        CodeConfig(kind="mls", label="mls-thesis", taps=(4, 1), seed="1011"),
        CodeConfig(kind="gold", label="gold-thesis", taps=(5, 2), taps2=(5, 4, 1), seed="01110", seed2="10110", strict=False),
        CodeConfig(kind="gold", label="gold5", taps=(5, 2), taps2=(5, 4, 3, 2)),
        CodeConfig(kind="gold", label="gold7", taps=(7, 1), taps2=(7, 5, 3, 1)),
    )


@dataclass(frozen=True)
class SignalStudyConfig:
    """The thesis's ch. 5 signal study and its Monte-Carlo extension (job ``signal_study``)."""

    codes: tuple[CodeConfig, ...] = setting(default_factory=_default_study_codes, doc="Codes compared (each with each modulation)", sweepable=False)
    modulations: tuple[Literal["bpsk", "bfsk"], ...] = setting(default_factory=lambda: ("bfsk", "bpsk"), doc="Modulations compared", sweepable=False)
    delays_s: tuple[float, ...] = setting(default_factory=lambda: (0.0, 0.002, 0.003, 0.015), unit="s", ge=0, doc="Delays of the copies (thesis: 0, 2, 3, 15 ms)", sweepable=False)
    amplitudes: tuple[float, ...] = setting(default_factory=lambda: (1.0, 1.0, 1.0, 1.0), doc="Amplitude of each copy", sweepable=False)
    window_s: float = setting(0.025, unit="s", gt=0, doc="Length of the simulated recording")
    snr_db: Axis = setting(default_factory=lambda: schema._parse_axis({"start": -20.0, "stop": 10.0, "step": 2.0}, "", None), unit="dB", doc="Monte-Carlo SNRs (per sample, strongest copy)", sweepable=False)
    trials: int = setting(100, ge=1, doc="Monte-Carlo trials per code, modulation and SNR")
    tolerance_samples: float = setting(1.0, gt=0, doc="A delay counts as found when a peak lies within this many samples")
    seed: int = setting(0, ge=0, doc="Random seed of the noise")


@dataclass(frozen=True)
class LocaliseConfig:
    """Localisation experiments (jobs ``localise``): observed delays, the two localisers, perturbations."""

    method: Literal["gradient", "exhaustive", "both"] = setting("both", doc="Which localiser(s) to run")
    unsynchronised: bool = setting(False, doc="Unknown emission time: the delays carry a random common offset (both localisers estimate it)")
    scenario: Literal["exact", "noise_1us", "noise_10us", "noise_100us", "drop_path", "spurious_peak"] = setting(
        "exact", doc="Observed delays: exact, with Gaussian noise of 1/10/100 us, with one random path dropped, or with one random spurious peak added")
    seed: int = setting(0, ge=0, doc="Random seed of noise, dropped paths, spurious peaks and emission offsets (per receiver)")
    sigma_s: float = setting(1e-6, unit="s", gt=0, doc="Delay noise std the gradient localiser assumes (noise_* scenarios use their own)")
    gate_sigmas: float = setting(5.0, gt=0, doc="Gradient: an observed delay within gate_sigmas * sigma of its path is an inlier")
    max_outliers: int = setting(1, ge=0, doc="Gradient: most observed delays a solution may leave unexplained")
    search_ranges_m: tuple[float, float] = setting((1.0, 300.0), unit="m", doc="Gradient: range interval searched")
    search_depths_m: tuple[float, float] | None = setting(None, unit="m", doc="Gradient: depth interval searched (default: the whole water column)")
    grid_step_m: float = setting(5.0, unit="m", gt=0, doc="Gradient: spacing of the coarse start grid")
    n_starts: int = setting(4, ge=1, le=64, doc="Gradient: separated coarse starts refined by Levenberg-Marquardt (then as many polish restarts around the best)")
    n_iterations: int = setting(20, ge=1, le=1000, doc="Gradient: Levenberg-Marquardt iterations per start")
    delay_model: Literal["image", "eigenrays"] = setting("image", doc="Gradient: delay model, 'image' (exact, fast; isovelocity flat waveguide) or 'eigenrays' (ray tracer at rays.ds_m: bracket-interpolated eigenrays, slowness-vector gradients; slower)")
    model_max_bounces: int | None = setting(None, ge=0, le=60, doc="Gradient: paths in the delay model (default: arrivals.max_bounces)")
    exhaustive_ray_amount: int = setting(200, ge=2, doc="Exhaustive: rays traced over the angle span (the thesis's ray_amount)")
    exhaustive_ds_m: float = setting(1.0, unit="m", gt=0, doc="Exhaustive: arc-length step of the fan (the thesis's ds)")
    intersection_threshold_m: float = setting(3.0, unit="m", gt=0, doc="Exhaustive: thesis x_t, how close the rays of E' must be")
    delay_threshold_s: float | None = setting(None, unit="s", gt=0, doc="Exhaustive: thesis d_t (default: half the step's travel time, ds / (2 c))")
    angle_span_deg: tuple[float, float] = setting((-89.0, 89.0), unit="deg", ge=-90, le=90, doc="Exhaustive: launch angles, from horizontal, positive down")
    pad_rays_to: int = setting(200, ge=1, doc="Exhaustive: fans are padded to this many rays so an exhaustive_ray_amount sweep compiles once")
    batch_size: int = setting(32, ge=1, doc="Fixes vmapped together inside a chunk (memory vs speed)", sweepable=False)


# A 30 min lawnmower survey at 1.5 m/s: start at the surface, dive, a surfacing half way (GPS time).
_DEFAULT_WAYPOINTS_M = ((40.0, -140.0, 0.0), (60.0, -140.0, 30.0), (240.0, -140.0, 30.0), (240.0, -116.0, 30.0), (60.0, -116.0, 30.0),
    (60.0, -92.0, 30.0), (240.0, -92.0, 30.0), (240.0, -68.0, 30.0), (60.0, -68.0, 30.0), (60.0, -44.0, 30.0), (240.0, -44.0, 30.0),
    (240.0, -32.0, 0.0), (240.0, -20.0, 45.0), (60.0, -20.0, 45.0), (60.0, 4.0, 45.0), (240.0, 4.0, 45.0), (240.0, 28.0, 45.0),
    (60.0, 28.0, 45.0), (60.0, 52.0, 45.0), (240.0, 52.0, 45.0), (240.0, 76.0, 45.0), (60.0, 76.0, 45.0), (60.0, 100.0, 45.0),
    (240.0, 100.0, 45.0), (240.0, 124.0, 45.0), (60.0, 124.0, 45.0), (60.0, 148.0, 45.0), (240.0, 148.0, 45.0), (240.0, 172.0, 45.0))


@dataclass(frozen=True)
class NavigationConfig:
    """Navigation: one beacon's multipath fused with dead reckoning (job ``navigate``)."""

    waypoints_m: tuple[tuple[float, ...], ...] = setting(_DEFAULT_WAYPOINTS_M, unit="m", doc="Mission waypoints [[x, y, depth], ...] (beacon at horizontal 0, 0 and source.depth_m; depth 0 = surfacing)", sweepable=False)
    speed_m_s: float = setting(1.5, unit="m/s", gt=0, doc="Vehicle speed along the path")
    duration_s: float | None = setting(None, unit="s", gt=0, doc="Mission length (default: the whole path at speed_m_s)")
    ping_interval_s: float = setting(2.0, unit="s", gt=0, doc="Time between beacon pings")
    delay_sigma_s: float = setting(10e-6, unit="s", ge=0, doc="Gaussian noise of each measured delay (the filter assumes max(this, 1 us); with measurement = \"waveform\" only the filter's assumption)")
    synchronised: bool = setting(True, doc="Receiver and beacon clocks agree; false: an unknown offset drifting clock_drift_ppm, re-synchronised at the surface")
    clock_drift_ppm: float = setting(1.0, unit="ppm", ge=0, doc="Receiver clock drift (unsynchronised; random sign per run)")
    clock_offset_sigma_s: float = setting(1e-3, unit="s", ge=0, doc="Initial receiver clock offset, 1 sigma (unsynchronised)")
    dvl_noise_m_s: float = setting(0.02, unit="m/s", ge=0, doc="White noise of each DVL velocity sample, per axis")
    dvl_rate_hz: float = setting(5.0, unit="Hz", gt=0, doc="DVL sample rate")
    dvl_random_walk_m_s_per_sqrt_s: float = setting(3e-4, unit="m/s/sqrt(s)", ge=0, doc="DVL velocity-bias random walk")
    heading_bias_deg: float = setting(0.1, unit="deg", ge=0, doc="Heading bias, 1 sigma (drawn per run; not separable from the start bearing with one beacon)")
    scale_factor_error: float = setting(0.01, ge=0, doc="DVL scale-factor error, 1 sigma (drawn per run; 0.01 = 1 %)")
    initial_position_sigma_m: float = setting(5.0, unit="m", ge=0, doc="The start is wrong by N(0, sigma^2) per axis (dead reckoning and the filter's prior)")
    ping_loss: float = setting(0.0, ge=0, lt=1, doc="Probability that a ping is lost")
    spurious_peaks: int = setting(0, ge=0, le=16, doc="Spurious peaks added to every received ping")
    monte_carlo: int = setting(50, ge=1, doc="Monte-Carlo runs")
    seed: int = setting(0, ge=0, doc="Random seed of the Monte-Carlo runs")
    delay_model: Literal["auto", "image", "eigenrays"] = setting("auto", doc="Delay model of truth and filter: image method, ray tracer, or auto (image when it applies)")
    gate_sigmas: float = setting(4.0, gt=0, doc="Filter: an observed delay within this many innovation sigmas of its path is used")
    fix_runs: int = setting(1, ge=0, doc="Monte-Carlo runs whose every ping is also fixed independently (gradient localiser) for comparison")
    ray_reuse: bool = setting(True, doc="Ray tracer: each ping's eigenrays carried from the last ping's (paraxial launch-angle prediction, early-exit Newton shooting), truth and filter each their own (thesis 7.4)")
    ray_refresh_pings: int = setting(15, ge=1, doc="Ray reuse: a fresh eigenray search every this many pings (and whenever a path is lost)")
    measurement: Literal["delays", "waveform"] = setting("delays", doc="Each ping measured as noisy delays (delay_sigma_s), or through the waveform chain: the [signal] code through the channel with each path's Doppler at the vehicle's speed, matched filter, peaks ([signal] detector settings)")
    waveform_sample_rate_hz: float = setting(101562.0, unit="Hz", gt=0, doc="Waveform measurements: the recording's sample rate (default the thesis's SR-1 hydrophone)")
    waveform_snr_db: float = setting(20.0, unit="dB", doc="Waveform measurements: per-sample SNR of each ping's strongest arrival")
    waveform_doppler_compensation: bool = setting(True, doc="Waveform measurements: the receiver time-scales its template by its own Doppler estimate (DVL velocity toward the beacon)")
    waveform_relative_threshold_db: float = setting(15.0, unit="dB", ge=0, doc="Waveform measurements: peaks more than this below the ping's strongest are dropped (code sidelobes)")


@dataclass(frozen=True)
class SelfCalibrationConfig:
    """Self-calibrating localisation (job ``self_calibration``): delays synthesised in the true ocean,
    fixes with the nominal one (``[environment]``), jointly estimated from one ping and from tracks."""

    estimate: tuple[Literal["sound_speed", "water_depth", "source_depth"], ...] = setting(
        default_factory=lambda: ("sound_speed", "water_depth"), doc="Environment parameters estimated with the positions", sweepable=False)
    true_sound_speed_m_s: float = setting(1510.0, unit="m/s", gt=0, doc="True isovelocity sound speed (the delays' ocean)")
    true_water_depth_m: float = setting(101.0, unit="m", gt=0, doc="True water depth")
    true_source_depth_m: float | None = setting(None, unit="m", gt=0, doc="True transmitter depth (default: source.depth_m)")
    noise_s: float = setting(1e-5, unit="s", gt=0, doc="Gaussian delay noise std (the joint localiser assumes it)")
    nominal_sigma_s: float = setting(1e-4, unit="s", gt=0, doc="Delay std the nominal-model localiser assumes (noise plus model error), so its biased fixes still pass the gate")
    prior_std_sound_speed_m_s: float | None = setting(25.0, unit="m/s", gt=0, doc="Prior std of the sound speed around the nominal (none: no prior)")
    prior_std_water_depth_m: float | None = setting(5.0, unit="m", gt=0, doc="Prior std of the water depth around the nominal (none: no prior)")
    prior_std_source_depth_m: float | None = setting(1.0, unit="m", gt=0, doc="Prior std of the source depth around the nominal (none: no prior)")
    n_pings: tuple[int, ...] = setting(default_factory=lambda: (1, 2, 4, 8, 16), ge=1, doc="Track lengths (pings sharing the environment) compared", sweepable=False)
    track_step_m: float = setting(3.0, unit="m", gt=0, doc="Range step between consecutive pings of a track (the vehicle runs along range at its depth)")
    track_stride: int = setting(16, ge=1, doc="Every track_stride-th receiver starts a track (tracks cost n_pings fixes each)")
    seed: int = setting(0, ge=0, doc="Random seed of the noise (per receiver and per track)")
    profile_terms: tuple[Literal["ssp_offset", "ssp_gradient", "ssp_curvature"], ...] = setting(
        default_factory=lambda: ("ssp_offset", "ssp_gradient"), sweepable=False,
        doc="Refracting variant (job self_calibration_refracting): sound-speed-profile terms estimated through the ray tracer "
            "(offset m/s, linear gradient 1/s about the table's mid-depth, zero-mean curvature m/s); water_depth too when in estimate")
    true_profile_coefficients: tuple[float, ...] = setting(
        default_factory=lambda: (4.0, 0.05), doc="Refracting variant: true coefficient of each profile term (the delays' ocean is the nominal "
                                                 "profile plus these)")
    fit_receivers: int = setting(4, ge=1, doc="Refracting variant: consecutive receivers (pings) that share one joint fit of the ocean")


@dataclass(frozen=True)
class RunConfig:
    chunk_size: int = setting(512, ge=1, doc="Items (receivers) per chunk: the unit of batching, saving and resuming", sweepable=False)
    precision: Literal["float32", "float64"] = setting("float64", doc="JAX floating-point precision", sweepable=False)
    max_memory_gb: float = setting(8.0, unit="GB", gt=0, doc="Refuse a run whose estimated chunk or results memory exceeds this (--max-memory)", sweepable=False)
    max_hours: float = setting(2.0, unit="h", gt=0, doc="Refuse a run whose estimated compute time exceeds this (--max-hours); over 10 min it warns", sweepable=False)


@dataclass(frozen=True)
class OutputConfig:
    dir: str = setting("runs", doc="Parent folder of run folders (<dir>/<name>-<timestamp>/); --out overrides", sweepable=False)
    figures: bool = setting(True, doc="Write PNG figures into the run folder", sweepable=False)


@dataclass(frozen=True)
class Sweep:
    """Sweep parameters in the order written: ((dotted path, (values...)), ...)."""

    params: tuple[tuple[str, tuple[Any, ...]], ...] = ()

    def points(self) -> list[dict[str, Any]]:
        if not self.params:
            return [{}]
        names = [p for p, _ in self.params]
        return [dict(zip(names, combo)) for combo in itertools.product(*(v for _, v in self.params))]

    def to_toml(self) -> dict:
        return {path: list(values) for path, values in self.params}


@dataclass(frozen=True)
class Config:
    name: str = setting("thesis-default", doc="Run name; run folders are <output.dir>/<name>-<timestamp>", sweepable=False)
    description: str = setting("", doc="Free text, copied into summary.json", sweepable=False)
    job: str = setting("arrivals", choices=_job_names, doc="What to run (see `acoustix run --help` for the list)", sweepable=False)
    environment: EnvironmentConfig = setting(default_factory=EnvironmentConfig, doc="Ocean environment")
    source: SourceConfig = setting(default_factory=SourceConfig, doc="Transmitter")
    receivers: ReceiversConfig = setting(default_factory=ReceiversConfig, doc="Receivers", sweepable=False)
    arrivals: ArrivalsConfig = setting(default_factory=ArrivalsConfig, doc="Eigenray/arrival model")
    rays: RaysConfig = setting(default_factory=RaysConfig, doc="Ray tracer")
    tl: TLConfig = setting(default_factory=TLConfig, doc="Transmission loss (job tl; the fan is [rays])")
    signal: SignalConfig = setting(default_factory=SignalConfig, doc="Transmitted signal and receiver processing")
    signal_study: SignalStudyConfig = setting(default_factory=SignalStudyConfig, doc="Signal study (job signal_study)")
    localise: LocaliseConfig = setting(default_factory=LocaliseConfig, doc="Localisation (jobs localise_*)")
    self_calibration: SelfCalibrationConfig = setting(default_factory=SelfCalibrationConfig, doc="Self-calibrating localisation (job self_calibration)")
    navigation: NavigationConfig = setting(default_factory=NavigationConfig, doc="Navigation (job navigate)")
    run: RunConfig = setting(default_factory=RunConfig, doc="Execution", sweepable=False)
    output: OutputConfig = setting(default_factory=OutputConfig, doc="Outputs", sweepable=False)
    sweep: Sweep = setting(default_factory=Sweep, doc="Parameter grid", sweepable=False)

    def at(self, point: dict[str, Any]) -> "Config":
        """This config with the sweep point's values substituted (and the sweep removed)."""
        cfg = replace(self, sweep=Sweep())
        for path, value in point.items():
            cfg = schema.replace_path(cfg, path, value)
        return cfg

    def to_mapping(self) -> dict:
        data = schema.to_mapping(replace(self, sweep=Sweep()))
        if self.sweep.params:
            data["sweep"] = self.sweep.to_toml()
        return data

    def to_toml(self) -> str:
        return schema.dumps_toml(self.to_mapping())

    def hash(self) -> str:
        """Identity of the computation (output settings excluded): a resumed run must match it."""
        data = self.to_mapping()
        data.pop("output", None)
        data.pop("name", None)
        data.pop("description", None)
        for limit in ("max_memory_gb", "max_hours"):  # guards, not part of the computation
            data.get("run", {}).pop(limit, None)
        # read only by the recording commands (analyse, localise --wav), never by a job: leaving it out
        # keeps the run folders made before the key existed resumable
        data.get("signal", {}).pop("pfa", None)
        blob = json.dumps(data, sort_keys=True, default=str).encode()
        return hashlib.sha256(blob).hexdigest()[:16]


def image_model_applies(cfg: Config) -> bool:
    """Whether ``cfg.environment`` is one the image method solves exactly (isovelocity water between
    flat boundaries). Also :func:`acoustix.experiments.build.image_model_applies`."""
    e = cfg.environment
    return e.ssp.kind == "isovelocity" and not e.bathymetry.ranges_m


def check_geometry(cfg: Config, file: str | None = None, where: str = "") -> None:
    """Cross-field checks: transmitter and receivers inside the water column."""
    ctx = f" (sweep point {where})" if where else ""
    depth = cfg.environment.water_depth_m
    if not cfg.source.depth_m < depth:
        raise ConfigError(
            f"expected a source depth above the bottom (< environment.water_depth_m = {depth:g} m), got {cfg.source.depth_m:g} m{ctx}",
            file=file,
            key="source.depth_m",
        )
    rec = cfg.receivers
    if rec.positions_m is not None:
        for i, pos in enumerate(rec.positions_m):
            r, z = pos
            key = f"receivers.positions_m[{i}]"
            if not (math.isfinite(r) and math.isfinite(z)):
                raise ConfigError(f"expected finite numbers, got {list(pos)}", file=file, key=key)
            if r < 0:
                raise ConfigError(f"expected a range >= 0 m, got {r:g}", file=file, key=key)
            if not 0 <= z <= depth:
                raise ConfigError(f"expected a depth in 0..{depth:g} m (receiver below the bottom?), got {z:g} m{ctx}", file=file, key=key)
    else:
        for i, z in enumerate(rec.depths_m.values):
            if z > depth:
                raise ConfigError(
                    f"receiver below the bottom: expected a depth <= environment.water_depth_m = {depth:g} m, got {z:g} m{ctx}",
                    file=file,
                    key=f"receivers.depths_m[{i}]",
                )
    if rec.count() == 0:
        raise ConfigError("expected at least one receiver", file=file, key="receivers")
    if cfg.arrivals.method == "image" and not image_model_applies(cfg):
        e = cfg.environment
        why = f"environment.ssp.kind = {e.ssp.kind!r}" if e.ssp.kind != "isovelocity" else "range-dependent bathymetry"
        raise ConfigError(f"the image method is exact only for isovelocity water and a flat bottom, but this config has {why}{ctx}; "
                          "use 'auto' or 'rays'", file=file, key="arrivals.method")
    from acoustix.validation import check_config_physics

    check_config_physics(cfg, file, ctx)


def _resolve_sweep(raw: Any, file: str | None) -> Sweep:
    if not isinstance(raw, dict):
        raise ConfigError(f"expected a table of parameter = [values], got {schema._show(raw)}", file=file, key="sweep")
    leaves = schema.leaf_paths(Config)
    by_leaf: dict[str, list[str]] = {}
    for path in leaves:
        by_leaf.setdefault(path.rsplit(".", 1)[-1], []).append(path)
    params = []
    seen = set()
    for key, values in _flatten(raw):
        where = f"sweep.{key}"
        if key in leaves:
            path = key
        elif key in by_leaf and len(by_leaf[key]) == 1:
            path = by_leaf[key][0]
        elif key in by_leaf:
            raise ConfigError(f"ambiguous parameter; write one of: {', '.join(by_leaf[key])}", file=file, key=where)
        else:
            import difflib

            close = difflib.get_close_matches(key, list(leaves) + list(by_leaf), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ConfigError(f"unknown sweep parameter{hint}; sweepable parameters: {', '.join(sorted(leaves))}", file=file, key=where)
        if path in seen:
            raise ConfigError(f"parameter {path} is swept twice", file=file, key=where)
        seen.add(path)
        if not isinstance(values, list) or not values:
            raise ConfigError(f"expected a non-empty list of values, got {schema._show(values)}", file=file, key=where)
        tp, meta = leaves[path]
        converted = tuple(schema._convert(v, tp, meta, f"{where}[{i}]", file) for i, v in enumerate(values))
        if len(set(converted)) != len(converted):
            raise ConfigError(f"values repeat: {list(values)}", file=file, key=where)
        params.append((path, converted))
    return Sweep(tuple(params))


def _flatten(table: dict, prefix: str = ""):
    for k, v in table.items():
        key = f"{prefix}.{k}" if prefix else k
        if isinstance(v, dict):
            yield from _flatten(v, key)
        else:
            yield key, v


def config_from_mapping(data: dict, file: str | None = None) -> Config:
    """Validate a parsed TOML document and return the resolved :class:`Config`."""
    data = dict(data)
    raw_sweep = data.pop("sweep", None)
    cfg = schema.from_mapping(Config, data, file=file)
    from acoustix.validation import check_run_name

    check_run_name(cfg.name, file)
    if raw_sweep is not None:
        cfg = replace(cfg, sweep=_resolve_sweep(raw_sweep, file))
    check_geometry(cfg, file)
    # Only swept keys of the environment and the source move the geometry: check their combinations
    # (a 500 k-point sweep of other keys is checked once, not 500 k times).
    geometric = Sweep(tuple((k, v) for k, v in cfg.sweep.params if k.startswith(("environment.", "source.", "arrivals.method"))))
    for point in geometric.points():
        if point:
            check_geometry(cfg.at(point), file, where=", ".join(f"{k}={v}" for k, v in point.items()))
    return cfg


def load_config(path: str | Path) -> Config:
    """Read and validate a TOML config file. Errors are :class:`ConfigError` naming file and key."""
    path = Path(path)
    name = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError("no such file", file=name) from None
    except IsADirectoryError:
        raise ConfigError("is a directory, expected a TOML file", file=name) from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"not UTF-8 text ({exc.reason} at byte {exc.start}); expected a TOML file", file=name) from None
    except OSError as exc:
        raise ConfigError(f"cannot read: {exc.strerror}", file=name) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"invalid TOML: {exc}", file=name) from None
    return config_from_mapping(data, file=name)


def default_config() -> Config:
    """The embedded default: the thesis scenario."""
    return Config()


def config_reference_markdown() -> str:
    """The config reference table (every key, unit, default) for the README."""
    lines = ["| key | unit | default | meaning |", "|---|---|---|---|"]
    for key, unit, default, doc in schema.reference_rows(Config):
        if key == "sweep":
            default = "(none)"
            doc = "Table of parameter = [values]; keys are dotted paths (`source.depth_m`) or unique leaf names"
        shown = "(none)" if default in ("", "(none)") else f"`{default}`"
        lines.append(f"| `{key}` | {unit} | {shown} | {doc} |")
    return "\n".join(lines)
