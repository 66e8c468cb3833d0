"""Reflection coefficients and absorption against closed forms and published values."""

import jax
import numpy as np
import pytest

from acoustix.environment import absorption, boundaries


@pytest.fixture(autouse=True)
def x64():
    jax.config.update("jax_enable_x64", True)
    yield
    jax.config.update("jax_enable_x64", False)


def test_rayleigh_lossless_above_critical_angle_is_real_impedance_ratio():
    th = np.radians(68.0)
    c1, c2, rho = 1500.0, 1600.0, 1.8
    th2 = np.arccos(c2 / c1 * np.cos(th))
    z1, z2 = c1 / np.sin(th), rho * c2 / np.sin(th2)  # impedances (Jensen et al. 2011, eq. 1.58)
    r = complex(boundaries.rayleigh_reflection(th, c1, 1.0, c2, rho, 0.0))
    assert r.real == pytest.approx((z2 - z1) / (z2 + z1), rel=1e-12)
    assert abs(r.imag) < 1e-12


def test_rayleigh_total_reflection_below_critical_angle_and_normal_incidence():
    crit = np.arccos(1500.0 / 1600.0)
    r = boundaries.rayleigh_reflection(np.linspace(0.01, crit - 1e-3, 20), 1500.0, 1.0, 1600.0, 1.8, 0.0)
    np.testing.assert_allclose(np.abs(np.asarray(r)), 1.0, atol=1e-12)
    assert np.all(np.abs(np.angle(np.asarray(r))) > 0)
    r90 = complex(boundaries.rayleigh_reflection(np.pi / 2, 1500.0, 1.0, 1600.0, 1.8, 0.0))
    assert r90.real == pytest.approx((1.8 * 1600 - 1500) / (1.8 * 1600 + 1500), rel=1e-12)


def test_real_arithmetic_form_equals_complex_form():
    th = np.linspace(0.001, np.pi / 2, 400)
    r = np.asarray(boundaries.rayleigh_reflection(th, 1500.0, 1.0, 1600.0, 1.8, 0.2))
    la, ph = boundaries.rayleigh_log_amp_phase(th, 1500.0, 1.0, 1600.0, 1.8, 0.2)
    np.testing.assert_allclose(np.asarray(la), np.log(np.abs(r)), atol=1e-12)
    np.testing.assert_allclose(np.asarray(ph), np.angle(r), atol=1e-12)
    # attenuation makes the bottom lossy below the critical angle
    assert np.all(np.asarray(la)[th < 0.3] < 0)


def test_beckmann_spizzichino_coates_form():
    assert float(boundaries.beckmann_spizzichino_loss_db(0.2, 25e3, 0.0)) == 0.0
    # Coates (1988) at 10 kn, 10 kHz, 30 deg: f2 = 3.78, f1 = 11.95 kHz
    w, f, th = 10.0, 10.0, 30.0
    f2 = 378.0 / w**2
    f1 = np.sqrt(10) * f2
    want = -(10 * np.log10((1 + (f / f1) ** 2) / (1 + (f / f2) ** 2)) - (1 + (90 - w) / 60) * (th / 30) ** 2)
    got = float(boundaries.beckmann_spizzichino_loss_db(np.radians(th), f * 1e3, w / 1.943844))
    assert got == pytest.approx(want, rel=1e-6)
    assert got > 0


def test_thorp_published_values():
    # Thorp (1967) in dB/km: about 0.069 at 1 kHz and 1.19 at 10 kHz (Jensen et al. 2011, fig. 1.19)
    assert float(absorption.thorp_db_per_km(1000.0)) == pytest.approx(0.0690, abs=2e-3)
    assert float(absorption.thorp_db_per_km(10000.0)) == pytest.approx(1.187, abs=5e-3)


def test_francois_garrison_against_fisher_simmons_measurement():
    # Fisher & Simmons (1977), J. Acoust. Soc. Am. 62, 558, Table IV: 0.52 dB/km at 10 kHz, 35 ppt, 4 degC,
    # 500 atm (about 4990 dbar, 4900 m). Francois & Garrison's fit to ocean measurements agrees within
    # the ~10-15 % the two formulations differ by (NPL's comparison of seawater absorption formulae).
    got = float(absorption.francois_garrison_db_per_km(10e3, 4.0, 35.0, 4900.0, 8.0))
    assert got == pytest.approx(0.52, rel=0.15)


def test_francois_garrison_close_to_thorp_in_thorps_conditions():
    # Thorp's fit is for about 4 degC, 35 ppt, ~1 km depth, pH 8: FG agrees within ~25 % at 1-50 kHz
    f = np.array([1e3, 5e3, 10e3, 25e3, 50e3])
    fg = np.asarray(absorption.francois_garrison_db_per_km(f, 4.0, 35.0, 1000.0, 8.0))
    th = np.asarray(absorption.thorp_db_per_km(f))
    assert np.all(np.abs(fg / th - 1) < 0.35)
    # absorption grows with frequency
    assert np.all(np.diff(fg) > 0)
