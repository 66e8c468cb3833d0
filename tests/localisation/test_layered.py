"""The closed-form eigenray model of C-linear water over a flat bottom (acoustix.localisation.layered)
against independent truth: the image method (isovelocity), the closed-form travel time of a linear
gradient (direct path, its gradient and Hessian), and Bellhop's arrivals for the shared
shallow-downward case."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from acoustix.environment import make_environment, ssp
from acoustix.localisation.layered import LayeredDelayModel, layered_applies, layered_delay_model, layered_eigenrays, layered_profile


def _env(depths, speeds, bottom_m):
    return make_environment(ssp.tabulated(np.asarray(depths, float), np.asarray(speeds, float), "c-linear"), bottom_m)


@jax.jit
def _eigenrays(model, r, z):
    return jax.vmap(lambda a, b: layered_eigenrays(model, a, b))(r, z)


def _linear_tau(r, zs, z, c0, g):
    """Travel time of the direct path in c = c0 + g z: arccosh(1 + g^2 d^2 / (2 c(zs) c(z))) / |g|."""
    c1, c2 = c0 + g * zs, c0 + g * z
    return np.arccosh(1.0 + g * g * (r * r + (z - zs) ** 2) / (2.0 * c1 * c2)) / abs(g)


def test_isovelocity_layer_is_the_image_method():
    """g = 0 in every layer (three layers of 1500 m/s): every path with at most two reflections, each
    delay and slowness as the image method's straight lines."""
    from acoustix.rays.image import image_arrivals

    zs, depth = 30.0, 100.0
    model = layered_delay_model(_env([0.0, 40.0, 71.0, 100.0], [1500.0] * 4, depth), zs, span_rad=math.radians(89.0), max_bounces=2)
    pts = np.array([[37.0, 61.0], [480.0, 12.5], [1500.0, 90.0], [12.0, 30.5], [250.0, 29.0]])
    e = jax.device_get(_eigenrays(model, jnp.asarray(pts[:, 0]), jnp.asarray(pts[:, 1])))
    for i, (r, z) in enumerate(pts):
        img = image_arrivals(zs, r, z, depth, 1500.0, max_bounces=2)
        want = np.sort(np.asarray(img.delay_s))
        got = np.sort(e["delay_s"][i][e["valid"][i]])
        assert got.shape == want.shape == (5,)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-11)
        # the slowness of each path: (r, z - z_image) / (c L), the unit vector from its image over c
        ok = e["valid"][i]
        slow = np.hypot(e["xi"][i][ok], e["zeta"][i][ok])
        np.testing.assert_allclose(slow, 1.0 / 1500.0, rtol=1e-12)


def test_linear_gradient_direct_path_and_its_field():
    """c = 1520 - 0.3 z (the shallow-downward profile) split into three layers at arbitrary depths:
    the direct path (one going down, one launched up that turns above the source) has the closed-form
    travel time; its slowness and second derivatives are those of the closed form (finite
    differences)."""
    c0, g, zs = 1520.0, -0.3, 20.0
    nodes = np.array([0.0, 17.3, 58.1, 100.0])
    env = _env(nodes, c0 + g * nodes, 100.0)
    assert layered_applies(env)
    zn, cn = layered_profile(env)
    np.testing.assert_allclose(zn, nodes)
    model = layered_delay_model(env, zs, span_rad=math.radians(89.0), max_bounces=2)
    assert isinstance(model, LayeredDelayModel)
    pts = np.array([[1000.0, 40.0], [37.0, 61.0], [1733.1, 12.4], [290.0, 8.0], [1210.9, 93.0]])
    e = jax.device_get(_eigenrays(model, jnp.asarray(pts[:, 0]), jnp.asarray(pts[:, 1])))
    tau = lambda r, z: _linear_tau(r, zs, z, c0, g)  # noqa: E731
    zc = -c0 / g  # the rays are arcs of circles centred at the depth where c would be 0
    for i, (r, z) in enumerate(pts):
        direct = e["valid"][i] & (e["n_surface"][i] == 0) & (e["n_bottom"][i] == 0)
        # the direct path's arc: centre (xc, zc) equidistant from the source and the receiver; its
        # shallowest point is zc - radius where the centre lies between them: above the surface, the
        # direct path does not exist (1733.1 m, 12.4 m)
        xc = (r * r + (zc - z) ** 2 - (zc - zs) ** 2) / (2.0 * r)
        top = zc - math.hypot(xc, zc - zs) if 0.0 < xc < r else min(zs, z)
        if top < 0.0:
            assert direct.sum() == 0
            continue
        assert direct.sum() == 1
        k = int(np.nonzero(direct)[0][0])
        assert abs(e["delay_s"][i][k] - tau(r, z)) < 1e-12
        h = 1e-3
        # (the central differences' own error is ~1e-11 s/m here)
        assert abs(e["xi"][i][k] - (tau(r + h, z) - tau(r - h, z)) / (2 * h)) < 1e-10
        assert abs(e["zeta"][i][k] - (tau(r, z + h) - tau(r, z - h)) / (2 * h)) < 1e-10
        h = 0.5
        t_rr = (tau(r + h, z) - 2 * tau(r, z) + tau(r - h, z)) / h**2
        t_zz = (tau(r, z + h) - 2 * tau(r, z) + tau(r, z - h)) / h**2
        t_rz = (tau(r + h, z + h) - tau(r - h, z + h) - tau(r + h, z - h) + tau(r - h, z - h)) / (4 * h * h)
        for name, want in (("t_rr", t_rr), ("t_rz", t_rz), ("t_zz", t_zz)):
            assert abs(e[name][i][k] - want) < 1e-4 * np.max(np.abs([t_rr, t_rz, t_zz])) + 1e-12, name
    # the point (1000 m, 40 m): the direct path is launched upward (-4.52 deg) and turns above the source
    k = int(np.nonzero(e["valid"][0] & (e["n_surface"][0] == 0) & (e["n_bottom"][0] == 0))[0][0])
    assert -4.6 < math.degrees(e["launch_rad"][0][k]) < -4.4


def test_shallow_downward_matches_bellhop():
    """Every receiver of Bellhop's shallow-downward run (sdown_A_2001_step1.env): each of our paths
    (at most two reflections) has a Bellhop arrival of its signature within 0.6 us (no surface
    reflection) or 3 us (surface-reflected, launched more than 1 degree from the surface-grazing
    angle: Bellhop's beams near grazing are off by tens of us, see the test body)."""
    from acoustix.io.bellhop import read_env
    from tests.conftest import load_reference, reference_dir

    rx = load_reference("shallow_downward_step1m.json.gz")["receivers"]
    case = read_env(reference_dir() / "bellhop" / "sdown_A_2001_step1.env")
    zn, cn = layered_profile(case.environment)
    np.testing.assert_allclose(zn, [0.0, 100.0])
    np.testing.assert_allclose(cn, [1520.0, 1490.0])
    # the same c(z) as three layers (the other tests' program shapes: one compiled program for the file)
    nodes = np.array([0.0, 31.0, 64.5, 100.0])
    model = layered_delay_model(_env(nodes, np.interp(nodes, zn, cn), 100.0), float(case.source_depths_m[0]),
                                span_rad=math.radians(89.0), max_bounces=2)
    rng, dep = np.array([r["range_m"] for r in rx]), np.array([r["depth_m"] for r in rx])
    n_pad = -len(rx) % 5
    rng, dep = np.concatenate([rng, np.full(n_pad, rng[-1])]), np.concatenate([dep, np.full(n_pad, dep[-1])])
    parts = [jax.device_get(_eigenrays(model, jnp.asarray(a), jnp.asarray(b))) for a, b in zip(rng.reshape(-1, 5), dep.reshape(-1, 5))]
    e = {k: np.concatenate([p[k] for p in parts])[: len(rx)] for k in parts[0]}
    grazing = math.degrees(math.acos((1520.0 - 0.3 * 20.0) / 1520.0))
    n_checked = 0
    for i, r in enumerate(rx):
        for j in np.nonzero(e["valid"][i])[0]:
            sig = (int(e["n_surface"][i][j]), int(e["n_bottom"][i][j]))
            if sig[0] > 0 and abs(abs(math.degrees(e["launch_rad"][i][j])) - grazing) <= 1.0:
                continue
            theirs = [a["delay_s"] for a in r["arrivals"] if (a["n_top_bounces"], a["n_bot_bounces"]) == sig]
            if not theirs:
                continue
            miss = min(abs(t - e["delay_s"][i][j]) for t in theirs)
            assert miss < (0.6e-6 if sig[0] == 0 else 3e-6), (r["range_m"], r["depth_m"], sig, miss)
            n_checked += 1
    assert n_checked > 1000


def test_rejects_what_it_does_not_describe():
    env = make_environment(ssp.tabulated(np.array([0.0, 50.0, 100.0]), np.array([1500.0, 1490.0, 1510.0]), "pchip"), 100.0)
    assert not layered_applies(env)
    with pytest.raises(ValueError, match="c-linear"):
        layered_profile(env)
    with pytest.raises(ValueError, match="source depth"):
        layered_delay_model(_env([0.0, 100.0], [1500.0, 1490.0], 100.0), 120.0, span_rad=1.0)


def _ode_shot(zn, cn, zs, theta, range_m):
    """An independent check: the ray launched at ``theta`` (positive down) integrated by scipy
    (DOP853) in arc length through the layers (c linear in each; a new integration at each node,
    ``zeta`` flipped at the surface and the bottom; steps of at most 2 m, so that the short excursion
    of a ray grazing past a sound-speed maximum is not stepped over) to ``range_m``. Returns (depth, time, surface
    reflections, bottom reflections) there."""
    from scipy.integrate import solve_ivp

    c_s = np.interp(zs, zn, cn)
    p = math.cos(theta) / c_s
    y = np.array([0.0, zs, math.sin(theta) / c_s, 0.0])  # range, depth, zeta, time
    n_s = n_b = 0
    for _ in range(400):
        down = y[2] > 0 or (y[2] == 0 and y[1] <= zn[0])
        k = int(np.clip(np.searchsorted(zn, y[1], side="right" if down else "left") - 1, 0, len(zn) - 2))
        a, b = zn[k], zn[k + 1]
        g = (cn[k + 1] - cn[k]) / (b - a)

        def rhs(_, v):
            c = cn[k] + g * (v[1] - a)
            return [c * p, c * v[2], -g / (c * c), 1.0 / c]

        top = lambda _, v: v[1] - a  # noqa: E731
        bot = lambda _, v: v[1] - b  # noqa: E731
        far = lambda _, v: v[0] - range_m  # noqa: E731
        for ev, d in ((top, -1), (bot, 1), (far, 1)):
            ev.terminal, ev.direction = True, d
        sol = solve_ivp(rhs, (0.0, 1e6), y, method="DOP853", rtol=1e-12, atol=1e-12, events=(top, bot, far), max_step=2.0)
        hit = [len(t) > 0 for t in sol.t_events]
        y = sol.y[:, -1].copy()
        if hit[2]:
            return y[1], y[3], n_s, n_b
        if hit[0] and k == 0:
            y[1], y[2], n_s = zn[0], -y[2], n_s + 1
        elif hit[1] and k == len(zn) - 2:
            y[1], y[2], n_b = zn[-1], -y[2], n_b + 1
        elif hit[0]:
            y[1] = a - 1e-12
        elif hit[1]:
            y[1] = b + 1e-12
    raise AssertionError("no range reached")


def test_multilayer_duct_paths_are_rays():
    """Three C-linear layers with a sound-speed maximum at 30 m (a surface duct around the source at
    25 m: rays that turn below it and rays that pass it) and a deep minimum: every eigenray of the
    model, integrated from its launch angle by an independent ODE solver, arrives at the receiver
    (1 mm) at its delay (1e-9 s) with its reflections. (experiments/heldout_layered.py also checks
    that the ray tracer finds no other path.)"""
    zn = np.array([0.0, 30.0, 70.0, 100.0])
    cn = np.array([1500.0, 1505.0, 1490.0, 1496.0])
    zs = 25.0
    model = layered_delay_model(_env(zn, cn, 100.0), zs, span_rad=math.radians(89.0), max_bounces=2)
    pts = np.array([[1799.6, 45.1], [1562.6, 50.4], [420.0, 10.0], [95.0, 88.0], [1210.9, 27.0]])
    e = jax.device_get(_eigenrays(model, jnp.asarray(pts[:, 0]), jnp.asarray(pts[:, 1])))
    n = 0
    for i, (r, z) in enumerate(pts):
        for j in np.nonzero(e["valid"][i])[0]:
            depth, t, n_s, n_b = _ode_shot(zn, cn, zs, float(e["launch_rad"][i][j]), r)
            assert abs(depth - z) < 1e-3 and abs(t - e["delay_s"][i][j]) < 1e-9, (r, z, j, depth, t, e["delay_s"][i][j])
            assert (n_s, n_b) == (e["n_surface"][i][j], e["n_bottom"][i][j])
            n += 1
    assert n >= 15
