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


def _riff24(samples: np.ndarray, rate: int, big_endian: bool = False, extra_chunk: bool = True) -> bytes:
    """A 24-bit PCM file byte by byte (independent of the writer under test): int samples [n, ch]."""
    n, ch = samples.shape
    u = (samples.astype(np.int64) & 0xFFFFFF).astype(np.uint32).reshape(-1)
    b = np.stack([u & 0xFF, (u >> 8) & 0xFF, (u >> 16) & 0xFF], axis=1).astype(np.uint8)
    payload = (b[:, ::-1] if big_endian else b).tobytes()
    e = ">" if big_endian else "<"
    fmt = struct.pack(e + "HHIIHH", 1, ch, rate, rate * 3 * ch, 3 * ch, 24)
    body = b"WAVE" + b"fmt " + struct.pack(e + "I", 16) + fmt
    if extra_chunk:  # an odd-sized chunk before the data (padded to an even length)
        body += b"LIST" + struct.pack(e + "I", 5) + b"abcde\x00"
    body += b"data" + struct.pack(e + "I", len(payload)) + payload + (b"\x00" if len(payload) & 1 else b"")
    return (b"RIFX" if big_endian else b"RIFF") + struct.pack(e + "I", len(body)) + body


@pytest.mark.parametrize("big_endian", [False, True])
def test_24bit_read_in_blocks(tmp_path, big_endian):
    rng = np.random.default_rng(4)
    ints = rng.integers(-(2**23), 2**23, (1001, 2))
    ints[0] = [2**23 - 1, -(2**23)]
    p = tmp_path / "b.wav"
    p.write_bytes(_riff24(ints, 101562, big_endian))
    rd = wav.open_wav(p)
    assert (rd.bits, rd.n_frames, rd.n_channels, rd.sample_rate_hz) == (24, 1001, 2, 101562)
    want = ints / 2.0**23
    np.testing.assert_array_equal(wav.read_wav(p).samples, want)
    got = np.concatenate([rd.read(a, a + 300, 1) for a in range(0, 1001, 300)])
    np.testing.assert_array_equal(got, want[:, 1])
    np.testing.assert_array_equal(rd.read(990, 2000, "mean"), want[990:].mean(axis=1))
    if not big_endian:  # scipy decodes the same file whole: the same samples
        from scipy.io import wavfile

        np.testing.assert_array_equal(wavfile.read(p)[1] / 2.0**31, want)
    cut = tmp_path / "cut.wav"
    cut.write_bytes(p.read_bytes()[:-30])
    with pytest.raises(AcoustixError, match="truncated"):
        wav.open_wav(cut)


@pytest.mark.parametrize("fs,to_hz", [(101_562.0, 1_000_000.0), (101_562.0, 96_000.0), (101_562.0, 203_124.0)])
def test_resampling_reader_against_sampled_sinusoids(fs, to_hz):
    # in-band sinusoids sampled at the new rate are the truth; reading in blocks changes nothing
    # (the ratios: 500000/50781 and 16000/16927 interpolate the kernel table, 2/1 uses its exact phases)
    n = 20_000
    comps = [(5e3, 0.3), (21e3, 1.0), (33e3, 2.0)]  # below 0.4 x the lower rate
    g = lambda t: sum(np.cos(2 * np.pi * f * t + ph) for f, ph in comps)  # noqa: E731
    x = g(np.arange(n) / fs)
    calls = []

    def read(a, b):
        calls.append(b - a)
        return x[a:b]

    rd, n_out = wav.resampling_reader(read, n, fs, to_hz)
    assert n_out == int(np.ceil(n * to_hz / fs))
    y = rd(0, n_out)
    t = np.arange(n_out) / to_hz
    inner = (t > 2e-3) & (t < n / fs - 2e-3)  # away from the zeros outside the recording
    np.testing.assert_allclose(y[inner], g(t[inner]), atol=3e-4)
    pieces = np.concatenate([rd(a, a + 5003) for a in range(0, n_out, 5003)])
    np.testing.assert_array_equal(pieces, y)
    assert max(calls) < n  # never the whole input at once
    assert rd(n_out - 3, n_out + 10).size == 3
