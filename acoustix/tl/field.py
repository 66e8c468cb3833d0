"""Transmission loss: the pressure field of a ray fan as a sum of beams (Bellhop's 'G' and 'B' beams).

Every ray of the fan carries a beam whose width comes from the dynamic-ray spreading ``q`` the tracer
integrates (:mod:`acoustix.rays.trace`). The fan is sampled exactly at every receiver range (dense
output, so a receiver never sits between two approximated steps); a receiver at depth ``z_r`` sees the
ray crossing its range at depth ``z`` through the foot of the normal from the receiver to the ray:
normal distance ``n = |z_r - z| cos(theta)`` and arc offset ``ds = (z_r - z) sin(theta)``, where the
spreading and the delay are continued linearly, ``q_f = q + ds c p``, ``tau_f = tau + ds / c``
(the same construction as Bellhop's ``InfluenceGeoHatCart`` / ``InfluenceGeoGaussianCart``, Porter
2011, *The BELLHOP Manual*, sec. on beam influence; Jensen et al. 2011, sec. 3.3.3).

Beam weights, with ``d_alpha`` the launch-angle spacing (rad) and ``w = |q_f| d_alpha`` the
geometric half-width (m):

* geometric hat ('G'): ``W = max(0, 1 - n / w)``;
* Gaussian ('B'): ``sigma = max(w, min(0.2 f tau, pi lambda))``, ``W = exp(-n^2 / (2 sigma^2)) w / sigma``
  within ``4 sigma``, and a ``1/sqrt(2 pi)`` normalisation (the sum of unit-spaced Gaussians).

Each contributes ``A = prod|R| sqrt(c cos(theta0) / (c_s |q_f| r)) 10^(-alpha L/20000) W``
(point source, cylindrical spreading; Jensen et al. 2011, eq. 3.64) with phase
``arg R + (pi/2) n_caustic - omega tau_f``. Coherent: ``p = -sum A exp(i phase)``; incoherent:
``p = -sqrt(sum A0^2 W)`` with ``A = A0 W`` (``sqrt(2 pi) A0^2 W`` for Gaussian beams); semi-coherent: incoherent with the
Lloyd-mirror source pattern ``sqrt(2) |sin(k z_s sin theta0)|`` (Bellhop's 'S'). The overall sign
``-1`` is Bellhop's (its ``ScalePressure``), so the pressure written to a ``.shd`` matches Bellhop's.

Pure and jit-compiled; forward-mode differentiable w.r.t. the environment's array leaves, the source
depth and the receiver positions (the fan is traced with a ``while_loop``: use ``jax.jvp``/``jacfwd``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from acoustix.environment import ssp as _ssp
from acoustix.environment.environment import Environment
from acoustix.rays.trace import RayState, trace_fan

BEAMS = ("hat", "gaussian")
COHERENCE = ("coherent", "incoherent", "semicoherent")

# Bellhop's Gaussian beam window (beams are cut at exp(-BEAM_WINDOW^2 / 2)).
BEAM_WINDOW = 4.0


@dataclass(frozen=True)
class FieldSettings:
    """How a fan becomes a field (all static).

    beam: 'hat' (Bellhop 'G', geometric hat beams in Cartesian coordinates) or 'gaussian' ('B').
    coherence: 'coherent' ('C'), 'incoherent' ('I') or 'semicoherent' ('S').
    min_boundary_amplitude: rays stop once their product of |R| drops below this (Bellhop: 0.005).
    ray_chunk: rays traced per loop and summed per block (bounds memory: one block holds
        ``ray_chunk x n_ranges x n_depths`` contributions).
    order: 4 (RK4) or 2 (midpoint) ray integration.
    """

    beam: str = "hat"
    coherence: str = "coherent"
    min_boundary_amplitude: float = 0.005
    ray_chunk: int = 128
    order: int = 4

    def __post_init__(self):
        if self.beam not in BEAMS:
            raise ValueError(f"beam must be one of {BEAMS}, got {self.beam!r}")
        if self.coherence not in COHERENCE:
            raise ValueError(f"coherence must be one of {COHERENCE}, got {self.coherence!r}")


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class PressureField:
    """A field on a rectilinear receiver grid.

    pressure: complex [n_depths, n_ranges] (Bellhop's sign convention; the reference ``|p| = 1/R``
    at 1 m for a point source in free space); depths_m [n_depths]; ranges_m [n_ranges];
    source_depth_m: scalar; frequency_hz: scalar. ``tl_db`` is ``-20 log10 |p|``.
    """

    pressure: jnp.ndarray
    depths_m: jnp.ndarray
    ranges_m: jnp.ndarray
    source_depth_m: jnp.ndarray
    frequency_hz: jnp.ndarray

    @property
    def tl_db(self):
        """Transmission loss (dB re 1 m) [n_depths, n_ranges]; +inf where the field is zero."""
        a = jnp.abs(self.pressure)
        return jnp.where(a > 0, -20.0 * jnp.log10(jnp.where(a > 0, a, 1.0)), jnp.inf)



# Per-sample quantities of the beam sums (flattened over rays x ranges).
_SAMPLE_FIELDS = ("depth", "c", "t_r", "t_z", "q", "cp", "amp", "phase", "tau", "range_idx")


def _sample_terms(env: Environment, settings: FieldSettings, source_depth_m, launch, s: RayState, ranges_m):
    """Flatten samples [n_rays, n_r] into the per-sample terms of the beam sums (dict of [n])."""
    omega = 2.0 * jnp.pi * env.frequency_hz
    c_s = _ssp.sound_speed(env.ssp, source_depth_m)
    c = _ssp.sound_speed(env.ssp, s.depth_m)  # [n_rays, n_r]
    amp = jnp.exp(s.log_amp) * 10.0 ** (-env.absorption_db_per_km * s.length_m / 20000.0)
    amp = amp * jnp.sqrt(jnp.abs(jnp.cos(launch))[:, None] * c / (c_s * ranges_m[None, :]))
    if settings.coherence == "semicoherent":
        amp = amp * jnp.sqrt(2.0) * jnp.abs(jnp.sin(omega / c_s * source_depth_m * jnp.sin(launch)))[:, None]
    amp = jnp.where(s.active, amp, 0.0)
    phase = jnp.mod(s.phase_rad + 0.5 * jnp.pi * s.n_caustic - omega * s.time_s, 2.0 * jnp.pi)
    rng = jnp.broadcast_to(jnp.arange(ranges_m.shape[0], dtype=jnp.int32)[None, :], s.depth_m.shape)
    terms = dict(depth=s.depth_m, c=c, t_r=c * s.xi, t_z=c * s.zeta, q=s.q, cp=c * s.p, amp=amp, phase=phase, tau=s.time_s,
                 range_idx=rng)
    return {k: v.reshape(-1) for k, v in terms.items()}


def _reach_m(env: Environment, settings: FieldSettings, d_alpha, t):
    """Largest receiver depth offset |z_r - z| (m) a sample's beam reaches ([n]; inf for steep rays).

    Hat: ``|dz| cos < (|q| + |dz| |sin c p|) d_alpha``; Gaussian: the same with ``4 sigma``.
    """
    cos = jnp.abs(t["t_r"])
    grow = jnp.abs(t["t_z"] * t["cp"]) * d_alpha
    k = 1.0 if settings.beam == "hat" else BEAM_WINDOW
    den = cos - k * grow
    reach = jnp.where(den > 0, k * jnp.abs(t["q"]) * d_alpha / jnp.where(den > 0, den, 1.0), jnp.inf)
    if settings.beam == "gaussian":
        lam = t["c"] / env.frequency_hz
        floor = jnp.minimum(0.2 * env.frequency_hz * t["tau"], jnp.pi * lam)
        reach = jnp.maximum(reach, BEAM_WINDOW * floor / jnp.maximum(cos, 1e-300))
    return jnp.where(t["amp"] > 0, reach * (1.0 + 1e-6) + 1e-9, -1.0)


def _contributions(env: Environment, settings: FieldSettings, d_alpha, t, zr, use):
    """Beam contributions of samples ``t`` ([n] terms) at receiver depths ``zr`` [n, K] where ``use``:
    complex [n, K] (coherent) or power [n, K]."""
    omega = 2.0 * jnp.pi * env.frequency_hz
    col = lambda k: t[k][:, None]  # noqa: E731
    dz = zr - col("depth")
    n = jnp.abs(dz * col("t_r"))
    ds = dz * col("t_z")
    qf = col("q") + ds * col("cp")
    aq = jnp.abs(qf)
    width = aq * d_alpha
    if settings.beam == "hat":
        w = jnp.where(width > 0, jnp.maximum(1.0 - n / jnp.where(width > 0, width, 1.0), 0.0), 0.0)
        norm = 1.0
    else:
        lam = col("c") / env.frequency_hz
        floor = jnp.minimum(0.2 * env.frequency_hz * col("tau"), jnp.pi * lam)
        sigma = jnp.maximum(width, floor)
        sigma = jnp.where(sigma > 0, sigma, 1.0)
        w = jnp.where(n < BEAM_WINDOW * sigma, jnp.exp(-0.5 * (n / sigma) ** 2) * width / sigma, 0.0)
        norm = 1.0 / jnp.sqrt(2.0 * jnp.pi)
    amp = jnp.where(use & (aq > 0), col("amp") * norm * w / jnp.sqrt(jnp.where(aq > 0, aq, 1.0)), 0.0)
    if settings.coherence == "coherent":
        # a caustic between the sample and the foot of the normal
        crossed = (col("q") * qf < 0).astype(amp.dtype) * jnp.sign(ds)
        ph = col("phase") + 0.5 * jnp.pi * crossed - omega * ds / col("c")
        return amp * jax.lax.complex(jnp.cos(ph), jnp.sin(ph))
    # incoherent: the beam's intensity |A|^2 weighted by W (not W^2), so the weights of neighbouring beams,
    # which sum to one, share the intensity (Bellhop's ApplyContribution)
    base = jnp.where(use & (aq > 0), col("amp") * norm / jnp.sqrt(jnp.where(aq > 0, aq, 1.0)), 0.0)
    power = base**2 * w
    return power * jnp.sqrt(2.0 * jnp.pi) if settings.beam == "gaussian" else power


def _trace_samples(env, source_depth_m, launch, ranges_m, ds_m, n_steps, min_boundary_amplitude, ray_chunk, order):
    """Trace the fan and sample it at the receiver ranges: (samples [n_rays, n_r], unfinished rays).
    Samples a ray never reached (and ranges <= 0, which get zero pressure, as in Bellhop) are inactive."""
    pos = ranges_m > 0
    tiny = 1e-6 * jnp.maximum(jnp.max(ranges_m), 1.0)
    sample_r = jnp.where(pos, ranges_m, tiny)
    fan = trace_fan(env, source_depth_m, launch, ds_m, n_steps, mode="carry", stop_range_m=jnp.max(sample_r),
                    sample_ranges_m=sample_r, min_boundary_amplitude=min_boundary_amplitude, order=order,
                    ray_chunk=ray_chunk, devices=1)
    s = fan.samples
    # samples a ray never reached hold arbitrary numbers: make them harmless (their amplitude is zeroed)
    ok = s.active & pos[None, :]
    safe = {k: jnp.where(ok, getattr(s, k), 0) for k in RayState.__dataclass_fields__}
    safe.update(q=jnp.where(ok, s.q, 1.0), active=ok, range_m=jnp.broadcast_to(sample_r[None, :], s.range_m.shape))
    unfinished = jnp.sum(fan.final.active & (fan.final.range_m < jnp.max(sample_r)))
    return RayState(**safe), unfinished.astype(jnp.int32)


def _prepare(env, settings, source_depth_m, launch, s, depths_m, source_level_db):
    """Per-sample terms of the beam sums and the receiver-depth window each beam reaches:
    (terms [n], window start [n], window count [n], launch-angle spacing)."""
    t = _sample_terms(env, settings, source_depth_m, launch, s, s.range_m[0])
    if source_level_db is not None:
        gain = jnp.broadcast_to((10.0 ** (jnp.asarray(source_level_db, launch.dtype) / 20.0))[:, None], s.q.shape)
        t = dict(t, amp=t["amp"] * gain.reshape(-1))
    n_rays = launch.shape[0]
    d_alpha = jnp.abs(launch[-1] - launch[0]) / max(n_rays - 1, 1)
    reach = _reach_m(env, settings, d_alpha, t)
    lo = jnp.searchsorted(depths_m, t["depth"] - reach, side="left").astype(jnp.int32)
    hi = jnp.searchsorted(depths_m, t["depth"] + reach, side="right").astype(jnp.int32)
    return t, lo, jnp.maximum(hi - lo, 0), d_alpha


def _accumulate(env, settings, t, lo, count, d_alpha, depths_m, n_r, window: int, n_wide: int, block: int):
    """Sum every sample's beam over the receiver depths it reaches: [n_r, n_z].

    Samples whose beam covers at most ``window`` receiver depths are summed over that window (a
    scatter-add of [n, window] terms, in blocks of ``block`` samples); the ``n_wide`` widest others (steep
    rays, whose beam projected on the vertical spans the column) over every depth.
    """
    n_z = depths_m.shape[0]
    dt = depths_m.dtype
    coherent = settings.coherence == "coherent"
    acc = jnp.zeros((n_r, n_z + 1), jnp.result_type(dt, 1j) if coherent else dt)  # last column: discarded
    narrow = count <= window
    n = lo.shape[0]
    n_blocks = -(-n // block)
    pad = n_blocks * block - n

    def split(a):
        a = jnp.concatenate([a, jnp.zeros((pad,), a.dtype)]) if pad else a
        return a.reshape(n_blocks, block)

    tb = {k: split(v) for k, v in t.items()}
    k = jnp.arange(window, dtype=jnp.int32)

    def body(acc, blk):
        tk, lo_b, cnt_b, nar_b = blk
        idx = lo_b[:, None] + k[None, :]
        use = nar_b[:, None] & (k[None, :] < cnt_b[:, None])
        idx = jnp.where(use, idx, n_z)
        zr = depths_m[jnp.minimum(idx, n_z - 1)]
        v = _contributions(env, settings, d_alpha, tk, zr, use)
        return acc.at[tk["range_idx"][:, None], idx].add(v, mode="drop"), None

    acc, _ = jax.lax.scan(body, acc, (tb, split(lo), split(count), split(narrow & (count > 0))))
    if n_wide:
        (wide,) = jnp.nonzero(~narrow, size=n_wide, fill_value=n)
        valid = wide < n
        tw = {kk: v[jnp.minimum(wide, n - 1)] for kk, v in t.items()}
        zr = jnp.broadcast_to(depths_m[None, :], (n_wide, n_z))
        v = _contributions(env, settings, d_alpha, tw, zr, jnp.broadcast_to(valid[:, None], (n_wide, n_z)))
        acc = acc.at[tw["range_idx"], :n_z].add(v)
    return acc[:, :n_z]


_traced = jax.jit(_trace_samples, static_argnames=("n_steps", "min_boundary_amplitude", "ray_chunk", "order"))
_prepared = jax.jit(_prepare, static_argnames=("settings",))


@partial(jax.jit, static_argnames=("settings", "window", "n_wide", "block"))
def _summed(env, t, lo, count, d_alpha, depths_m, ranges_m, source_depth_m, *, settings, window, n_wide, block):
    acc = _accumulate(env, settings, t, lo, count, d_alpha, depths_m, ranges_m.shape[0], window, n_wide, block)
    coherent = settings.coherence == "coherent"
    p = -acc if coherent else -jnp.sqrt(acc).astype(jnp.result_type(depths_m.dtype, 1j))
    p = jnp.where((ranges_m > 0)[:, None], p, 0.0).T
    return PressureField(p, depths_m, ranges_m, jnp.asarray(source_depth_m, depths_m.dtype), env.frequency_hz)


def _plan(count: np.ndarray, n_z: int) -> tuple[int, int]:
    """(window, n_wide) minimising the work ``n window + n_wide n_z``, both rounded to few shapes."""
    best = None
    w = 4
    while True:
        w = min(w, n_z)
        n_wide = int(np.sum(count > w))
        n_wide_b = 0 if n_wide == 0 else max(64, 1 << (n_wide - 1).bit_length())
        cost = count.size * w + n_wide_b * n_z
        if best is None or cost < best[0]:
            best = (cost, w, n_wide_b)
        if w >= n_z:
            break
        w *= 2
    return best[1], best[2]


def pressure_field(env: Environment, source_depth_m, launch_angles_rad, depths_m, ranges_m, ds_m, *, n_steps: int,
                   settings: FieldSettings = FieldSettings(), source_level_db=None, window: int | None = None,
                   n_wide: int | None = None, block: int = 16384) -> PressureField:
    """The field of a point source at range 0 on the grid ``depths_m x ranges_m``.

    Args:
        env: the :class:`~acoustix.environment.Environment` (its ``frequency_hz`` is the frequency).
        source_depth_m: scalar source depth (m).
        launch_angles_rad: [n_rays] evenly spaced launch angles (rad from horizontal, + down); their
            spacing is the beams' angular width.
        depths_m: [n_z] increasing receiver depths (m). ranges_m: [n_r] increasing receiver ranges (m);
            ranges <= 0 get zero pressure (as in Bellhop).
        ds_m: arc-length step of the tracer (m). n_steps: static step budget
            (:func:`~acoustix.rays.trace.steps_for`); rays still travelling when it runs out stop there.
        settings: static :class:`FieldSettings` (beam type, coherence, ray stopping, memory).
        source_level_db: optional [n_rays] source beam pattern in dB at the launch angles (Bellhop's
            ``.sbp``), added to every beam's level.
        window, n_wide: static work plan: each beam sample is summed over ``window`` receiver depths,
            and the ``n_wide`` samples whose beam spans more depths (steep rays) over all depths. None
            (default): chosen from this call's beams (one small device-to-host read between two compiled
            programs). Give both to compile the whole field as one program (e.g. inside ``jax.jacfwd``);
            beams wider than ``window`` beyond the ``n_wide`` widest are then left out.
        block: samples summed per loop iteration (bounds memory at ``block x window`` terms).

    Returns:
        :class:`PressureField` with ``pressure`` [n_z, n_r]. Forward-mode differentiable (``jax.jvp``)
        w.r.t. the environment's array leaves, the source depth and the receiver positions.
    """
    launch = jnp.asarray(launch_angles_rad)
    dt = launch.dtype
    depths_m = jnp.asarray(depths_m, dt)
    ranges_m = jnp.asarray(ranges_m, dt)
    ds_m = jnp.asarray(ds_m, dt)
    if window is None or n_wide is None:
        smp, _ = _traced(env, source_depth_m, launch, ranges_m, ds_m, n_steps=n_steps,
                         min_boundary_amplitude=settings.min_boundary_amplitude, ray_chunk=settings.ray_chunk, order=settings.order)
        t, lo, count, d_alpha = _prepared(env, settings, source_depth_m, launch, smp, depths_m, source_level_db)
        window, n_wide = _plan(np.asarray(count), int(depths_m.shape[0]))
        return _summed(env, t, lo, count, d_alpha, depths_m, ranges_m, source_depth_m, settings=settings, window=window,
                       n_wide=n_wide, block=block)
    return _field_one_program(env, source_depth_m, launch, depths_m, ranges_m, ds_m, source_level_db, n_steps=n_steps,
                              settings=settings, window=window, n_wide=n_wide, block=block)


@partial(jax.jit, static_argnames=("n_steps", "settings", "window", "n_wide", "block"))
def _field_one_program(env, source_depth_m, launch, depths_m, ranges_m, ds_m, source_level_db, *, n_steps, settings, window,
                       n_wide, block):
    smp, _ = _trace_samples(env, source_depth_m, launch, ranges_m, ds_m, n_steps, settings.min_boundary_amplitude,
                            settings.ray_chunk, settings.order)
    t, lo, count, d_alpha = _prepare(env, settings, source_depth_m, launch, smp, depths_m, source_level_db)
    return _summed(env, t, lo, count, d_alpha, depths_m, ranges_m, source_depth_m, settings=settings, window=window,
                   n_wide=n_wide, block=block)
