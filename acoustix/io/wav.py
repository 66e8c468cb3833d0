"""WAV files: read recordings (thesis ch. 8, the SR-1 hydrophone at 101 562 Hz) and write simulated ones.

Reading goes through ``scipy.io.wavfile`` (RIFF, RIFX and RF64; PCM integer 8/16/24/32/64-bit,
IEEE float 32/64-bit, WAVE_FORMAT_EXTENSIBLE; mono or multichannel), memory-mapped where scipy can
(every encoding but 24-bit), so opening a long recording costs no memory. Samples come back as
float64 in [-1, 1) for integers (divided by 2^(bits-1); 8-bit is unsigned with offset 128) and as
stored for floats. Every malformed input is an :class:`~acoustix.errors.AcoustixError` naming the
file: empty, not RIFF/WAVE, no ``fmt``/``data`` chunk, truncated data, unsupported encoding, silent,
NaN/infinite samples.

:func:`read_wav` decodes a whole file; :func:`open_wav` returns a :class:`WavReader` whose
:meth:`WavReader.read` decodes one block of frames at a time from the file (plain reads at the data
offset, so the memory in use is one block whatever the file's length).

Resampling to the template's rate is band-limited Fourier interpolation onto the exact new grid
(:func:`resample`).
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

__all__ = ["Wav", "WavReader", "open_wav", "read_wav", "write_wav", "select_channel", "resample"]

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

    ``dtype`` is the stored sample type (e.g. ``<i2``); ``offset`` the byte offset of the first frame
    (``None`` when the samples are held in ``_data``: 24-bit files, which scipy cannot memory-map).
    """

    path: Path
    sample_rate_hz: float
    bits: int
    encoding: str
    n_frames: int
    n_channels: int
    dtype: np.dtype
    offset: int | None
    _data: np.ndarray | None = None

    @property
    def duration_s(self) -> float:
        return self.n_frames / self.sample_rate_hz

    def raw(self, start: int, stop: int) -> np.ndarray:
        """Stored frames ``start:stop`` [n, n_channels] (clipped to the file)."""
        start, stop = max(0, start), min(self.n_frames, stop)
        if stop <= start:
            return np.zeros((0, self.n_channels), self.dtype)
        if self._data is not None:
            return self._data[start:stop]
        count = (stop - start) * self.n_channels
        with open(self.path, "rb") as f:
            x = np.fromfile(f, dtype=self.dtype, count=count, offset=self.offset + start * self.n_channels * self.dtype.itemsize)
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
                bits24 = True  # scipy cannot map 3-byte samples: decode them in memory
                rate, data = wavfile.read(path, mmap=False)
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
    if data.ndim == 1:
        data = data[:, None]
    n_frames, n_channels = data.shape
    if n_frames == 0:
        raise AcoustixError(f"{name}: the data chunk holds no samples (empty recording)")
    if rate < 1:
        raise AcoustixError(f"{name}: invalid header: {n_channels} channels at {rate} Hz")
    encoding = "float" if data.dtype.kind == "f" else "pcm"
    bits = 24 if bits24 else 8 * data.dtype.itemsize
    if isinstance(data, np.memmap):
        reader = WavReader(path, float(rate), bits, encoding, n_frames, n_channels, data.dtype, int(data.offset))
        del data  # unmap: blocks are read with plain file reads
        return reader
    return WavReader(path, float(rate), bits, encoding, n_frames, n_channels, data.dtype, None, data)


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
