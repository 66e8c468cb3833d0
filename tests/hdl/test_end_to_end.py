"""End to end: the HDL transmitter's own output through acoustix's receiver chain.

The top-level design is simulated (Icarus, or Verilator when Icarus is absent), configured over its
UART for a Gold code with BPSK (100 us chips at the board's 3.3 MHz) and its output pin captured
cycle by cycle. That pin waveform is then: sampled at the thesis's 101,562 Hz
(acoustix.signals.hardware.sample_levels), sent through acoustix's multipath channel
(acoustix.signals.channel.synthesize, eq. 6.1) with the eigenrays of the thesis geometry
(acoustix.rays.image.image_arrivals: transmitter at 65 m in 100 m of isovelocity water), noise added,
and correlated with the receiver's *ideal* sinusoidal template (acoustix.signals.modulation); the
detected peaks (acoustix.signals.receiver.detect) must sit at the eigenray delays, and the gradient
localiser, told neither the position nor the emission time, must put the receiver back where it is.
"""

import numpy as np
import pytest

from tests.hdl.sim import Build, icarus_status, rtl_sources, verilator_status

SAMPLE_RATE_HZ = 101_562.0
CLOCK_HZ = 3_300_000
SYMBOL_CYCLES = 330          # 100 us
SEEDS = ("1000000", "0101101")
WATER_DEPTH_M, SOURCE_DEPTH_M, SOUND_SPEED_M_S = 100.0, 65.0, 1500.0
RECEIVER = (150.0, 30.0)     # (range, depth) m, inside the thesis's box (50..200 m, 10..90 m)


@pytest.fixture(scope="module")
def hdl_pin(tmp_path_factory):
    sim = "icarus" if icarus_status() is None else ("verilator" if verilator_status() is None else None)
    if sim is None:
        pytest.skip(icarus_status())
    d = tmp_path_factory.mktemp(f"e2e_{sim}")
    build = Build(sim, "top_iceblink40", rtl_sources(), d / "build")
    out = d / "pin.npy"
    build.run("tb_end_to_end", config={"out": str(out), "seed_a": SEEDS[0], "seed_b": SEEDS[1],
                                       "symbol_cycles": SYMBOL_CYCLES})
    return np.load(out)


@pytest.mark.hdl
def test_hdl_waveform_is_the_model(hdl_pin):
    from acoustix.signals import codes, hardware

    t1, t2 = codes.PREFERRED_PAIRS[7]
    chips = codes.gold(t1, t2, *SEEDS)
    assert np.array_equal(hdl_pin, hardware.hardware_waveform(chips, "bpsk", clock_hz=CLOCK_HZ,
                                                              symbol_cycles=SYMBOL_CYCLES))


@pytest.mark.hdl
def test_hdl_output_through_channel_gives_the_eigenray_delays(hdl_pin):
    import jax
    import jax.numpy as jnp

    from acoustix.rays.image import image_arrivals
    from acoustix.signals import channel, codes, hardware, modulation, receiver

    # The pin (0/1 per clock cycle) as the sampled +-1 transmit signal.
    x = hardware.sample_levels(hdl_pin, CLOCK_HZ, SAMPLE_RATE_HZ, method="average")
    t1, t2 = codes.PREFERRED_PAIRS[7]
    chips = codes.gold(t1, t2, *SEEDS)
    template = modulation.modulate(chips, "bpsk", SAMPLE_RATE_HZ, form="ideal")

    rays = image_arrivals(SOURCE_DEPTH_M, RECEIVER[0], RECEIVER[1], WATER_DEPTH_M, SOUND_SPEED_M_S, max_bounces=2)
    delay_s = np.asarray(rays.delay_s)
    # Amplitudes only shape the test signal (delays are what is checked): spherical spreading, -1 per
    # surface reflection (pressure release), 0.5 per bottom reflection.
    amplitude = (-1.0) ** np.asarray(rays.n_surface) * 0.5 ** np.asarray(rays.n_bottom) \
        / np.asarray(rays.path_length_m) * float(np.min(rays.path_length_m))
    # Record from 5 ms before the first arrival (an emission offset the receiver does not know).
    offset_s = 5e-3
    n_out = int((delay_s.max() + offset_s) * SAMPLE_RATE_HZ) + x.size + 200
    y = channel.synthesize(jnp.asarray(x), SAMPLE_RATE_HZ, jnp.asarray(delay_s), jnp.asarray(amplitude),
                           n_out=n_out, emission_offset_s=offset_s)
    power = channel.reference_power(jnp.asarray(x), jnp.asarray(amplitude))
    y = channel.add_noise(jax.random.PRNGKey(0), y, snr_db=0.0, signal_power=power)

    peaks = receiver.detect(y, jnp.asarray(template), detector="correlation", threshold_db=12.0,
                            min_separation=60, max_peaks=8)
    valid = np.asarray(peaks.valid)
    index, amp = np.asarray(peaks.index)[valid], np.asarray(peaks.amplitude)[valid]
    strongest = np.sort(index[np.argsort(amp)[::-1][: delay_s.size]])
    # Integrate-and-dump sampling averages [t_m, t_m + 1/fs): the samples lead the pin by half a
    # sample, which the delays inherit.
    found_s = strongest / SAMPLE_RATE_HZ - offset_s + 0.5 / SAMPLE_RATE_HZ
    want_s = np.sort(delay_s)
    # Every eigenray found, within one sample (9.8 us, 1.5 cm of path) of its exact delay.
    assert found_s.size == want_s.size, (found_s, want_s)
    print("delay errors (us):", np.round((found_s - want_s) * 1e6, 2))
    np.testing.assert_allclose(found_s, want_s, atol=1.0 / SAMPLE_RATE_HZ)

    # Position fix from the peak times alone (since the recording's start: the emission time is
    # unknown to the receiver), over the thesis's box with the exact image delay model.
    from acoustix.localisation.gradient import GradientSettings, localise_one_jit, search_box
    from acoustix.localisation.models import ImageDelayModel

    model = ImageDelayModel(jnp.asarray(SOURCE_DEPTH_M), jnp.asarray(WATER_DEPTH_M), jnp.asarray(SOUND_SPEED_M_S), max_bounces=2)
    # one-sample timing: a uniform error of one sample has a std of 1 / (fs sqrt 12)
    st = GradientSettings(sigma_s=1.0 / (SAMPLE_RATE_HZ * np.sqrt(12.0)), unsynchronised=True)
    raw_s = strongest / SAMPLE_RATE_HZ + 0.5 / SAMPLE_RATE_HZ
    fix = localise_one_jit(model, search_box((50.0, 200.0), (10.0, 90.0)), st, jnp.asarray(raw_s), jnp.ones(raw_s.size, bool))
    assert bool(fix.converged)
    err_m = np.hypot(float(fix.range_m[0]) - RECEIVER[0], float(fix.depth_m[0]) - RECEIVER[1])
    print(f"position error {err_m:.3f} m, emission time {float(fix.emission_s[0]) * 1e3:.4f} ms")
    # a sample of delay is 1.5 cm of path; with the emission time estimated too, a few of those
    assert err_m < 0.1
    assert abs(float(fix.emission_s[0]) - offset_s) < 2.0 / SAMPLE_RATE_HZ
