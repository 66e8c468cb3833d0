"""acoustix: differentiable underwater acoustics in JAX.

The physics is a pipeline of pure functions over pytrees:
environment -> ray fan -> eigenrays -> arrivals -> received signal -> correlation -> peaks -> position.
Each stage lives in its own sub-package; I/O (configs, file formats, plots, the CLI) sits at the edges.
"""

from acoustix._version import __version__
from acoustix.cache import enable_compilation_cache
from acoustix.errors import AcoustixError, ConfigError

__all__ = ["__version__", "AcoustixError", "ConfigError", "enable_compilation_cache"]
