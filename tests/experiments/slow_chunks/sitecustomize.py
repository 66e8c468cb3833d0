"""Test-only start-up hook (this folder goes first on PYTHONPATH): with ACOUSTIX_TEST_CHUNK_SLEEP_S
set, every chunk computation sleeps that long after computing, in whichever process computes it (the
client running in-process chunks, or a Dask worker), so a test can kill a run while chunks are in
flight. Production code has no such hook; see :func:`tests.experiments.slow.slow_chunks_env`."""

import os

_SLEEP_S = float(os.environ.get("ACOUSTIX_TEST_CHUNK_SLEEP_S", "0") or 0)

if _SLEEP_S > 0:
    import functools
    import time

    from acoustix.experiments import executors

    _compute_chunk = executors.compute_chunk

    @functools.wraps(_compute_chunk)
    def _slow_compute_chunk(*args, **kwargs):
        out = _compute_chunk(*args, **kwargs)
        time.sleep(_SLEEP_S)
        return out

    executors.compute_chunk = _slow_compute_chunk
