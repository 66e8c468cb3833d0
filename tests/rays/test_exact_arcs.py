"""Eigenrays in refracting water against exact circular arcs (tests/rays/exact_arcs.py, independent of the
tracer): every eigenray with <= 3 reflections found once, none spurious, delays to <= 1 ns median and
<= 100 ns max; receivers just below the surface and just above the bottom, and paths beside grazing rays."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from acoustix.environment import make_environment, ssp as ssp_mod
from acoustix.environment.boundaries import boundary
from acoustix.rays.arrivals import receiver_arrivals
from acoustix.rays.eigenrays import eigenrays
from acoustix.rays.image import image_arrivals
from acoustix.rays.trace import steps_for

from . import exact_arcs as ea


@pytest.fixture(autouse=True)
def x64():
    jax.config.update("jax_enable_x64", True)
    yield
    jax.config.update("jax_enable_x64", False)


# (node depths, node speeds, source depth, receiver ranges): every profile has 4 nodes over 100 m, its
# nodes at least 25 m apart, so every table has the same shape and lookup cell (static) and the tracer
# compiles once for all of them (upward and downward are single linear gradients, their inner nodes only
# lookup points; upward's once at 30 m, downward's over 80 m of water, table's over 90 m: one program each)
CASES = {
    "upward": ([0.0, 25.0, 60.0, 100.0], [1500.0, 1503.75, 1509.0, 1515.0], 30.0, [600.0, 1000.0]),
    "downward": ([0.0, 25.0, 50.0, 100.0], [1520.0, 1510.625, 1501.25, 1482.5], 20.0, [500.0, 1000.0]),
    "table": ([0.0, 25.0, 50.0, 100.0], [1503.0, 1500.0, 1496.0, 1502.25], 35.0, [700.0, 1200.0]),
    # a surface duct: the source in a mixed layer whose base (25 m) is the fastest water; the rays
    # grazing it split into a ducted and a refracted family (without rays seeded beside the grazing
    # ray, the 201-ray fan lost 4 eigenrays within 1e-3 rad of it)
    "mixed_layer": ([0.0, 25.0, 60.0, 100.0], [1505.0, 1506.5, 1494.0, 1492.0], 15.0, [800.0, 1500.0]),
}
FAN_RAD = np.radians(np.linspace(-30.0, 30.0, 201))
DS_M = 5.0


def _env(z, c):
    return make_environment(ssp_mod.tabulated(z, c, "c-linear"), z[-1], bottom=boundary("fluid", 1600.0, 1.8, 0.2), frequency_hz=10e3)


def _receivers(z, ranges):
    d = z[-1]
    depths = np.array([1.5, 12.0, 0.45 * d, d - 12.0, d - 1.5])
    r, dd = np.meshgrid(ranges, depths, indexing="ij")
    return r.ravel(), dd.ravel()


def _match(want, got_delay, got_ns, got_nb):
    """(missing, duplicate, spurious, |delay errors|) of eigenrays with <= 3 reflections."""
    keep = got_ns + got_nb <= 3
    got = list(zip(got_delay[keep], got_ns[keep], got_nb[keep]))
    used, errs, missing = set(), [], 0
    for w in want:
        cand = [k for k, g in enumerate(got) if k not in used and (g[1], g[2]) == (w["n_surface"], w["n_bottom"])
                and abs(g[0] - w["delay_s"]) < 1e-5]
        if not cand:
            missing += 1
            continue
        k = min(cand, key=lambda k: abs(got[k][0] - w["delay_s"]))
        used.add(k)
        errs.append(abs(got[k][0] - w["delay_s"]))
    dup = spur = 0
    for k, g in enumerate(got):
        if k in used:
            continue
        if any((w["n_surface"], w["n_bottom"]) == (g[1], g[2]) and abs(g[0] - w["delay_s"]) < 1e-5 for w in want):
            dup += 1
        else:
            spur += 1
    return missing, dup, spur, errs


def test_exact_arcs_reference_matches_closed_forms():
    """The reference itself: isovelocity against the image method, a linear gradient's direct path against
    T = acosh(1 + g^2 d^2 / (2 c1 c2)) / g."""
    iso = ea.Layered([0.0, 40.0, 100.0], [1500.0, 1500.0, 1500.0])
    got = ea.eigenrays(iso, 30.0, 500.0, 60.0, np.radians(-60.0), np.radians(60.0), n_fan=401)
    img = image_arrivals(30.0, 500.0, 60.0, 100.0, 1500.0, max_bounces=3)
    want = sorted((float(t), int(s), int(b)) for t, s, b in zip(np.asarray(img.delay_s), np.asarray(img.n_surface), np.asarray(img.n_bottom))
                  if s + b <= 3 and np.isfinite(t))
    assert [(e["n_surface"], e["n_bottom"]) for e in got] == [w[1:] for w in want]
    np.testing.assert_allclose([e["delay_s"] for e in got], [w[0] for w in want], rtol=0, atol=1e-14)
    lin = ea.Layered([0.0, 100.0], [1500.0, 1520.0])
    direct = ea.eigenrays(lin, 20.0, 800.0, 70.0, np.radians(-40.0), np.radians(40.0), n_fan=201)[0]
    g, c1, c2 = 0.2, 1504.0, 1514.0
    assert direct["delay_s"] == pytest.approx(np.arccosh(1.0 + g * g * (800.0**2 + 50.0**2) / (2.0 * c1 * c2)) / g, abs=1e-13)


def test_receiver_arrivals_match_exact_arcs():
    n_steps = max(steps_for(_env(z, c), zs, max(rr), DS_M, np.radians(30.0)) for z, c, zs, rr in CASES.values())
    for name, (z, c, zs, ranges) in CASES.items():
        r, d = _receivers(z, ranges)
        e, n_found = receiver_arrivals(_env(z, c), zs, r, d, launch_angles_rad=jnp.asarray(FAN_RAD), ds_m=DS_M, n_steps=n_steps, n_max=48)
        assert np.all(np.asarray(n_found) <= 48)
        prof = ea.Layered(z, c)
        stats = np.zeros(3, int)
        errs = []
        wants = {}
        for rr in np.unique(r):  # the reference shoots its fan once per range, for every depth there
            at = np.flatnonzero(r == rr)
            wants.update(zip(at, ea.eigenrays_at_range(prof, zs, rr, d[at], FAN_RAD[0], FAN_RAD[-1], n_fan=601)))
        for i in range(r.size):
            want = wants[i]
            v = np.asarray(e.valid[i])
            mi, du, sp, er = _match(want, np.asarray(e.delay_s[i])[v], np.asarray(e.n_surface[i])[v], np.asarray(e.n_bottom[i])[v])
            stats += (mi, du, sp)
            errs += er
        assert tuple(stats) == (0, 0, 0), (name, "missing, duplicate, spurious", stats)
        assert np.median(errs) <= 1e-9 and np.max(errs) <= 100e-9, (name, np.median(errs), np.max(errs))


@pytest.mark.slow
def test_refined_eigenrays_beside_grazing_and_reflections_match_exact_arcs():
    """eigenrays() (Newton on real rays) at receivers 1.5 m below the surface and above the bottom in
    downward-refracting water, where surface-grazing rays and reflections just before the receiver meet."""
    z, c, zs, _ = CASES["downward"]
    env, prof = _env(z, c), ea.Layered(z, c)
    n_steps = steps_for(env, zs, 1000.0, DS_M, np.radians(30.0))
    f = jax.jit(jax.vmap(lambda rr, dd: eigenrays(env, zs, rr, dd, launch_angles_rad=jnp.asarray(FAN_RAD), ds_m=DS_M, n_steps=n_steps,
                                                  n_max=24)))
    r, d = np.array([1000.0, 1000.0]), np.array([1.5, z[-1] - 1.5])
    e = f(jnp.asarray(r), jnp.asarray(d))
    errs = []
    for i in range(2):
        want = ea.eigenrays(prof, zs, r[i], d[i], FAN_RAD[0], FAN_RAD[-1], n_fan=601)
        v = np.asarray(e.valid[i])
        mi, du, sp, er = _match(want, np.asarray(e.delay_s[i])[v], np.asarray(e.n_surface[i])[v], np.asarray(e.n_bottom[i])[v])
        assert (mi, du, sp) == (0, 0, 0), (i, mi, du, sp)
        errs += er
    assert np.max(errs) <= 1e-9
