"""File formats at the edge of the pipeline: Bellhop (:mod:`~acoustix.io.bellhop`: ``.env``, ``.bty``,
``.arr``) and WAV recordings (:mod:`~acoustix.io.wav`). Submodules are imported on use."""

__all__ = ["bellhop", "wav"]
