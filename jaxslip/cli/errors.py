"""User-facing errors of the command-line layer.

Every mistake a user can make (a bad config, a missing file, an unusable output folder,
an input over a limit) ends as a :class:`CliError`: the command prints its lines to
stderr, without a traceback, and exits with status 2. A fault while running (an output
that cannot be written: a read-only folder, a full disk) is a :class:`RunError`: one line
naming the path, exit status 1. Anything else that escapes is a bug: ``jaxslip`` prints it
on one line (exit status 1) and shows the traceback with ``--debug``.

A :class:`ConfigError` holds one :class:`Problem` per mistake, each located by the
dotted path of the offending field (``model.traction.mu_peak``, ``sweep.grid[...][1]``)
and, where known, by the line of the config file it came from.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

__all__ = [
    "CliError",
    "ConfigError",
    "EXIT_FAULT",
    "EXIT_USAGE",
    "Problem",
    "RunError",
    "UsageError",
    "dotted",
]

EXIT_USAGE = 2
"""Exit status for any config or usage error."""

EXIT_FAULT = 1
"""Exit status for a fault while running (and for failed solves, see ``jaxslip --help``)."""

Loc = tuple[str | int, ...]


def dotted(loc: Sequence[str | int]) -> str:
    """Format a location as a dotted path: ``("a", "b", 2)`` -> ``"a.b[2]"``.

    Keys that contain a dot themselves (sweep paths) are quoted:
    ``("sweep", "grid", "model.mass", 1)`` -> ``"sweep.grid['model.mass'][1]"``.
    """
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif "." in part or not part.isidentifier():
            out += f"[{part!r}]"
        else:
            out += f".{part}" if out else part
    return out or "<top level>"


@dataclasses.dataclass(frozen=True)
class Problem:
    """One mistake in a config.

    Attributes:
        loc: location of the field, as keys and list indices from the top of the config.
        message: what is wrong and what is allowed.
        line: 1-based line in ``file`` where the field (or its nearest parent) is written.
        file: the file the field comes from (the config, or a CSV it names).
    """

    loc: Loc
    message: str
    line: int | None = None
    file: str | None = None

    @property
    def path(self) -> str:
        """The dotted path of the field."""
        return dotted(self.loc)

    def format(self) -> str:
        where = self.file or ""
        if where and self.line is not None:
            where += f":{self.line}"
        prefix = f"{where}: " if where else ""
        if not self.loc:
            return f"{prefix}{self.message}"
        return f"{prefix}{self.path}: {self.message}"


class CliError(Exception):
    """An error caused by the user's input: reported without traceback, exit status 2."""

    exit_code = EXIT_USAGE

    def lines(self) -> list[str]:
        return [f"jaxslip: error: {self}"]


class UsageError(CliError):
    """A problem with the command line or the file system (missing file, bad ``--out``)."""


class RunError(CliError):
    """A fault while running, not caused by the config (an output that cannot be written):
    reported on one line without traceback, exit status 1."""

    exit_code = EXIT_FAULT


class ConfigError(CliError):
    """One or more problems in a config, each with the dotted path of its field."""

    def __init__(self, problems: Iterable[Problem], source: str | None = None):
        self.problems = _dedupe(problems)
        self.source = source
        super().__init__(f"{len(self.problems)} problem(s) in {source or 'the config'}")

    def lines(self) -> list[str]:
        n = len(self.problems)
        head = f"jaxslip: error: {self.source or 'config'}: {n} problem{'s' * (n != 1)}"
        return [head, *(p.format() for p in self.problems)]

    def with_lines(self, lines: Mapping[Loc, int], file: str | None) -> ConfigError:
        """A copy whose problems carry the line of their field (or nearest parent)."""
        located = [locate(p, lines, file) for p in self.problems]
        order = {id(p): i for i, p in enumerate(located)}
        # In file order (problems without a line first: whole-file problems).
        located.sort(key=lambda p: (p.line is not None, p.line or 0, order[id(p)]))
        return ConfigError(located, self.source)


def locate(problem: Problem, lines: Mapping[Loc, int], file: str | None) -> Problem:
    """Attach the line of ``problem.loc`` (or of its nearest written parent)."""
    if problem.line is not None:
        return problem
    loc = tuple(problem.loc)
    while loc and loc not in lines:
        loc = loc[:-1]
    return dataclasses.replace(problem, line=lines.get(loc), file=problem.file or file)


def _dedupe(problems: Iterable[Problem]) -> list[Problem]:
    seen: set[tuple[Any, ...]] = set()
    out = []
    for p in problems:
        key = (tuple(p.loc), p.message, p.file)
        if key not in seen:
            seen.add(key)
            out.append(p)
    return out
