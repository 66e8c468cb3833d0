"""WAV reading against files written byte by byte (struct) and by the standard library's wave module."""

from __future__ import annotations

import struct
import wave

import numpy as np
import pytest

from acoustix.errors import AcoustixError
from acoustix.io import wav


def test_stdlib_wave_16bit_stereo(tmp_path):
    # Written by Python's own wave module (an independent writer).
    data = np.array([[0, 1000], [-32768, 32767], [123, -456]], dtype="<i2")
    p = tmp_path / "s.wav"
    with wave.open(str(p), "wb") as w:
        w.setnchannels(2)
        w.setsampwidth(2)
        w.setframerate(101562)
        w.writeframes(data.tobytes())
    r = wav.read_wav(p)
    assert r.sample_rate_hz == 101562 and r.n_channels == 2 and r.bits == 16
    np.testing.assert_array_equal(r.samples, data / 32768.0)


def test_24bit_by_hand(tmp_path):
    # three samples: +1 (0x000001), -1 (0xFFFFFF), min (0x800000), little-endian
    payload = bytes([1, 0, 0, 0xFF, 0xFF, 0xFF, 0, 0, 0x80])
    fmt = struct.pack("<HHIIHH", 1, 1, 48000, 48000 * 3, 3, 24)
    body = b"WAVE" + b"fmt " + struct.pack("<I", 16) + fmt + b"data" + struct.pack("<I", 9) + payload + b"\x00"
    p = tmp_path / "h.wav"
    p.write_bytes(b"RIFF" + struct.pack("<I", len(body)) + body)
    r = wav.read_wav(p)
    np.testing.assert_array_equal(r.samples[:, 0], np.array([1, -1, -(2**23)]) / 2.0**23)


@pytest.mark.parametrize("bits,encoding,extensible", [(16, "pcm", False), (24, "pcm", False), (32, "pcm", True),
                                                      (8, "pcm", False), (32, "float", False), (64, "float", True)])
def test_round_trip_multichannel(tmp_path, bits, encoding, extensible):
    rng = np.random.default_rng(bits)
    x = rng.uniform(-0.9, 0.9, (500, 3))
    p = wav.write_wav(tmp_path / "r.wav", x, 101562, bits=bits, encoding=encoding, extensible=extensible)
    r = wav.read_wav(p)
    assert r.samples.shape == (500, 3) and r.sample_rate_hz == 101562
    tol = 0 if encoding == "float" and bits == 64 else (1e-7 if encoding == "float" else 1.0 / 2 ** (bits - 1))
    np.testing.assert_allclose(r.samples, x, atol=tol)


def test_errors(tmp_path):
    empty = tmp_path / "empty.wav"
    empty.write_bytes(b"")
    with pytest.raises(AcoustixError, match="empty.wav: empty file"):
        wav.read_wav(empty)
    text = tmp_path / "notes.wav"
    text.write_text("this is not audio at all")
    with pytest.raises(AcoustixError, match="not a WAV file"):
        wav.read_wav(text)
    good = wav.write_wav(tmp_path / "g.wav", np.full(1000, 0.5), 48000)
    cut = tmp_path / "cut.wav"
    cut.write_bytes(good.read_bytes()[:1200])
    with pytest.raises(AcoustixError, match="truncated"):
        wav.read_wav(cut)
    head = tmp_path / "head.wav"
    head.write_bytes(good.read_bytes()[:30])
    with pytest.raises(AcoustixError, match="truncated|no data"):
        wav.read_wav(head)
    silent = wav.write_wav(tmp_path / "silent.wav", np.zeros(100), 48000)
    with pytest.raises(AcoustixError, match="silent"):
        wav.read_wav(silent)
    with pytest.raises(AcoustixError, match="no such file"):
        wav.read_wav(tmp_path / "missing.wav")
    with pytest.raises(AcoustixError, match="exceed"):
        wav.write_wav(tmp_path / "loud.wav", np.array([2.0]), 48000)


def test_resample_exact_grid_band_limited():
    fs_in, fs_out = 101_562.0, 1_000_000.0
    n = 3000
    t = np.arange(n) / fs_in
    g = lambda t: np.exp(-0.5 * ((t - 0.0145) / 0.002) ** 2) * np.sin(2 * np.pi * 25e3 * t)
    y = wav.resample(g(t), fs_in, fs_out)
    assert y.size == int(np.ceil(n * fs_out / fs_in))
    tt = np.arange(y.size) / fs_out
    np.testing.assert_allclose(y, g(tt), atol=1e-6)
    back = wav.resample(y, fs_out, fs_in)
    np.testing.assert_allclose(back[:n], g(t), atol=1e-6)


@pytest.mark.parametrize("dtype,scale", [("<i2", 2.0**15), ("<i4", 2.0**31), ("<f4", 1.0), ("<f8", 1.0)])
def test_files_written_by_scipy(tmp_path, dtype, scale):
    # scipy.io.wavfile.write is an independent writer; integers decode to stored / 2^(bits-1)
    from scipy.io import wavfile

    rng = np.random.default_rng(3)
    x = rng.uniform(-0.9, 0.9, (700, 2))
    stored = (x * scale).astype(dtype) if scale != 1.0 else x.astype(dtype)
    p = tmp_path / "s.wav"
    wavfile.write(p, 101562, stored)
    r = wav.read_wav(p)
    assert r.sample_rate_hz == 101562 and r.samples.shape == (700, 2)
    assert r.encoding == ("float" if dtype[1] == "f" else "pcm") and r.bits == 8 * np.dtype(dtype).itemsize
    np.testing.assert_array_equal(r.samples, stored.astype(np.float64) / scale)
    # block reads at the data offset give the same samples, per channel and as the channel mean
    rd = wav.open_wav(p)
    assert rd.offset is not None and rd.n_frames == 700
    np.testing.assert_array_equal(rd.read(100, 350, 1), r.samples[100:350, 1])
    np.testing.assert_array_equal(rd.read(650, 900, "mean"), r.samples[650:, :].mean(axis=1))
    with pytest.raises(AcoustixError, match="2 channel"):
        rd.read(0, 10, 5)
