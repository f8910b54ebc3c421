"""JAX's persistent compilation cache for the command line.

Every ``jaxslip run`` of a config compiles the same XLA programs again (10-200 s per
run); with the cache on, a second run of the same config (or of another config with the
same shapes) loads them from disk instead. The cache is on by default for ``run`` and
``diagnose``:

- in ``$JAXSLIP_CACHE_DIR``, else the user cache folder (``platformdirs``:
  ``~/.cache/jaxslip/jax`` on Linux, ``~/Library/Caches/jaxslip/jax`` on macOS,
  ``%LOCALAPPDATA%\\jaxslip\\Cache\\jax`` on Windows), or ``--cache-dir DIR``;
- off with ``--no-cache`` or ``JAXSLIP_NO_CACHE=1``;
- left alone when JAX's own cache is already configured (``JAX_COMPILATION_CACHE_DIR``,
  or a program that set ``jax_compilation_cache_dir`` before calling
  :func:`jaxslip.cli.main.main`), unless ``--cache-dir`` is given.

JAX never writes a program with host callbacks to the cache, and equinox's runtime
checks (``EQX_ON_ERROR=raise``, its default) are host callbacks inside every diffrax and
optimistix solve. So while the cache is on, the command sets ``EQX_ON_ERROR=nan`` (unless
the user set it): a failed check then fills its outputs with NaN instead of stopping the
process. jaxslip's solves run with ``throw=False`` and report a failed solve through its
result status either way; the test suite runs every command under this setting. A cache
folder that cannot be created is reported in one line and the run goes on without the
cache. Deleting the folder is always safe.

"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence

__all__ = ["default_cache_dir", "enable"]

MIN_COMPILE_SECONDS = 0.5
"""Programs that compiled faster than this are not written (JAX's default is 1 s; the
solves of a config are 1-30 s each, the many small eager programs below 0.5 s would fill
the folder for little gain). ``JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS`` overrides it."""


def default_cache_dir() -> str:
    """``$JAXSLIP_CACHE_DIR``, else the platform's user cache folder for jaxslip + ``jax``."""
    env = os.environ.get("JAXSLIP_CACHE_DIR")
    if env:
        return env
    import platformdirs

    return os.path.join(platformdirs.user_cache_dir("jaxslip", appauthor=False), "jax")


def _wanted(argv: Sequence[str]) -> bool:
    if os.environ.get("JAXSLIP_NO_CACHE", "").strip() not in ("", "0"):
        return False
    return "--no-cache" not in argv


def _checks_as_nan() -> None:
    """equinox's runtime checks as NaNs instead of host callbacks, unless the user chose
    ``EQX_ON_ERROR``. equinox reads the variable once, at import, and jaxslip (so equinox)
    is imported before any command line is parsed; so its module-level setting, which it
    consults when it traces a check, is set as well. If that attribute is gone (another
    equinox), the solves still run, uncached."""
    if "EQX_ON_ERROR" in os.environ:
        return
    os.environ["EQX_ON_ERROR"] = "nan"  # for subprocesses, and an equinox imported later
    errors = sys.modules.get("equinox._errors")
    if errors is not None and getattr(errors, "EQX_ON_ERROR", None) == "raise":
        errors.EQX_ON_ERROR = "nan"


def _usable(where: str) -> bool:
    """Whether ``where`` is (or can be made) a writable folder; if not, one line says so."""
    try:
        os.makedirs(where, exist_ok=True)
        if not os.access(where, os.W_OK | os.X_OK):
            raise PermissionError(f"not writable: {where}")
    except OSError as e:
        print(
            f"jaxslip: the compilation cache is off: cannot use {where} "
            f"({e.strerror or e}); give --cache-dir DIR or --no-cache",
            file=sys.stderr,
        )
        return False
    return True


def enable(cache_dir: str | None, no_cache: bool) -> str | None:
    """Turn JAX's persistent compilation cache on in ``cache_dir`` (default
    :func:`default_cache_dir`); returns the folder in use, or ``None`` when off."""
    import jax

    if no_cache or not _wanted(()):
        return None
    current = jax.config.jax_compilation_cache_dir
    if current and cache_dir is None:  # the user's (or the calling program's) own JAX cache
        return current
    where = os.path.abspath(os.path.expanduser(cache_dir or default_cache_dir()))
    if not _usable(where):
        return None
    _checks_as_nan()
    jax.config.update("jax_compilation_cache_dir", where)
    if "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS" not in os.environ:
        jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_SECONDS)
    return where
