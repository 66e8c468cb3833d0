"""``acoustix sequence`` and ``acoustix analyse`` as a user runs them (fresh interpreter)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from acoustix.io.wav import write_wav


def test_sequence_text_and_json(cli):
    res = cli("sequence", "mls", "--taps", "4,1", "--seed", "1011")
    assert res.returncode == 0, res.stderr
    assert res.stdout.splitlines()[-1] == "101111000100110"   # by hand: a_{k+4} = a_k ^ a_{k+1}
    res = cli("sequence", "gold", "--taps", "5,2", "--taps2", "5,4,3,2", "--seed", "01110", "--seed2", "10110", "--json")
    info = json.loads(res.stdout)
    assert info["preferred_pair"] is True and info["n_chips"] == 31 and info["period"] == 31
    # thesis literal pair: refused without the flag, reproduced with a warning with it
    res = cli("sequence", "gold", "--taps", "5,2", "--taps2", "5,4,1", "--seed", "01110", "--seed2", "10110")
    assert res.returncode == 2 and "(x+1)^5" in res.stderr and "Traceback" not in res.stderr
    res = cli("sequence", "gold", "--taps", "5,2", "--taps2", "5,4,1", "--seed", "01110", "--seed2", "10110",
              "--allow-non-preferred", "--json", "--n-chips", "8")
    assert res.returncode == 0 and "warning" in res.stderr
    info = json.loads(res.stdout)
    assert info["chips"] == "11000001" and info["period"] == 248   # 01110101 XOR 10110100
    res = cli("sequence", "mls", "--seed", "0000")
    assert res.returncode == 2 and "expected 5 bits" in res.stderr


def _simulate_recording(path, out_rate, *, channels=1, bits=16, seed=0):
    """A noisy recording (+3 dB per sample) written by the simulator: Gold BPSK, three arrivals after an emission offset."""
    import jax

    jax.config.update("jax_enable_x64", True)
    from acoustix.signals import channel, codes, modulation

    chips = codes.gold(n_chips=31)
    x = modulation.modulate(chips, "bpsk", 1e6)
    offset = 0.5e-3
    delays = np.array([1.0e-3, 1.7e-3, 4.2e-3])
    amps = np.array([1.0, -0.6, 0.5])
    n_out = int(10e-3 * out_rate)
    y = np.asarray(channel.synthesize(x, 1e6, delays, amps, n_out=n_out, out_rate_hz=out_rate,
                                      emission_offset_s=offset, method="sinc" if out_rate != 1e6 else "fft"))
    key = jax.random.PRNGKey(seed)
    y = np.asarray(channel.add_noise(key, y, 3.0, channel.reference_power(x, amps)))
    y = y / np.max(np.abs(y)) * 0.9
    data = np.stack([y] + [np.roll(y, 7) * 0.5] * (channels - 1), axis=1)
    write_wav(path, data, out_rate, bits=bits)
    return delays + offset


def test_analyse_simulated_101562_hz(tmp_path, cli):
    rec = tmp_path / "sr1.wav"
    truth = _simulate_recording(rec, 101_562.0)
    out = tmp_path / "an"
    res = cli("analyse", str(rec), "--code", "gold", "--n-chips", "31", "--modulation", "bpsk", "--out", str(out),
              "--threshold-db", "15")
    assert res.returncode == 0, res.stderr
    for name in ("arrivals.json", "spectrum.png", "correlation.png"):
        assert (out / name).is_file()
    info = json.loads((out / "arrivals.json").read_text())
    assert info["file_sample_rate_hz"] == 101562
    found = np.array([a["delay_s"] for a in info["arrivals"]])
    amps = np.array([a["amplitude"] for a in info["arrivals"]])
    strongest = np.sort(found[np.argsort(-amps)[:3]])
    np.testing.assert_allclose(strongest, truth, atol=1.0 / 101_562)   # within one sample


def test_analyse_stereo_24bit_resampled(tmp_path, cli):
    rec = tmp_path / "st.wav"
    truth = _simulate_recording(rec, 1e6, channels=2, bits=24, seed=1)
    cfg = tmp_path / "rx.toml"
    cfg.write_text("[signal]\npfa = 0.01\n")
    res = cli("analyse", str(rec), "--channel", "0", "--sample-rate", "500000", "--n-chips", "31",
              "--config", str(cfg), "--out", str(tmp_path / "o"), "--no-figures")
    assert res.returncode == 0, res.stderr
    info = json.loads((tmp_path / "o" / "arrivals.json").read_text())
    assert info["channels"] == 2 and info["bits"] == 24 and info["analysis_sample_rate_hz"] == 500000
    assert info["threshold_mode"] == "cfar" and info["false_alarm_probability"] == 0.01  # the config's signal.pfa
    found = np.array([a["delay_s"] for a in info["arrivals"]])
    amps = np.array([a["amplitude"] for a in info["arrivals"]])
    np.testing.assert_allclose(np.sort(found[np.argsort(-amps)[:3]]), truth, atol=2e-6)


def test_analyse_bad_files_one_line_errors(tmp_path, cli, cli_here):
    empty = tmp_path / "empty.wav"
    empty.write_bytes(b"")
    notwav = tmp_path / "x.wav"
    notwav.write_text("hello")
    silent = write_wav(tmp_path / "silent.wav", np.zeros(5000), 101562)
    good = write_wav(tmp_path / "g.wav", np.full(5000, 0.1), 101562)
    cut = tmp_path / "cut.wav"
    cut.write_bytes(good.read_bytes()[:4000])
    # the first in a fresh process as a user runs it, the others in this one (same code and message)
    for run, path, msg in [(cli, empty, "empty file"), (cli_here, notwav, "not a WAV file"), (cli_here, silent, "silent"),
                           (cli_here, cut, "truncated")]:
        res = run("analyse", str(path), "--out", str(tmp_path / "o"))
        assert res.returncode == 2, (path, res.stderr)
        lines = res.stderr.strip().splitlines()
        assert len(lines) == 1 and msg in lines[0] and lines[0].startswith("acoustix: error:"), res.stderr


def test_analyse_pfa_flag_overrides_the_config(tmp_path):
    from acoustix.cli.analyse import _signal_settings
    from acoustix.cli.main import build_parser

    cfg = tmp_path / "rx.toml"
    cfg.write_text("[signal]\npfa = 0.01\n")
    parse = build_parser().parse_args
    assert _signal_settings(parse(["analyse", "r.wav", "--config", str(cfg)])).pfa == 0.01
    assert _signal_settings(parse(["analyse", "r.wav", "--config", str(cfg), "--pfa", "0.2"])).pfa == 0.2
    assert _signal_settings(parse(["analyse", "r.wav"])).pfa == 1e-3
