"""Sound-speed formulas against published check values; profiles against independent interpolators."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.interpolate import CubicSpline, PchipInterpolator

from acoustix.environment import ssp
from acoustix.errors import AcoustixError


@pytest.fixture(autouse=True)
def x64():
    jax.config.update("jax_enable_x64", True)
    yield
    jax.config.update("jax_enable_x64", False)


def test_mackenzie_check_value():
    # Mackenzie (1981): 1550.744 m/s at 25 degC, 35 ppt, 1000 m
    assert float(ssp.mackenzie1981(25.0, 35.0, 1000.0)) == pytest.approx(1550.744, abs=1e-3)


def test_unesco_wong_zhu_reproduces_unesco_check_value():
    # Fofonoff & Millard (1983): 1731.995 m/s at S=40, T68=40 degC, P=1000 bar; Wong & Zhu (1995) refit
    # the coefficients so the same value comes out at T90 = T68 / 1.00024.
    assert float(ssp.unesco_chen_millero(40.0 / 1.00024, 40.0, 1000.0)) == pytest.approx(1731.995, abs=0.02)
    # pure water at 0 degC, 0 bar: C00
    assert float(ssp.unesco_chen_millero(0.0, 0.0, 0.0)) == pytest.approx(1402.388, abs=1e-9)


def test_medwin_uses_corrected_salinity_term_and_agrees_with_mackenzie():
    # (1.34 - 0.01 T)(S - 35): at T = 10, one ppt more salt adds 1.24 m/s (the thesis's printed
    # "(1 - 34 - 0.01T)" would subtract 33.1 m/s)
    d = float(ssp.medwin1975(10.0, 36.0, 0.0) - ssp.medwin1975(10.0, 35.0, 0.0))
    assert d == pytest.approx(1.24, abs=1e-12)
    t, s, z = np.meshgrid([2.0, 10.0, 20.0, 30.0], [30.0, 35.0, 40.0], [0.0, 300.0, 1000.0])
    diff = np.asarray(ssp.medwin1975(t, s, z) - ssp.mackenzie1981(t, s, z))
    assert np.abs(diff).max() < 1.0  # Medwin (1975) quotes about 0.2 m/s typical accuracy


def test_pressure_from_depth_leroy_parthiot():
    # about 1 bar per 10 m (plus compressibility)
    p = float(ssp.depth_to_pressure_bar(1000.0, 45.0))
    assert 100.0 < p < 102.0


@pytest.mark.parametrize("kind, ref", [("pchip", PchipInterpolator), ("spline", lambda x, y: CubicSpline(x, y, bc_type="natural")),
                                       ("c-linear", None)])
def test_table_interpolation_matches_scipy(kind, ref):
    z = np.array([0.0, 30.0, 45.0, 100.0, 210.0, 400.0])
    c = np.array([1520.0, 1518.0, 1500.0, 1495.0, 1497.0, 1505.0])
    prof = ssp.tabulated(z, c, kind)
    zq = np.linspace(0.0, 400.0, 2001)
    cq, czq, _ = ssp.evaluate(prof, jnp.asarray(zq))
    want = np.interp(zq, z, c) if ref is None else ref(z, c)(zq)
    np.testing.assert_allclose(np.asarray(cq), want, atol=1e-9)
    if ref is not None:
        np.testing.assert_allclose(np.asarray(czq), ref(z, c).derivative()(zq), atol=1e-9)


def test_munk_profile_minimum_on_axis_and_derivatives():
    prof = ssp.munk()
    z = jnp.linspace(0.0, 5000.0, 501)
    c, cz, czz = ssp.evaluate(prof, z)
    assert float(z[jnp.argmin(c)]) == pytest.approx(1300.0, abs=10.0)
    assert float(ssp.sound_speed(prof, 1300.0)) == pytest.approx(1500.0, abs=1e-9)
    num = jax.vmap(jax.grad(lambda zz: ssp.sound_speed(prof, zz)))(z)
    np.testing.assert_allclose(np.asarray(cz), np.asarray(num), rtol=1e-10, atol=1e-12)


def test_bad_tables_are_rejected():
    with pytest.raises(AcoustixError, match="increase"):
        ssp.tabulated([0.0, 10.0, 5.0], [1500.0, 1500.0, 1500.0])
    with pytest.raises(AcoustixError, match="interpolation"):
        ssp.tabulated([0.0, 10.0], [1500.0, 1500.0], "quintic")


def test_mackenzie_published_check_value():
    # MBARI's Mackenzie (1981) routine documents the check value 1718.774 m/s at S = 40, T = 40 degC, D = 10 km
    assert float(ssp.mackenzie1981(40.0, 40.0, 10000.0)) == pytest.approx(1718.774, abs=0.01)


def test_medwin_against_teos10_published_examples():
    # TEOS-10 gsw_sound_speed documents six profile points (SA g/kg, CT degC, p dbar -> c m/s). Medwin
    # (1975) quotes about 0.2-0.5 m/s accuracy in its range (0-1000 m): converting approximately
    # (practical salinity SP = SA * 35 / 35.16504, in-situ temperature ~ CT near the surface, depth ~ p),
    # the corrected formula lands within 0.5 m/s at every point; the thesis's misprinted salinity term
    # would be ~30 m/s off wherever S != 35.
    sa = np.array([34.7118, 34.8915, 35.0256, 34.8472, 34.7366, 34.7324])
    ct = np.array([28.7856, 28.4329, 22.8103, 10.2600, 6.8863, 4.4036])
    p = np.array([10.0, 50.0, 125.0, 250.0, 600.0, 1000.0])
    teos = np.array([1542.420534932182, 1542.561816671942, 1530.847504375638, 1494.624012692069, 1487.691791461714,
                     1484.329368325987])
    got = np.asarray(ssp.medwin1975(ct, sa * 35.0 / 35.16504, p))
    assert np.max(np.abs(got - teos)) < 0.5
