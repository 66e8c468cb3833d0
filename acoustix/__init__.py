"""acoustix: differentiable underwater acoustics in JAX.

The physics is a pipeline of pure functions over pytrees:
environment -> ray fan -> eigenrays -> arrivals -> received signal -> correlation -> peaks -> position.
Each stage lives in its own sub-package; I/O (configs, file formats, plots, the CLI) sits at the edges.

The names a user needs are importable from here (``from acoustix import Environment, trace_fan``);
each is imported on first use, so ``import acoustix`` itself does not load JAX. Precision is the
program's choice: call :func:`set_precision` (or ``jax.config.update("jax_enable_x64", True)``)
before building anything; the physics tests run in float64.
"""

from acoustix._lazy import lazy_exports
from acoustix._version import __version__
from acoustix.cache import enable_compilation_cache
from acoustix.errors import AcoustixError, ConfigError

# public name -> the module that defines it (imported lazily by __getattr__)
_LAZY = {
    # precision
    "set_precision": "acoustix.precision", "cast_tree": "acoustix.precision",
    # environment
    "Environment": "acoustix.environment", "make_environment": "acoustix.environment",
    "isovelocity_waveguide": "acoustix.environment", "isovelocity": "acoustix.environment.ssp", "munk": "acoustix.environment.ssp",
    "tabulated": "acoustix.environment.ssp", "from_temperature_salinity": "acoustix.environment.ssp",
    "sound_speed": "acoustix.environment.ssp", "piecewise_linear": "acoustix.environment.bathymetry",
    "boundary": "acoustix.environment.boundaries",
    # rays
    "trace_fan": "acoustix.rays.trace", "trace_trajectories": "acoustix.rays.trace", "trace_final": "acoustix.rays.trace",
    "trace_sampled": "acoustix.rays.trace", "steps_for": "acoustix.rays.trace", "eigenrays": "acoustix.rays.eigenrays",
    "grid_arrivals": "acoustix.rays.arrivals", "receiver_arrivals": "acoustix.rays.arrivals", "image_arrivals": "acoustix.rays.image",
    # localisation
    "ImageDelayModel": "acoustix.localisation.models", "EigenrayDelayModel": "acoustix.localisation.models",
    "SearchBox": "acoustix.localisation.gradient", "search_box": "acoustix.localisation.gradient",
    "GradientSettings": "acoustix.localisation.gradient", "localise": "acoustix.localisation.gradient",
    "crlb": "acoustix.localisation.uncertainty",
    # configs and files
    "load_config": "acoustix.experiments.config", "read_env": "acoustix.io.bellhop",
}
_SUBPACKAGES = ("environment", "rays", "signals", "localisation", "io", "plotting", "experiments", "cli", "precision", "parallel")

__all__ = ["__version__", "AcoustixError", "ConfigError", "enable_compilation_cache", *sorted(_LAZY)]


__getattr__, __dir__ = lazy_exports(__name__, _LAZY, _SUBPACKAGES)
