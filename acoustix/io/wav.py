"""WAV files: read recordings (thesis ch. 8, the SR-1 hydrophone at 101 562 Hz) and write simulated ones.

Reading goes through ``scipy.io.wavfile`` (RIFF, RIFX and RF64; PCM integer 8/16/24/32/64-bit,
IEEE float 32/64-bit, WAVE_FORMAT_EXTENSIBLE; mono or multichannel). Opening a file parses its header
only (24-bit files, which scipy cannot memory-map, are located by walking their RIFF chunks), so
opening a long recording costs no memory. Samples come back as
float64 in [-1, 1) for integers (divided by 2^(bits-1); 8-bit is unsigned with offset 128) and as
stored for floats. Every malformed input is an :class:`~acoustix.errors.AcoustixError` naming the
file: empty, not RIFF/WAVE, no ``fmt``/``data`` chunk, truncated data, unsupported encoding, silent,
NaN/infinite samples.

:func:`read_wav` decodes a whole file; :func:`open_wav` returns a :class:`WavReader` whose
:meth:`WavReader.read` decodes one block of frames at a time from the file (plain reads at the data
offset, so the memory in use is one block whatever the file's length).

Resampling to the template's rate is band-limited: :func:`resample` (Fourier interpolation onto the
exact new grid) for a signal in memory, :func:`resampling_reader` (Kaiser-windowed sinc interpolation)
for a recording read block by block.
"""

from __future__ import annotations

import struct
import warnings
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import numpy as np

from acoustix.errors import AcoustixError
from acoustix.validation import read_errors

__all__ = ["Wav", "WavReader", "open_wav", "read_wav", "write_wav", "select_channel", "resample", "resampling_reader"]

_PCM = 1
_FLOAT = 3
_EXTENSIBLE = 0xFFFE


@dataclass(frozen=True)
class Wav:
    """A decoded WAV file. ``samples`` [n_frames, n_channels] float64."""

    samples: np.ndarray
    sample_rate_hz: float
    bits: int
    encoding: str  # "pcm" or "float"

    @property
    def n_channels(self) -> int:
        return self.samples.shape[1]

    @property
    def duration_s(self) -> float:
        return self.samples.shape[0] / self.sample_rate_hz


@dataclass(frozen=True)
class WavReader:
    """An opened WAV file, decoded block by block (see :func:`open_wav`).

    ``dtype`` is the decoded sample type (e.g. ``<i2``; 24-bit samples decode to ``int32`` shifted left
    by 8, as scipy returns them); ``offset`` the byte offset of the first frame; ``big_endian`` for
    RIFX files (only read for 24-bit samples: the others carry their byte order in ``dtype``).
    """

    path: Path
    sample_rate_hz: float
    bits: int
    encoding: str
    n_frames: int
    n_channels: int
    dtype: np.dtype
    offset: int
    big_endian: bool = False

    @property
    def duration_s(self) -> float:
        return self.n_frames / self.sample_rate_hz

    def raw(self, start: int, stop: int) -> np.ndarray:
        """Stored frames ``start:stop`` [n, n_channels] (clipped to the file)."""
        start, stop = max(0, start), min(self.n_frames, stop)
        if stop <= start:
            return np.zeros((0, self.n_channels), self.dtype)
        count = (stop - start) * self.n_channels
        width = 3 if self.bits == 24 else self.dtype.itemsize
        with open(self.path, "rb") as f:
            x = np.fromfile(f, dtype=np.uint8 if width == 3 else self.dtype, count=count * (3 if width == 3 else 1),
                            offset=self.offset + start * self.n_channels * width)
        if width == 3:
            x = _decode_int24(x, self.big_endian)
        if x.size < count:
            raise AcoustixError(f"{self.path}: truncated file: frames {start}..{stop} are not all present")
        return x.reshape(-1, self.n_channels)

    def read(self, start: int, stop: int, channel: int | str = 0, dtype=np.float64) -> np.ndarray:
        """Frames ``start:stop`` of one channel (index) or the ``"mean"`` of all, [n] of ``dtype``
        (scaled as in the module docstring). Raises AcoustixError on NaN/infinite samples."""
        c = _channel_index(channel, self.n_channels)
        raw = self.raw(start, stop)
        x = _scale(raw if c is None else raw[:, c], dtype)
        if c is None:
            x = x.mean(axis=1)
        if not np.all(np.isfinite(x)):
            raise AcoustixError(f"{self.path}: contains NaN or infinite samples (frames {start}..{stop})")
        return x


def _channel_index(channel, n_channels: int):
    if channel == "mean":
        return None
    try:
        c = int(channel)
    except (TypeError, ValueError):
        raise AcoustixError(f"channel: expected an index or 'mean', got {channel!r}") from None
    if not 0 <= c < n_channels:
        raise AcoustixError(f"channel: the file has {n_channels} channel(s) (0..{n_channels - 1}), got {c}")
    return c


def _scale(raw: np.ndarray, dtype=np.float64) -> np.ndarray:
    """Stored samples -> ``dtype`` (integers to [-1, 1); scipy returns 24-bit samples as int32 << 8)."""
    kind, size = raw.dtype.kind, raw.dtype.itemsize
    if kind == "f":
        return raw.astype(dtype)
    x = raw.astype(dtype)
    if kind == "u":  # 8-bit PCM is unsigned with offset 128
        x -= 128.0
        x *= 1.0 / 128.0
        return x
    x *= 2.0 ** -(8 * size - 1)
    return x


def open_wav(path: str | Path) -> WavReader:
    """Parse a WAV file's header (through ``scipy.io.wavfile``, memory-mapped) without decoding its
    samples. Raises AcoustixError naming the file for anything malformed (see the module docstring)."""
    from scipy.io import wavfile

    path = Path(path)
    name = str(path)
    with read_errors(name, "a WAV file"):
        size = path.stat().st_size
        if path.is_dir():
            raise IsADirectoryError
    if size == 0:
        raise AcoustixError(f"{name}: empty file, expected a WAV recording")
    with open(path, "rb") as f:
        head = f.read(12)
    if len(head) < 12 or head[:4] not in (b"RIFF", b"RIFX", b"RF64") or head[8:12] != b"WAVE":
        raise AcoustixError(f"{name}: not a WAV file (no RIFF/WAVE header; starts with {head!r})")
    bits24 = False
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", wavfile.WavFileWarning)
        try:
            try:
                rate, data = wavfile.read(path, mmap=True)
            except ValueError as exc:
                if "3-byte" not in str(exc):
                    raise
                # scipy cannot map 3-byte samples (and would decode the whole file in memory): it has
                # parsed and accepted the header by now, so the data chunk is located here instead
                bits24 = True
        except ValueError as exc:
            raise AcoustixError(_explain(name, str(exc))) from None
        except (struct.error, EOFError):
            raise AcoustixError(f"{name}: truncated file: the header is cut short") from None
        except (ZeroDivisionError, OverflowError):  # scipy divides by channels x bytes per sample
            raise AcoustixError(f"{name}: invalid header: zero bytes per frame (channels x bits per sample / 8 = 0)") from None
        except UnboundLocalError:  # scipy reached the end without a data chunk
            raise AcoustixError(f"{name}: no data chunk: truncated or not a WAV recording") from None
        except (ZeroDivisionError, OverflowError, TypeError, IndexError, MemoryError) as exc:
            # a header scipy cannot make sense of (zero channels or block align, absurd sizes)
            raise AcoustixError(f"{name}: malformed WAV header ({type(exc).__name__}: {exc})") from None
    for w in caught:
        if "EOF" in str(w.message):
            raise AcoustixError(f"{name}: truncated file: {w.message}")
    if bits24:
        return _open_int24(path, size)
    if data.ndim == 1:
        data = data[:, None]
    n_frames, n_channels = data.shape
    if n_frames == 0:
        raise AcoustixError(f"{name}: the data chunk holds no samples (empty recording)")
    if rate < 1:
        raise AcoustixError(f"{name}: invalid header: {n_channels} channels at {rate} Hz")
    encoding = "float" if data.dtype.kind == "f" else "pcm"
    reader = WavReader(path, float(rate), 8 * data.dtype.itemsize, encoding, n_frames, n_channels, data.dtype,
                       int(data.offset))
    del data  # unmap: blocks are read with plain file reads
    return reader


def _open_int24(path: Path, size: int) -> WavReader:
    """Header of a 24-bit PCM file (already accepted by scipy's parser): walk the RIFF chunks to the
    ``fmt `` and ``data`` chunks (RIFF, RIFX and RF64, whose ``ds64`` chunk holds the 64-bit sizes)."""
    name = str(path)
    with open(path, "rb") as f:
        head = f.read(12)
        big = head[:4] == b"RIFX"
        u32, u16 = (">I", ">H") if big else ("<I", "<H")
        fmt = data_size64 = None
        pos = 12
        while pos + 8 <= size:
            f.seek(pos)
            cid, csize = f.read(4), struct.unpack(u32, f.read(4))[0]
            if cid == b"ds64":
                body = f.read(min(csize, 28))
                data_size64 = struct.unpack("<Q", body[8:16])[0] if len(body) >= 16 else None
            elif cid == b"fmt ":
                body = f.read(16)
                if len(body) < 16:
                    break
                fmt = (struct.unpack(u16, body[2:4])[0], struct.unpack(u32, body[4:8])[0], struct.unpack(u16, body[12:14])[0])
            elif cid == b"data":
                if fmt is None:
                    break
                n_channels, rate, block_align = fmt
                declared = data_size64 if (csize == 0xFFFFFFFF and data_size64 is not None) else csize
                offset = pos + 8
                if n_channels < 1 or rate < 1 or block_align != 3 * n_channels:
                    raise AcoustixError(f"{name}: invalid 24-bit header: {n_channels} channels at {rate} Hz, "
                                        f"block align {block_align} (expected 3 x channels)")
                if offset + declared > size:
                    raise AcoustixError(f"{name}: truncated file: the data chunk declares more bytes than the file holds")
                n_frames = declared // block_align
                if n_frames == 0:
                    raise AcoustixError(f"{name}: the data chunk holds no samples (empty recording)")
                return WavReader(path, float(rate), 24, "pcm", n_frames, n_channels, np.dtype(np.int32), offset, big)
            pos += 8 + csize + (csize & 1)
    raise AcoustixError(f"{name}: no data chunk: truncated or not a WAV recording")


def _decode_int24(b: np.ndarray, big_endian: bool) -> np.ndarray:
    """3-byte PCM samples (uint8 [3 n]) -> int32 [n] shifted left by 8 (scipy's convention)."""
    b = b[: b.size - b.size % 3].reshape(-1, 3).astype(np.uint32)
    lo, mid, hi = (b[:, 2], b[:, 1], b[:, 0]) if big_endian else (b[:, 0], b[:, 1], b[:, 2])
    return ((lo << 8) | (mid << 16) | (hi << 24)).view(np.int32)


def _explain(name: str, msg: str) -> str:
    low = msg.lower()
    if "mmap length is greater than file size" in low or "end of file" in low:
        return f"{name}: truncated file: the data chunk declares more bytes than the file holds"
    if "no fmt chunk" in low:
        return f"{name}: no fmt chunk: not a valid WAV file (truncated?)"
    if "unknown wave file format" in low or "unsupported bit depth" in low or "unsupported" in low:
        return f"{name}: unsupported WAV encoding ({msg}); expected PCM 8/16/24/32-bit or IEEE float 32/64-bit"
    if "not understood" in low or "not a wav" in low:
        return f"{name}: not a WAV file ({msg})"
    return f"{name}: malformed WAV file: {msg}"


def read_wav(path: str | Path, *, allow_silent: bool = False) -> Wav:
    """Decode a whole WAV file (see the module docstring). Raises AcoustixError for bad files."""
    r = open_wav(path)
    x = _scale(r.raw(0, r.n_frames))
    if not np.all(np.isfinite(x)):
        raise AcoustixError(f"{path}: contains NaN or infinite samples")
    if not allow_silent and not np.any(x):
        raise AcoustixError(f"{path}: the recording is silent (all {r.n_frames} samples are zero)")
    return Wav(x, r.sample_rate_hz, r.bits, r.encoding)


def write_wav(path: str | Path, samples, sample_rate_hz: float, *, bits: int = 16, encoding: str = "pcm",
              extensible: bool = False) -> Path:
    """Write ``samples`` [n] or [n, channels] (float, [-1, 1] for PCM; clipped values are an error).

    ``sample_rate_hz`` must be an integer number of Hz (the RIFF header stores an integer).
    """
    x = np.asarray(samples, dtype=np.float64)
    if x.ndim == 1:
        x = x[:, None]
    if x.ndim != 2 or x.size == 0:
        raise AcoustixError(f"write_wav: expected samples [n] or [n, channels], got shape {x.shape}")
    rate = int(round(sample_rate_hz))
    if abs(rate - sample_rate_hz) > 1e-9:
        raise AcoustixError(f"write_wav: sample rate {sample_rate_hz} Hz is not an integer")
    if encoding == "pcm":
        if bits not in (8, 16, 24, 32):
            raise AcoustixError(f"write_wav: PCM needs 8, 16, 24 or 32 bits, got {bits}")
        full = 2.0 ** (bits - 1)
        if np.max(np.abs(x)) > 1.0:
            raise AcoustixError(f"write_wav: samples exceed [-1, 1] (max |x| = {np.max(np.abs(x)):.3g}); scale them first")
        q = np.clip(np.rint(x * full), -full, full - 1).astype(np.int64)
        if bits == 8:
            payload = (q + 128).astype(np.uint8).tobytes()
        elif bits == 16:
            payload = q.astype("<i2").tobytes()
        elif bits == 32:
            payload = q.astype("<i4").tobytes()
        else:
            u = (q & 0xFFFFFF).astype(np.uint32).reshape(-1)
            payload = np.stack([u & 0xFF, (u >> 8) & 0xFF, (u >> 16) & 0xFF], axis=1).astype(np.uint8).tobytes()
        tag = _PCM
    elif encoding == "float":
        if bits not in (32, 64):
            raise AcoustixError(f"write_wav: float needs 32 or 64 bits, got {bits}")
        payload = x.astype("<f4" if bits == 32 else "<f8").tobytes()
        tag = _FLOAT
    else:
        raise AcoustixError(f"write_wav: encoding: expected 'pcm' or 'float', got {encoding!r}")
    ch = x.shape[1]
    block = ch * bits // 8
    if extensible:
        guid_tail = b"\x00\x00\x00\x00\x10\x00\x80\x00\x00\xaa\x00\x38\x9b\x71"
        fmt = struct.pack("<HHIIHHHHI", _EXTENSIBLE, ch, rate, rate * block, block, bits, 22, bits, 0) + \
            struct.pack("<H", tag) + guid_tail
    else:
        fmt = struct.pack("<HHIIHH", tag, ch, rate, rate * block, block, bits)
    body = b"WAVE" + b"fmt " + struct.pack("<I", len(fmt)) + fmt + b"data" + struct.pack("<I", len(payload)) + payload
    if len(payload) & 1:
        body += b"\x00"
    path = Path(path)
    path.write_bytes(b"RIFF" + struct.pack("<I", len(body)) + body)
    return path


def select_channel(wav: Wav, channel: int | str = 0) -> np.ndarray:
    """One channel [n_frames] (index), or ``"mean"`` of all channels."""
    c = _channel_index(channel, wav.n_channels)
    return wav.samples.mean(axis=1) if c is None else wav.samples[:, c]


def resample(x: np.ndarray, from_hz: float, to_hz: float) -> np.ndarray:
    """Band-limited resampling to exactly ``to_hz``: Fourier interpolation (``scipy.signal.resample``)
    of the signal zero-padded to a multiple of ``down`` samples, where ``to_hz / from_hz = up / down``
    (exact rational ratio, e.g. 101 562 -> 1 000 000 Hz is 500 000 / 50 781), so the new grid is
    exactly ``m / to_hz``; a margin of zeros keeps the periodic wrap-around away from the signal.

    Returns: y [ceil(n * up / down)] float64.
    """
    from scipy.signal import resample as fourier_resample

    x = np.asarray(x, dtype=np.float64)
    if from_hz == to_hz:
        return x
    ratio = Fraction(to_hz).limit_denominator(10**6) / Fraction(from_hz).limit_denominator(10**6)
    up, down = ratio.numerator, ratio.denominator
    n = x.shape[0]
    margin = 256
    n_pad = -(-(n + margin) // down) * down
    y = fourier_resample(np.pad(x, (0, n_pad - n)), n_pad * up // down)
    return y[: -(-n * up // down)]


def resampling_reader(read, n_in: int, from_hz: float, to_hz: float, *, half_width: int = 32,
                      n_phases: int = 2048, beta: float = 8.6, chunk: int = 1 << 13):
    """A block reader of a long signal resampled to ``to_hz``, reading its input in blocks.

    ``read(a, b)`` returns input samples ``a:b`` (clipped to ``0 .. n_in``). Output sample ``m`` lies at
    input position ``m * from_hz / to_hz`` (the exact rational ratio, as :func:`resample`) and is the
    Kaiser-windowed sinc interpolation (beta ``beta``, ``half_width`` samples of the lower rate either
    side; Kaiser 1974) with cutoff 0.45 x the lower rate: alias-free, flat to about 1e-4 up to 0.4 x the
    lower rate; zero outside the input. The kernel is tabulated at each of the ratio's ``up`` phases
    when there are at most ``n_phases`` of them, else at ``n_phases`` fractional offsets, interpolated
    linearly between them (relative error about 1e-7). Blocks are independent: reading
    ``a:b`` in pieces gives the same samples as at once, with memory set by the block, not the signal.

    Returns: (read_out(a, b) -> float64 [b - a] (clipped to the output), n_out = ceil(n_in * to / from)).
    """
    ratio = Fraction(to_hz).limit_denominator(10**6) / Fraction(from_hz).limit_denominator(10**6)
    up, down = ratio.numerator, ratio.denominator
    n_out = -(-n_in * up // down)
    if up == down:
        return (lambda a, b: np.asarray(read(max(0, a), min(n_in, b)), np.float64)), n_in
    stretch = max(1.0, down / up)  # downsampling widens the kernel (in input samples) by from / to
    w_in = int(np.ceil(half_width * stretch))
    fc = 0.45 / stretch  # cutoff, cycles per input sample
    # table[p, j]: kernel at tau = (w_in - 1 - j) + p / n_phases input samples from the tap; a ratio
    # with few phases (up <= n_phases: e.g. 48 -> 96 kHz) tabulates each exact phase rem / up instead
    exact = up <= n_phases
    n_tab = up if exact else n_phases + 1
    tau = (w_in - 1 - np.arange(2 * w_in))[None, :] + np.arange(n_tab)[:, None] / (up if exact else n_phases)
    window = np.where(np.abs(tau) < w_in, np.i0(beta * np.sqrt(np.clip(1 - (tau / w_in) ** 2, 0, None))) / np.i0(beta), 0.0)
    table = 2 * fc * np.sinc(2 * fc * tau) * window

    def read_out(a: int, b: int) -> np.ndarray:
        a, b = max(0, a), min(n_out, b)
        out = np.zeros(max(0, b - a))
        for c0 in range(a, b, chunk):
            m = np.arange(c0, min(b, c0 + chunk), dtype=np.int64)
            pos = m * down
            k0, rem = pos // up, pos % up
            first = int(k0[0]) - w_in + 1
            last = int(k0[-1]) + w_in + 1
            x = np.zeros(last - first)
            lo, hi = max(0, first), min(n_in, last)
            if hi > lo:
                x[lo - first:hi - first] = read(lo, hi)
            if exact:
                h = table[rem]
            else:
                frac = rem * (n_phases / up)
                p = np.minimum(frac.astype(np.int64), n_phases - 1)
                t = (frac - p)[:, None]
                h = table[p] * (1 - t) + table[p + 1] * t
            win = np.lib.stride_tricks.sliding_window_view(x, 2 * w_in)[k0 - k0[0]]
            out[c0 - a:c0 - a + m.size] = np.einsum("ij,ij->i", win, h)
        return out

    return read_out, n_out
