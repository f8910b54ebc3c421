"""The YAML/command-line layer of jaxslip (``jaxslip run``, ``jaxslip validate``).

It imports the library; the library never imports it. See :mod:`jaxslip.cli.config`
for how configs become library modules, :mod:`jaxslip.cli.experiments` for the
experiment kinds and :mod:`jaxslip.cli.runner` for what a run writes.
"""

from jaxslip.cli.errors import CliError, ConfigError, Problem, RunError, UsageError
from jaxslip.cli.main import main

__all__ = ["CliError", "ConfigError", "Problem", "RunError", "UsageError", "main"]
