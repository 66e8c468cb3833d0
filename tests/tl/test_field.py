"""Transmission loss against closed forms (free-field Lloyd's mirror), Bellhop's own fields, and finite
differences."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from acoustix.environment import boundaries, make_environment, ssp
from acoustix.cli.tl import compute_field, tl_step_m
from acoustix.io.bellhop import read_env
from acoustix.rays.trace import steps_for
from acoustix.tl import FieldSettings, pressure_field
from tests.conftest import reference_dir

jax.config.update("jax_enable_x64", True)

ZS, C, F = 50.0, 1500.0, 500.0
RANGES = np.linspace(200.0, 1000.0, 9)
DEPTHS = np.linspace(10.0, 190.0, 10)


def _lloyd_env(c=C):
    # deep water: within 1 km and +-60 deg no ray reaches the bottom, so the field is direct + surface image
    prof = ssp.tabulated([0.0, 3000.0], jnp.stack([jnp.asarray(c, float), jnp.asarray(c, float)]))
    return make_environment(prof, 3000.0, boundaries.boundary("vacuum"), boundaries.boundary("vacuum"), frequency_hz=F)


def _lloyd_exact():
    d, r = np.meshgrid(DEPTHS, RANGES, indexing="ij")
    r1, r2 = np.hypot(r, d - ZS), np.hypot(r, d + ZS)
    k = 2 * np.pi * F / C
    # Bellhop's convention: p = -sum A exp(i phase) exp(-i omega tau); the surface image has phase pi
    coherent = -np.exp(-1j * k * r1) / r1 + np.exp(-1j * k * r2) / r2
    incoherent = np.sqrt(1 / r1**2 + 1 / r2**2)
    return coherent, incoherent


def _field(env, zs, settings, n_beams=1001, max_deg=60.0, depths=DEPTHS, ranges=RANGES, ds=100.0, n_steps=None, **kw):
    fan = jnp.radians(jnp.linspace(-max_deg, max_deg, n_beams))
    n_steps = n_steps or steps_for(env, zs, float(np.max(ranges)), ds, float(np.radians(max_deg)))
    return pressure_field(env, zs, fan, jnp.asarray(depths), jnp.asarray(ranges), ds, n_steps=n_steps, settings=settings, **kw)


def test_hat_beams_reproduce_lloyds_mirror_coherent_and_incoherent():
    env = _lloyd_env()
    exact_c, exact_i = _lloyd_exact()
    p = np.asarray(_field(env, ZS, FieldSettings(beam="hat", coherence="coherent")).pressure)
    lit = np.abs(exact_c) > 0.3 * exact_i  # away from the interference nulls
    tl_err = np.abs(20 * np.log10(np.abs(p[lit]) / np.abs(exact_c[lit])))
    assert np.median(tl_err) < 0.05 and tl_err.max() < 0.5, (np.median(tl_err), tl_err.max())
    # the phase too (complex pressure, relative to the field's scale)
    rel = np.abs(p - exact_c) / exact_i
    assert np.median(rel) < 0.01 and rel.max() < 0.1, (np.median(rel), rel.max())
    pi = np.asarray(_field(env, ZS, FieldSettings(beam="hat", coherence="incoherent")).pressure)
    np.testing.assert_allclose(np.abs(pi), exact_i, rtol=0.01)
    assert np.allclose(pi.imag, 0) and np.all(pi.real <= 0)  # Bellhop's sign: -sqrt(sum A^2)


def test_gaussian_beams_approach_lloyds_mirror():
    env = _lloyd_env()
    exact_c, exact_i = _lloyd_exact()
    p = np.asarray(_field(env, ZS, FieldSettings(beam="gaussian", coherence="coherent")).pressure)
    # Bellhop's Gaussian beams are at least pi wavelengths wide (here 9 m): a beam approximation that
    # converges with range, so compare beyond 500 m and below the first depth
    lit = (np.abs(exact_c) > 0.3 * exact_i) & (RANGES[None, :] >= 500.0) & (DEPTHS[:, None] > 15.0)
    tl_err = np.abs(20 * np.log10(np.abs(p[lit]) / np.abs(exact_c[lit])))
    assert np.median(tl_err) < 0.2 and np.percentile(tl_err, 90) < 0.5, (np.median(tl_err), np.percentile(tl_err, 90))


def test_semicoherent_is_the_incoherent_sum_with_lloyds_source_pattern():
    # Bellhop's 'S': each ray's intensity times 2 sin^2(k zs sin theta0), theta0 its launch angle
    env = _lloyd_env()
    p = np.asarray(_field(env, ZS, FieldSettings(coherence="semicoherent")).pressure)
    d, r = np.meshgrid(DEPTHS, RANGES, indexing="ij")
    k = 2 * np.pi * F / C
    r1, r2 = np.hypot(r, d - ZS), np.hypot(r, d + ZS)
    s1, s2 = (d - ZS) / r1, -(d + ZS) / r2  # launch angles of the direct and the surface-reflected ray
    exact = np.sqrt(2 * np.sin(k * ZS * s1) ** 2 / r1**2 + 2 * np.sin(k * ZS * s2) ** 2 / r2**2)
    ok = exact > 0.2 / r1  # away from the pattern's nulls (where a beam's width averages over the lobe)
    np.testing.assert_allclose(np.abs(p)[ok], exact[ok], rtol=0.05)


def _bellhop_case(name):
    path = reference_dir() / "bellhop" / "tl" / f"{name}.env"
    if not path.exists():
        pytest.skip(f"Bellhop TL reference not found at {path}")
    return read_env(path), np.load(path.with_suffix(".npz"))


@pytest.mark.parametrize("name,coherence,beam", [("tl_sdown_C", "coherent", "hat"), ("tl_sdown_I", "incoherent", "hat"),
                                                  ("tl_sdown_CB", "coherent", "gaussian")])
def test_matches_bellhop_shallow_downward_refracting(name, coherence, beam):
    case, ref = _bellhop_case(name)
    assert (case.coherence, case.beam) == (coherence, beam)
    # a decimated grid: every 7th depth, every 10th range beyond 100 m
    iz, ir = np.arange(3, 99, 7), np.arange(10, 200, 10)
    fan = np.radians(np.linspace(case.angle_min_deg, case.angle_max_deg, case.n_beams))
    env = case.environment
    zs = float(case.source_depths_m[0])
    rr = ref["receiver_ranges_m"][ir]
    # the drop-in's path: the TL step rule (here about 100 m, ten times Bellhop's default) and the trial budget
    ds = tl_step_m(case.step_m, env, float(rr.max()))
    assert ds > 50.0
    f, _ = compute_field(env, zs, fan, ref["receiver_depths_m"][iz], rr, ds, beam=beam, coherence=coherence)
    tl = np.asarray(f.tl_db)
    tl_ref = ref["tl_db"][np.ix_(iz, ir)]
    lit = tl_ref < 80
    err = np.abs(tl - tl_ref)[lit]
    assert np.median(err) < 0.2 and np.percentile(err, 90) < 1.0, (np.median(err), np.percentile(err, 90))
    if coherence == "coherent" and beam == "hat":
        # the complex pressure itself, not only its magnitude
        p_ref = (ref["pressure_real"] + 1j * ref["pressure_imag"])[np.ix_(iz, ir)]
        rel = np.abs(np.asarray(f.pressure) - p_ref)[lit] / np.abs(p_ref)[lit]
        assert np.median(rel) < 0.02, np.median(rel)


def test_forward_mode_gradient_matches_finite_differences():
    # float64 beam sums: a central difference with h = 1e-3 resolves nothing finer than float32 rounding
    st = FieldSettings(coherence="coherent", sum_dtype="float64")

    n_steps = steps_for(_lloyd_env(), ZS, float(np.max(RANGES)), 100.0, float(np.radians(60.0)))

    def power(zs, c_water, **plan):
        return jnp.abs(_field(_lloyd_env(c_water), zs, st, n_steps=n_steps, **plan).pressure) ** 2

    # (a source off the receiver depths: a hat beam has a kink on its own ray, where d/dz does not exist)
    zs0, c0 = jnp.asarray(ZS - 2.7), jnp.asarray(C)
    h = 1e-3
    for tangent in ((1.0, 0.0), (0.0, 1.0)):
        # one compiled program (window = every depth), differentiated forward
        _, jvp = jax.jvp(lambda a, b: power(a, b, window=16, n_wide=0), (zs0, c0), (jnp.asarray(tangent[0]), jnp.asarray(tangent[1])))
        fd = (power(zs0 + h * tangent[0], c0 + h * tangent[1]) - power(zs0 - h * tangent[0], c0 - h * tangent[1])) / (2 * h)
        scale = float(jnp.max(jnp.abs(fd)))
        np.testing.assert_allclose(np.asarray(jvp), np.asarray(fd), rtol=1e-3, atol=1e-4 * scale)


def test_smooth_step_rule_is_the_curvature_formula():
    """The TL step rule: the whole range in isovelocity water; in a linear gradient g traced by RK4
    (here a PCHIP table), 0.2 c_min / |g| (the rays' smallest radius of curvature) times
    (lambda / (2 pi L))^(1/4), capped at L; along exact arcs (C-linear, float64) c_min / |g|, capped at L."""
    from acoustix.tl import smooth_step_m

    assert smooth_step_m(_lloyd_env(), 1000.0) == pytest.approx(1000.0)

    def lin(kind):
        return make_environment(ssp.tabulated([0.0, 100.0], jnp.asarray([1520.0, 1490.0]), kind=kind), 100.0,
                                boundaries.boundary("vacuum"), boundaries.boundary("vacuum"), frequency_hz=1000.0)

    want = 0.2 * (1490.0 / 0.3) * (1.49 / (2 * np.pi * 2000.0)) ** 0.25
    assert smooth_step_m(lin("pchip"), 2000.0) == pytest.approx(want, rel=1e-6)
    assert smooth_step_m(lin("pchip"), 10.0) == pytest.approx(10.0)  # capped at the range
    assert smooth_step_m(lin("c-linear"), 1e5) == pytest.approx(1490.0 / 0.3, rel=1e-6)
    assert smooth_step_m(lin("c-linear"), 2000.0) == pytest.approx(2000.0)


def test_spreading_from_a_source_on_a_node_is_the_rays_own_and_independent_of_the_step():
    """A source exactly on a C-linear node (as Munk's at 1000 m): the spreading q the beam sums read
    equals the ray tube's width from finite differences of neighbouring rays' depths,
    ``|q| = |dz/d theta0| cos(theta)`` at fixed range, at a 20 m and a 50 km step alike. Rays
    launched upward leave the node into the layer above; some turn and come back down through it."""
    from acoustix.tl.field import _trace_samples

    nodes = [0.0, 300.0, 600.0, 1200.0, 3000.0]
    prof = ssp.tabulated(nodes, jnp.asarray([1510.0, 1500.0, 1492.0, 1496.0, 1525.0]))
    env = make_environment(prof, 3000.0, boundaries.boundary("vacuum"), boundaries.boundary("rigid"), frequency_hz=100.0)
    zs, ranges = 600.0, jnp.asarray([3000.0, 8000.0, 15000.0])
    theta = np.radians([-6.0, -2.5, -0.7, 0.4, 3.0])
    h = 1e-6
    fan = jnp.asarray(np.concatenate([theta - h, theta, theta + h]))
    for ds in (20.0, 50000.0):
        n_steps = steps_for(env, zs, 15000.0, ds, float(np.radians(6.0)))
        s, _ = _trace_samples(env, zs, fan, ranges, jnp.asarray(ds), n_steps, 0.0, None, 4)
        assert bool(np.all(np.asarray(s["active"])))
        z = np.asarray(s["depth_m"]).reshape(3, theta.size, -1)
        xi, zeta = (np.asarray(s[k]).reshape(3, theta.size, -1)[1] for k in ("xi", "zeta"))
        cos = xi / np.hypot(xi, zeta)
        q_fd = np.abs(z[2] - z[0]) / (2 * h) * cos
        q = np.abs(np.asarray(s["q"]).reshape(3, theta.size, -1)[1])
        np.testing.assert_allclose(q, q_fd, rtol=2e-4, err_msg=f"step {ds} m")
