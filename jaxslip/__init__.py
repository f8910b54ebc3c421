"""jaxslip: differentiable simulation and identification of wheeled vehicles on slipping ground.

jaxslip computes in float64 inside its entry points without changing JAX's global
default (see :mod:`jaxslip._precision`).

Names are imported on first use (the list is ``__init__.pyi``): ``import jaxslip`` costs
milliseconds, so the command line answers ``--help`` without loading JAX; the first
``jaxslip.simulate`` (or any other name) imports what it needs.
"""

from importlib import metadata as _metadata

import lazy_loader as _lazy

__getattr__, __dir__, __all__ = _lazy.attach_stub(__name__, __file__)

try:
    __version__ = _metadata.version("jaxslip")  # the one version: pyproject.toml's
except _metadata.PackageNotFoundError:  # pragma: no cover - a source tree, not installed
    __version__ = "0+unknown"
