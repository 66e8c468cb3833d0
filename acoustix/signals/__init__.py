"""Signals: codes (square pulse, MLS, Gold, Kasami), modulation, channel synthesis, correlation, peaks.

* :mod:`~acoustix.signals.codes`: chip sequences (:func:`make_code`, :func:`mls`, :func:`gold`,
  :func:`kasami_small`, :func:`square_pulse`); NumPy only.
* :mod:`~acoustix.signals.hardware`: the FPGA transmitter's output pin, cycle by cycle
  (:func:`hardware_waveform`, :func:`hardware_signal`); :mod:`~acoustix.signals.modulation`: BPSK/BFSK
  waveforms, ideal or as the hardware makes them (:func:`modulate`); NumPy only.
* :mod:`~acoustix.signals.channel`: the received signal from a multipath arrival list
  (:func:`synthesize`, :func:`add_noise`).
* :mod:`~acoustix.signals.correlation`: FFT matched filtering (:func:`correlate`, :func:`envelope`);
  :mod:`~acoustix.signals.peaks`: peak picking (:func:`pick_peaks` -> :class:`Peaks`);
  :mod:`~acoustix.signals.receiver`: the two together (:func:`detect`);
  :mod:`~acoustix.signals.stream`: a long recording, block by block (:func:`detect_stream`).

Each name is imported on first use, so ``from acoustix.signals import codes`` loads no JAX.
"""

from acoustix._lazy import lazy_exports

# public name -> the module that defines it (imported lazily)
_LAZY = {
    **{name: "acoustix.signals.codes" for name in ("CODE_KINDS", "make_code", "mls", "gold", "kasami_small", "square_pulse")},
    **{name: "acoustix.signals.hardware" for name in ("hardware_waveform", "hardware_signal")},
    "modulate": "acoustix.signals.modulation",
    **{name: "acoustix.signals.channel" for name in ("synthesize", "add_noise", "analytic_signal")},
    **{name: "acoustix.signals.correlation" for name in ("correlate", "envelope")},
    **{name: "acoustix.signals.peaks" for name in ("Peaks", "pick_peaks")},
    "detect": "acoustix.signals.receiver",
    **{name: "acoustix.signals.stream" for name in ("StreamSettings", "StreamResult", "detect_stream")},
}
_SUBMODULES = ("channel", "codes", "correlation", "hardware", "modulation", "peaks", "receiver", "stream")

__all__ = [*_SUBMODULES, *sorted(_LAZY)]

__getattr__, __dir__ = lazy_exports(__name__, _LAZY, _SUBMODULES)
