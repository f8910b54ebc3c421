"""Hostile and careless inputs through the CLI's ``main``, in-process (issue 15).

Every case is a config, data file, command line or output folder that a careless or
hostile user could give. Each must end with its exit status (2: bad input, refused
before anything runs; 1: a fault while running) and one located message (the file, the
dotted field or the limit at fault), never a traceback, never the text of a file that is
not a data file, within a few seconds and bounded memory.

Nothing here solves an ODE: the cases stop in validation, or before the solve, or (the
faults while writing outputs) run with the solve replaced by a stub, so no JAX program is
compiled and the whole file runs in seconds.
"""

import dataclasses
import fcntl
import os
import resource
import signal
import socket
import textwrap
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from jaxslip.cli import main, runner
from jaxslip.cli.experiments import single_wheel
from jaxslip.cli.experiments.base import MemberStatus, RunResult
from jaxslip.io import store

SECRET = "s3cr3t"  # in files that are no data files: must never appear in a message

SW = """\
name: hostile
experiment: single_wheel
model:
  mass: 2.0
  radius: 0.3
  traction: {model: piecewise_linear, mu_peak: 0.3}
  torque: {signal: trapezoid, peak: 2.0, t_start: 0.1, t_rise: 0.2, t_hold: 0.2, t_fall: 0.2}
initial_state: {x: 0, v: 0, theta: 0, thetadot: 0}
time: {t0: 0.0, t1: 1.0, n_save: 11}
solver: {name: Tsit5, rtol: 1e-6, atol: 1e-8}
sweep:
  grid: {model.traction.mu_peak: [0.1, 0.8]}
output: {plots: [fig4], dpi: 20}
"""

SW_TORQUE = "{signal: trapezoid, peak: 2.0, t_start: 0.1, t_rise: 0.2, t_hold: 0.2, t_fall: 0.2}"

CURVE = """\
name: curve
experiment: fit_curve
data: {file: DATA}
curve: {model: burckhardt, c1: 0.9, c2: 15.0, c3: 0.3}
params: [c1, c2, c3]
output: {plots: [], dpi: 20}
"""

TIR = """\
name: tir
experiment: fit_tir
tir_files: [TIR]
"""

GOOD_CSV = "slip,mu\n" + "".join(f"{s:.3f},{0.5 * s:.4f}\n" for s in np.linspace(0, 0.8, 9))


def sw(old: str = "", new: str = "") -> str:
    """The single-wheel config with ``old`` replaced by ``new`` (``old`` must be there)."""
    assert old in SW, old
    return SW.replace(old, new, 1) if old else SW


def secret_file(tmp: Path) -> Path:
    path = tmp / "notes.txt"
    path.write_text(f"{SECRET}-user:x:0:0:root:/root:/bin/bash\nanother {SECRET} line\n")
    return path


# --------------------------------------------------------------------------------------
# The case table


@dataclasses.dataclass
class Case:
    """One hostile input.

    Attributes:
        build: writes the files into a fresh folder and returns the command line.
        code: the exit status expected.
        where: substrings the message must hold (the file, field or limit at fault).
        absent: substrings it must not hold (a file's text).
        env: environment variables for the case (limits lowered to small sizes).
        patch: changes to make with ``monkeypatch`` (a stub solve, a failing write).
        one_problem: the report holds exactly one problem line.
        traceback: a traceback is expected (``--debug``).
        check: a last check on the folder after the command.
    """

    build: Callable[[Path], list]
    code: int = 2
    where: tuple[str, ...] = ()
    absent: tuple[str, ...] = ()
    env: dict[str, str] = dataclasses.field(default_factory=dict)
    patch: Callable[[pytest.MonkeyPatch], None] | None = None
    one_problem: bool = False
    traceback: bool = False
    check: Callable[[Path, str], None] | None = None


CASES: dict[str, Case] = {}


def case(name: str, build: Callable[[Path], list], **kw) -> None:
    assert name not in CASES, name
    CASES[name] = Case(build, **kw)


def config_text(text: str | bytes, name: str = "config.yaml", cmd: str = "validate"):
    """A case builder: the config ``text`` in ``name``, then ``jaxslip validate`` of it."""

    def build(tmp: Path) -> list:
        path = tmp / name
        if isinstance(text, bytes):
            path.write_bytes(text)
        else:
            path.write_text(textwrap.dedent(text))
        return [cmd, path] if cmd == "validate" else [cmd, path, "--out", tmp / "out", "-q"]

    return build


def config_with(make: Callable[[Path], str], cmd: str = "validate", extra: tuple = ()):
    """A case builder whose config text depends on the folder (it names files there)."""

    def build(tmp: Path) -> list:
        path = tmp / "config.yaml"
        path.write_text(make(tmp))
        if cmd == "validate":
            return ["validate", path, *extra]
        return [cmd, path, "--out", tmp / "out", "-q", *extra]

    return build


def fifo(tmp: Path, name: str = "fifo") -> Path:
    path = tmp / name
    os.mkfifo(path)
    return path


def unix_socket(tmp: Path) -> Path:
    path = Path(f"/tmp/jaxslip-hostile-{os.getpid()}-{time.monotonic_ns()}.sock")
    s = socket.socket(socket.AF_UNIX)
    s.bind(str(path))
    _SOCKETS.append((s, path))
    return path


_SOCKETS: list = []


# ---- the config file itself ----------------------------------------------------------

case("config-missing", lambda t: ["validate", t / "nope.yaml"], where=("nope.yaml", "not found"))
case("config-directory", lambda t: ["validate", t], where=("is a directory",))
case("config-dev-zero", lambda t: ["validate", "/dev/zero"], where=("/dev/zero", "regular file"))
case("config-dev-null", lambda t: ["validate", "/dev/null"], where=("/dev/null", "device"))
case("config-fifo", lambda t: ["validate", fifo(t, "c.yaml")], where=("c.yaml", "FIFO"))
case("config-socket", lambda t: ["validate", unix_socket(t)], where=(".sock", "a socket"))
case(
    "config-over-size-limit",
    config_text(SW + "# padding\n" * 300),
    where=("config.yaml", "JAXSLIP_MAX_CONFIG_MB"),
    env={"JAXSLIP_MAX_CONFIG_MB": "0.002"},
)
case("config-latin1", config_text(SW.encode() + b"# caf\xe9\n"), where=("config.yaml", "UTF-8"))
case("config-nul-byte", config_text(SW.encode() + b"x: \x00\n"), where=("config.yaml:14",))
case("config-binary", config_text(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR"), where=("UTF-8",))
case("config-empty", config_text(""), where=("config.yaml", "empty file"))
case("config-only-comments", config_text("# nothing\n# here\n"), where=("empty file",))
case("config-a-list", config_text("- 1\n- 2\n"), where=("config.yaml", "a list"))
case(
    "config-a-string-secret",
    lambda t: ["validate", secret_file(t)],
    where=("notes.txt", "must be a mapping"),
    absent=(SECRET,),
)
case("config-an-int", config_text("42\n"), where=("config.yaml", "mapping of sections"))
case(
    "config-etc-passwd",
    lambda t: ["validate", "/etc/passwd"] if Path("/etc/passwd").is_file() else pytest.skip(),
    where=("/etc/passwd",),
    absent=("root:",),
)
case("yaml-unclosed-flow", config_text(sw("[0.1, 0.8]", "[0.1, 0.8")), where=("config.yaml:",))
case("yaml-tab-indent", config_text(sw("  mass: 2.0", "\tmass: 2.0")), where=("config.yaml:4",))
case("yaml-unclosed-quote", config_text(sw("name: hostile", 'name: "hostile')), where=("YAML",))
case(
    "yaml-bad-indent", config_text(sw("  radius: 0.3", "    radius: 0.3")), where=("config.yaml:",)
)
case("yaml-duplicate-key", config_text(SW + "name: again\n"), where=("duplicate key 'name'",))


def _not_executed(tmp: Path, err: str) -> None:
    assert not (tmp / "EXECUTED").exists()


case(
    "yaml-python-tag",
    config_text(SW + "x: !!python/object/apply:os.system ['touch EXECUTED']\n"),
    where=("config.yaml:14", "constructor"),
    check=_not_executed,
)
case(
    "yaml-python-name-tag",
    config_text(SW + "x: !!python/name:os.system\n"),
    where=("config.yaml:14",),
)
case("yaml-local-tag", config_text(sw("mass: 2.0", "mass: !kg 2.0")), where=("config.yaml:4",))
case(
    "yaml-binary-tag",
    config_text(sw("name: hostile", "name: !!binary aGVsbG8=")),
    where=("name", "must be a string"),
)
case(
    "yaml-deep-list",
    config_text("name: x\nexperiment: single_wheel\nmodel: " + "[" * 100_000 + "]" * 100_000),
    where=("config.yaml:3", "JAXSLIP_MAX_YAML_DEPTH"),
)
case(
    "yaml-deep-flow-mapping",
    config_text("name: x\nmodel: " + "{a: " * 20_000 + "1" + "}" * 20_000 + "\n"),
    where=("JAXSLIP_MAX_YAML_DEPTH",),
)
case(
    "yaml-deep-block-mapping",
    config_text(
        "name: x\nmodel:\n" + "".join(f"{' ' * (2 * i + 2)}k{i}:\n" for i in range(300)) + "\n"
    ),
    where=("JAXSLIP_MAX_YAML_DEPTH",),
)


def _bomb(levels: int = 9, width: int = 9) -> str:
    text = 'l0: &l0 ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]\n'
    for i in range(1, levels + 1):
        text += f"l{i}: &l{i} [" + ", ".join([f"*l{i - 1}"] * width) + "]\n"
    return "name: bomb\nexperiment: single_wheel\n" + text


case("yaml-billion-laughs", config_text(_bomb()), where=("JAXSLIP_MAX_YAML_NODES",))
case(
    "yaml-billion-laughs-in-a-section",
    config_text(sw("output: {plots: [fig4], dpi: 20}", _bomb().split("\n", 2)[2] + "output: *l9")),
    where=("JAXSLIP_MAX_YAML_NODES",),
)
case(
    "yaml-too-many-aliases",
    config_text(SW + "a: &a 1\nb: [*a, *a, *a, *a]\n"),
    where=("config.yaml:15", "JAXSLIP_MAX_YAML_ALIASES"),
    env={"JAXSLIP_MAX_YAML_ALIASES": "3"},
)
case(
    "yaml-over-node-limit",
    config_text(SW),
    where=("JAXSLIP_MAX_YAML_NODES",),
    env={"JAXSLIP_MAX_YAML_NODES": "20"},
)
case("yaml-recursive-alias", config_text(SW + "x: &x [1, *x]\n"), where=("recursive alias",))
case("yaml-recursive-map", config_text(SW + "y: &y {a: *y}\n"), where=("recursive alias",))
case("yaml-undefined-alias", config_text(SW + "x: *nowhere\n"), where=("config.yaml:14",))
case("yaml-two-documents", config_text(SW + "---\nname: b\n"), where=("single document",))
case("yaml-merge-a-number", config_text(sw("  mass: 2.0", "  <<: 5")), where=("config.yaml:4",))
case("yaml-unhashable-key", config_text(SW + "? [1, 2]\n: 3\n"), where=("config.yaml:14",))

# ---- a section that is not a mapping: one message, "must be a mapping" -------------

_SECTIONS = {
    "model": ("model:\n  mass: 2.0\n  radius: 0.3\n  traction: {model: piecewise_linear, "
              "mu_peak: 0.3}\n  torque: " + SW_TORQUE + "\n"),
    "time": "time: {t0: 0.0, t1: 1.0, n_save: 11}\n",
    "solver": "solver: {name: Tsit5, rtol: 1e-6, atol: 1e-8}\n",
    "initial_state": "initial_state: {x: 0, v: 0, theta: 0, thetadot: 0}\n",
    "output": "output: {plots: [fig4], dpi: 20}\n",
    "model.traction": "  traction: {model: piecewise_linear, mu_peak: 0.3}\n",
}  # fmt: skip
for _section, _text in _SECTIONS.items():
    assert _text in SW, _section
    for _label, _value in (("a-number", "5"), ("a-string", "heavy"), ("a-list", "[1, 2]")):
        _key = _section.split(".")[-1]
        _indent = "  " if "." in _section else ""
        case(
            f"section-{_section}-{_label}",
            config_text(sw(_text, f"{_indent}{_key}: {_value}\n")),
            where=(f": {_section}: must be a mapping",),
            one_problem=True,
        )
case(
    "section-model-null",
    config_text(sw(_SECTIONS["model"], "model: null\n")),
    where=("model: must be a mapping",),
    one_problem=True,
)
case(
    "section-sweep-a-number",
    config_text(sw("sweep:\n  grid: {model.traction.mu_peak: [0.1, 0.8]}\n", "sweep: 5\n")),
    where=("sweep",),
    one_problem=True,
)

# ---- bad values of fields ------------------------------------------------------------

for _label, _value in (
    ("negative", "-1"),
    ("text", "heavy"),
    ("nan", ".nan"),
    ("inf", ".inf"),
    ("overflow", "1e400"),
    ("list", "[1]"),
    ("mapping", "{a: 1}"),
    ("bool", "true"),
    ("huge-int", "1" + "0" * 400),
):
    case(
        f"field-mass-{_label}",
        config_text(sw("mass: 2.0", f"mass: {_value}")),
        where=("config.yaml:4", "model.mass"),
        one_problem=True,
    )
case(
    "field-mass-unreadable-int",
    config_text(sw("mass: 2.0", "mass: " + "1" * 5000)),
    where=("config.yaml:4", "5000 digits"),
)
case("field-n-save-huge", config_text(sw("n_save: 11", "n_save: 1000000000")), where=("n_save",))
case("field-n-save-float", config_text(sw("n_save: 11", "n_save: 2.5")), where=("time.n_save",))
case("field-t1-negative", config_text(sw("t1: 1.0", "t1: -1.0")), where=("time.t1",))
case("field-t0-after-t1", config_text(sw("t0: 0.0", "t0: 5.0")), where=("time.t1", "> t0"))
case(
    "field-unknown-key",
    config_text(sw("mass: 2.0", "mass: 2.0\n  colour: red")),
    where=("model.colour",),
)
case(
    "field-unknown-curve",
    config_text(sw("piecewise_linear", "magic")),
    where=("model.traction.model",),
)
case(
    "field-unknown-signal",
    config_text(sw("signal: trapezoid", "signal: wave")),
    where=("model.torque.signal",),
)
case("field-unknown-solver", config_text(sw("name: Tsit5", "name: RK45")), where=("solver.name",))
case("field-rtol-zero", config_text(sw("rtol: 1e-6", "rtol: 0")), where=("solver.rtol",))
case("field-unknown-plot", config_text(sw("[fig4]", "[fig5]")), where=("output.plots[0]",))
case("field-dpi-huge", config_text(sw("dpi: 20", "dpi: 100000")), where=("output.dpi",))
case("field-experiment-unknown", config_text(sw("single_wheel", "tricycle")), where=("experiment",))
case("field-experiment-number", config_text(sw("single_wheel", "5")), where=("experiment",))
case(
    "field-experiment-missing",
    config_text(sw("experiment: single_wheel\n", "")),
    where=("experiment",),
)
case(
    "field-name-list",
    config_text(sw("name: hostile", "name: [1]")),
    where=("config.yaml:1", "name"),
)
case("field-long-key", config_text(SW + "k" * 5000 + ": 1\n"), where=("config.yaml:14",))
case("field-long-unknown-key", config_text(SW + "k" * 1000 + ": 1\n"), where=("unknown key",))

# ---- sweeps: sizes checked before any member is built --------------------------------

_GRID = "grid: {model.traction.mu_peak: [0.1, 0.8]}"


def _values(n: int) -> str:
    return "[" + ", ".join(f"{0.1 + 0.5 * k / n:.6f}" for k in range(n)) + "]"


case(
    "sweep-a-million-members",
    config_text(sw(_GRID, f"grid: {{model.mass: {_values(1000)}, model.radius: {_values(1000)}}}")),
    where=("sweep", "1000000 members", "JAXSLIP_MAX_MEMBERS"),
)
case(
    "sweep-ten-billion-members",
    config_text(
        sw(
            _GRID,
            "grid: {"
            + ", ".join(
                f"{p}: {_values(10)}"
                for p in (
                    "model.mass",
                    "model.radius",
                    "model.slip_eps",
                    "model.traction.mu_peak",
                    "model.traction.lambda_peak",
                    "model.torque.peak",
                    "model.torque.t_start",
                    "model.torque.t_rise",
                    "model.torque.t_hold",
                    "model.torque.t_fall",
                )
            )
            + "}",
        )
    ),
    where=("10000000000 members",),
)
case(
    "sweep-over-a-lowered-member-limit",
    config_text(sw(_GRID, f"grid: {{model.mass: {_values(20)}}}")),
    where=("config.yaml:", "sweep", "20 members"),
    env={"JAXSLIP_MAX_MEMBERS": "10"},
)
case(
    "sweep-memory-estimate",
    config_text(sw("n_save: 11", "n_save: 100000")),
    where=("sweep", "estimated", "JAXSLIP_MAX_MEMORY_MB"),
    env={"JAXSLIP_MAX_MEMORY_MB": "1"},
)
case(
    "memory-estimate-without-sweep",
    config_text(sw(f"sweep:\n  {_GRID}\n", "").replace("n_save: 11", "n_save: 1000000")),
    where=("time.n_save", "JAXSLIP_MAX_MEMORY_MB"),
    env={"JAXSLIP_MAX_MEMORY_MB": "10"},
)
case(
    "sweep-zip-unequal",
    config_text(sw(_GRID, "zip: {model.mass: [1, 2], model.radius: [0.3]}")),
    where=("sweep.zip['model.radius']", "equal lengths"),
)
case("sweep-empty-list", config_text(sw(_GRID, "grid: {model.mass: []}")), where=("model.mass",))
case("sweep-not-a-list", config_text(sw(_GRID, "grid: {model.mass: 5}")), where=("model.mass",))
case(
    "sweep-unknown-path",
    config_text(sw(_GRID, "grid: {model.mas: [1]}")),
    where=("unknown sweep path",),
)
case(
    "sweep-time-path", config_text(sw(_GRID, "grid: {time.t1: [1, 2]}")), where=("cannot be swept",)
)
case("sweep-grid-a-number", config_text(sw(_GRID, "grid: 5")), where=("sweep.grid",))
case("sweep-unknown-key", config_text(sw(_GRID, "gird: {}")), where=("sweep.gird",))
case(
    "sweep-bad-value",
    config_text(sw("[0.1, 0.8]", "[0.1, -3]")),
    where=("sweep.grid['model.traction.mu_peak'][1]",),
)

# ---- sampled signals must cover the run ----------------------------------------------


def _sampled(times: str, values: str) -> str:
    return sw(SW_TORQUE, f"{{signal: sampled, times: {times}, values: {values}}}")


case(
    "sampled-outside-the-run",
    config_text(_sampled("[10, 11]", "[1, 2]")),
    where=("model.torque.times", "[10, 11]", "[0, 1]"),
    one_problem=True,
)
case("sampled-ends-early", config_text(_sampled("[0, 0.5]", "[1, 2]")), where=("[0, 0.5]",))
case("sampled-starts-late", config_text(_sampled("[0.5, 2]", "[1, 2]")), where=("[0.5, 2]",))
case("sampled-decreasing", config_text(_sampled("[1, 0]", "[1, 2]")), where=("model.torque",))
case("sampled-unequal", config_text(_sampled("[0, 1]", "[1, 2, 3]")), where=("model.torque",))
case("sampled-nan", config_text(_sampled("[0, .nan]", "[1, 2]")), where=("model.torque.times[1]",))


def _sampled_file(path: str) -> Callable[[Path], str]:
    return lambda tmp: sw(
        SW_TORQUE, f"{{signal: sampled, file: '{path}', time_column: t, value_column: tau}}"
    )


def _write_then(name: str, text: str | bytes, then: Callable[[Path], str]):
    def make(tmp: Path) -> str:
        p = tmp / name
        p.write_bytes(text) if isinstance(text, bytes) else p.write_text(text)
        return then(tmp)

    return make


case(
    "sampled-file-outside-the-run",
    config_with(_write_then("tau.csv", "t,tau\n10,1\n11,2\n", _sampled_file("tau.csv"))),
    where=("model.torque.file", "[10, 11]"),
)
case(
    "sampled-file-dev-zero",
    config_with(_sampled_file("/dev/zero")),
    where=("model.torque.file", "/dev/zero"),
)
case(
    "sampled-file-secret",
    config_with(lambda t: _sampled_file(str(secret_file(t)))(t)),
    where=("model.torque", "notes.txt", "not a data file"),
    absent=(SECRET,),
)
case(
    "sampled-file-long-cell",
    config_with(
        _write_then("tau.csv", "t,tau\n0,1\n1," + "9" * 200_000 + "\n", _sampled_file("tau.csv"))
    ),
    where=("model.torque.file", "tau.csv:3", "JAXSLIP_MAX_CSV_CELL"),
)
case("sampled-file-missing", config_with(_sampled_file("nope.csv")), where=("nope.csv",))

# ---- data files ----------------------------------------------------------------------


def curve(data: str | Callable[[Path], str]) -> Callable[[Path], str]:
    return lambda tmp: CURVE.replace("DATA", f"'{data(tmp) if callable(data) else data}'")


def curve_with_csv(text: str | bytes, name: str = "data.csv") -> Callable[[Path], str]:
    return _write_then(name, text, curve(name))


case("data-dev-zero", config_with(curve("/dev/zero")), where=("data.file", "/dev/zero", "regular"))
case("data-dev-null", config_with(curve("/dev/null")), where=("data.file", "/dev/null"))
case("data-fifo", config_with(curve(lambda t: str(fifo(t)))), where=("data.file", "FIFO"))
case("data-directory", config_with(curve(".")), where=("data.file", "directory"))
case("data-missing", config_with(curve("nope.csv")), where=("data.file", "nope.csv", "not found"))
case(
    "data-secret",
    config_with(curve(lambda t: str(secret_file(t)))),
    where=("data.file", "notes.txt", "not a data file"),
    absent=(SECRET,),
)
case(
    "data-etc-passwd-relative",
    config_with(
        curve(lambda t: os.path.relpath("/etc/passwd", t))
        if Path("/etc/passwd").is_file()
        else lambda t: pytest.skip()
    ),
    where=("data.file", "/etc/passwd", "not a data file"),
    absent=("root:",),
)
case(
    "data-text-table",
    config_with(curve_with_csv("name,role\nalice,admin\nbob,user\n")),
    where=("data.file", "data.csv", "not a data file"),
    absent=("alice", "role"),
)
case(
    "data-the-config-itself",
    config_with(curve("config.yaml")),
    where=("data.file", "config.yaml"),
    absent=("burckhardt",),
)
case("data-header-only", config_with(curve_with_csv("slip,mu\n")), where=("data.file", "data.csv"))
case("data-empty", config_with(curve_with_csv("")), where=("data.file", "empty"))
case("data-binary", config_with(curve_with_csv(b"\x89PNG\r\n\x1a\n\x00\x00")), where=("UTF-8",))
case("data-latin1", config_with(curve_with_csv(b"slip,mu\n0,0\n0.1,\xe9\n")), where=("data.csv:3",))
case(
    "data-long-cell",
    config_with(curve_with_csv(GOOD_CSV + "0.9," + "1" * 200_000 + "\n")),
    where=("data.file", "data.csv:11", "JAXSLIP_MAX_CSV_CELL"),
)
case(
    "data-over-size-limit",
    config_with(curve_with_csv(GOOD_CSV * 50)),
    where=("data.file", "JAXSLIP_MAX_DATA_MB"),
    env={"JAXSLIP_MAX_DATA_MB": "0.001"},
)
case("data-nul-bytes", config_with(curve_with_csv(GOOD_CSV + "0.9,\x00\n")), where=("data.file",))
case("data-nan", config_with(curve_with_csv(GOOD_CSV + "0.9,nan\n")), where=("data.csv:11", "'mu'"))
case("data-inf", config_with(curve_with_csv(GOOD_CSV + "0.9,inf\n")), where=("data.csv:11",))
case(
    "data-text-cell",
    config_with(curve_with_csv(GOOD_CSV + "0.9,abc\n")),
    where=("not a number: 'abc'",),
)
case(
    "data-unbalanced-quote",
    config_with(curve_with_csv(GOOD_CSV + '0.9,"0.4\n1.0,0.5\n')),
    where=("data.file", "data.csv"),
)
case(
    "data-wrong-columns",
    config_with(curve_with_csv("x,y\n0,0\n1,1\n")),
    where=("columns are: x, y",),
)
case(
    "data-many-cells",
    config_with(curve_with_csv(GOOD_CSV + "0.9,0.4" + ",x" * 50_000 + "\n")),
    where=("data.csv:11",),
)
case(
    "data-sha256-mismatch",
    config_with(
        lambda t: curve_with_csv(GOOD_CSV)(t).replace(
            "{file: 'data.csv'}", "{file: 'data.csv', sha256: '" + "0" * 64 + "'}"
        )
    ),
    where=("data.sha256",),
)
case(
    "data-option-dev-zero",
    config_with(curve_with_csv(GOOD_CSV), extra=("--data", "/dev/zero")),
    where=("--data /dev/zero",),
)
case(
    "data-option-missing",
    config_with(curve_with_csv(GOOD_CSV), extra=("--data", "/nonexistent/x.csv")),
    where=("--data /nonexistent/x.csv", "not found"),
)
case(
    "data-option-directory",
    config_with(curve_with_csv(GOOD_CSV), extra=("--data", "/")),
    where=("--data /",),
)
case(
    "data-option-secret",
    lambda t: ["validate", *config_with(curve_with_csv(GOOD_CSV))(t)[1:], "--data", secret_file(t)],
    where=("notes.txt", "--data", "not a data file"),
    absent=(SECRET,),
)
case(
    "data-option-on-a-kind-without-data",
    lambda t: [*config_text(SW)(t), "--data", secret_file(t)],
    where=("reads no data file",),
    absent=(SECRET,),
)


# ---- .tir files ----------------------------------------------------------------------


def tir(path: str | Callable[[Path], str]) -> Callable[[Path], str]:
    return lambda tmp: TIR.replace("TIR", f"'{path(tmp) if callable(path) else path}'")


case(
    "tir-secret",
    config_with(tir(lambda t: str(secret_file(t)))),
    where=("tir_files[0]", "notes.txt", "not a .tir file"),
    absent=(SECRET,),
)
case("tir-dev-zero", config_with(tir("/dev/zero")), where=("tir_files[0]", "/dev/zero"))
case("tir-fifo", config_with(tir(lambda t: str(fifo(t)))), where=("tir_files[0]", "fifo"))
case("tir-directory", config_with(tir("/")), where=("tir_files[0]",))
case(
    "tir-over-size-limit",
    config_with(_write_then("big.tir", "[MODEL]\n" + "A = 1\n" * 2000, tir("big.tir"))),
    where=("tir_files[0]", "JAXSLIP_MAX_DATA_MB"),
    env={"JAXSLIP_MAX_DATA_MB": "0.001"},
)
case(
    "tir-etc-passwd",
    config_with(tir("/etc/passwd") if Path("/etc/passwd").is_file() else lambda t: pytest.skip()),
    where=("tir_files[0]", "/etc/passwd"),
    absent=("root:",),
)

# ---- the command line ------------------------------------------------------------------

case("usage-no-command", lambda t: [], where=("a command is required",))
case("usage-unknown-command", lambda t: ["frobnicate"], where=("invalid choice",))
case("usage-run-without-out", lambda t: ["run", "c.yaml"], where=("--out",))
case(
    "usage-force-and-resume",
    lambda t: ["run", "c.yaml", "--out", t, "--force", "--resume"],
    where=("--resume", "--force"),
)


def _config(tmp: Path, text: str = SW) -> Path:
    path = tmp / "config.yaml"
    path.write_text(text)
    return path


case(
    "usage-bad-executor",
    lambda t: ["run", _config(t), "--out", t / "out", "--executor", "gpu-farm"],
    where=("--executor",),
)
case(
    "usage-diagnose-of-another-kind",
    lambda t: ["diagnose", _config(t), "--out", t / "out"],
    where=("config.yaml", "experiment is 'single_wheel'"),
)
case(
    "usage-out-is-a-file",
    lambda t: ["run", _config(t), "--out", secret_file(t)],
    where=("--out", "not a directory"),
    absent=(SECRET,),
)
case(
    "usage-out-below-a-file",
    lambda t: ["run", _config(t), "--out", secret_file(t) / "sub"],
    where=("--out", "cannot create"),
)

# ---- the output folder (refused before anything is solved) --------------------------


def _no_solve(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*args, **kwargs):
        raise AssertionError("the run should have been refused before the solve")

    monkeypatch.setattr(single_wheel.SingleWheelExperiment, "run", refuse)


def _resolved(text: str) -> str:
    """``config.resolved.yaml`` as a run of the config ``text`` writes it."""
    from jaxslip.cli.output import dump_yaml
    from jaxslip.cli.plan import validate_config
    from jaxslip.cli.yaml_loader import load_yaml_text

    return dump_yaml(validate_config(load_yaml_text(text)[0]).resolved())


def _out_with(*names: str, resolved: str | None = None, summary: str | None = None):
    def build(tmp: Path) -> list:
        out = tmp / "out"
        out.mkdir()
        for name in names:
            if name.endswith("/"):
                (out / name).mkdir()
            else:
                (out / name).write_text("x")
        if resolved is not None:
            (out / store.RESOLVED).write_text(resolved)
        if summary is not None:
            (out / store.SUMMARY).write_text(summary)
        path = tmp / "config.yaml"
        path.write_text(SW)
        return ["run", path, "--out", out, "-q"]

    return build


case(
    "out-summary-is-a-folder",
    _out_with("summary.json/"),
    where=("summary.json", "is a folder"),
    patch=_no_solve,
)
case(
    "out-resolved-is-a-folder",
    _out_with("config.resolved.yaml/"),
    where=("config.resolved.yaml", "is a folder"),
    patch=_no_solve,
)
case(
    "out-trajectories-is-a-file",
    _out_with("trajectories.zarr"),
    where=("trajectories.zarr", "is a file"),
    patch=_no_solve,
)
case("out-plot-is-a-folder", _out_with("fig4.png/"), where=("fig4.png",), patch=_no_solve)
case(
    "out-another-configs-results",
    _out_with(resolved=_resolved(SW.replace("mass: 2.0", "mass: 3.0")), summary="{}"),
    where=("belongs to a different config (differs in: model.mass)", "--force"),
    patch=_no_solve,
)
case(
    "out-another-experiments-results",
    _out_with(resolved=CURVE.replace("DATA", "x.csv"), summary="{}"),
    where=("belongs to a different config", "experiment"),
    patch=_no_solve,
)
case(
    "out-results-of-an-unknown-config",
    _out_with(summary='{"status": "success"}'),
    where=("unknown config", "summary.json"),
    patch=_no_solve,
)
case(
    "out-unreadable-resolved-config",
    _out_with(resolved="name: [1,\n", summary="{}"),
    where=("config.resolved.yaml", "cannot be read"),
    patch=_no_solve,
)
case(
    "out-resolved-config-is-a-bomb",
    _out_with(resolved=_bomb(), summary="{}"),
    where=("config.resolved.yaml", "cannot be read"),
    patch=_no_solve,
)
case(
    "out-resume-of-another-config",
    lambda t: [*_out_with(resolved=_resolved(SW.replace("t1: 1.0", "t1: 2.0")))(t), "--resume"],
    where=("(differs in: time.t1)", "--resume"),
    patch=_no_solve,
)


def _locked(tmp: Path) -> list:
    argv = _out_with()(tmp)
    fd = os.open(tmp / "out" / runner.LOCK, os.O_RDWR | os.O_CREAT)
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    os.write(fd, b"4242\n")
    _OPEN_FDS.append(fd)  # another "run" holds the lock during the command
    return argv


_OPEN_FDS: list[int] = []

case(
    "out-in-use-by-another-run",
    _locked,
    where=("out is in use by another jaxslip run (pid 4242)",),
    patch=_no_solve,
    check=lambda t, err: None if not (t / "out" / store.RESOLVED).exists() else 1 / 0,
)

# ---- faults while running: the solve is a stub, a write fails --------------------------

PNG = b"\x89PNG\r\n\x1a\n"


def _stub_solve(monkeypatch: pytest.MonkeyPatch) -> None:
    """A run without an ODE solve: a dataset of zeros, every member successful."""
    import xarray as xr

    def run(self, plan, prepared, reporter):
        n, t = len(plan.members), plan.config.time
        ts = np.linspace(t.t0, t.t1, t.n_save)
        ds = xr.Dataset(
            {"x": (("member", "time"), np.zeros((n, ts.size)))},
            coords={"member": np.arange(n), "time": ts},
        )
        return RunResult(ds, [MemberStatus(True, "successful")] * n, [{}] * n, {})

    def plot(self, name, plan, result, path, dpi):
        Path(path).write_bytes(PNG)

    monkeypatch.setattr(single_wheel.SingleWheelExperiment, "run", run)
    monkeypatch.setattr(single_wheel.SingleWheelExperiment, "plot", plot)


def _and(*patches):
    def patch(monkeypatch):
        for p in patches:
            p(monkeypatch)

    return patch


def _failing(module, name: str, error: OSError):
    def patch(monkeypatch):
        def fail(*args, **kwargs):
            raise error

        monkeypatch.setattr(module, name, fail)

    return patch


def _kept(*names: str):
    def check(tmp: Path, err: str) -> None:
        for name in names:
            assert (tmp / "out" / name).exists(), name
        assert not (tmp / "out" / runner.LOCK).exists()  # the lock is gone with the run

    return check


case(
    "fault-read-only-folder",
    config_text(SW, cmd="run"),
    code=1,
    where=("out/trajectories.zarr", "Permission denied", "write_data"),
    patch=_and(
        _stub_solve,
        _failing(
            runner, "write_zarr", PermissionError(13, "Permission denied", "out/trajectories.zarr")
        ),
    ),
    check=_kept(store.RESOLVED),
)
case(
    "fault-disk-full-summary",
    config_text(SW, cmd="run"),
    code=1,
    where=("out/summary.json", "No space left on device"),
    patch=_and(
        _stub_solve,
        _failing(
            runner, "atomic_write_json", OSError(28, "No space left on device", "out/summary.json")
        ),  # fmt: skip
    ),
    check=_kept(store.RESOLVED, store.TRAJECTORIES),
)
case(
    "fault-disk-full-plot",
    config_text(SW, cmd="run"),
    code=1,
    where=("plot fig4", "No space left on device"),
    patch=_and(
        _stub_solve,
        lambda mp: mp.setattr(
            single_wheel.SingleWheelExperiment,
            "plot",
            lambda *a: (_ for _ in ()).throw(OSError(28, "No space left on device")),
        ),
    ),
    check=lambda t, err: (
        _kept(store.RESOLVED, store.TRAJECTORIES, store.SUMMARY)(t, err),
        _last_line_not_success(err),
    ),
)


def _last_line_not_success(err: str) -> None:
    last = err.strip().splitlines()[-1]
    assert "success" not in last.split(":")[1], last
    assert "plots failed" in last, last


def _summary_becomes_a_folder(monkeypatch: pytest.MonkeyPatch) -> None:
    real = runner.write_zarr

    def write_then_block(ds, path):
        real(ds, path)
        (path.parent / store.SUMMARY).mkdir()  # someone makes summary.json a folder

    monkeypatch.setattr(runner, "write_zarr", write_then_block)


case(
    "fault-summary-is-made-a-folder-during-the-run",
    config_text(SW, cmd="run"),
    code=1,
    where=("summary.json", "Is a directory"),
    patch=_and(_stub_solve, _summary_becomes_a_folder),
    check=_kept(store.RESOLVED, store.TRAJECTORIES),
)
case(
    "fault-internal-error",
    config_text(SW),
    code=1,
    where=("internal error: RuntimeError: kaboom", "--debug"),
    patch=lambda mp: mp.setattr(
        runner, "validate_config", lambda *a, **k: (_ for _ in ()).throw(RuntimeError("kaboom"))
    ),
    one_problem=True,
)
case(
    "fault-internal-error-debug",
    lambda t: ["--debug", *config_text(SW)(t)],
    code=1,
    where=("internal error: RuntimeError: kaboom",),
    patch=lambda mp: mp.setattr(
        runner, "validate_config", lambda *a, **k: (_ for _ in ()).throw(RuntimeError("kaboom"))
    ),
    traceback=True,
)
case(
    "fault-recursion-error",
    config_text(SW),
    code=1,
    where=("internal error: RecursionError",),
    patch=lambda mp: mp.setattr(
        runner, "load_yaml", lambda *a, **k: (_ for _ in ()).throw(RecursionError("deep"))
    ),
)


def _force_replaces(tmp: Path) -> list:
    """An earlier run of another config, with a plot this run does not draw."""
    out = tmp / "out"
    out.mkdir()
    (out / store.RESOLVED).write_text(_resolved(SW.replace("mass: 2.0", "mass: 3.0")))
    (out / store.SUMMARY).write_text('{"files": {"plots": ["old.png"]}}')
    (out / "old.png").write_bytes(PNG)
    (out / "fig4.png").write_bytes(b"stale")
    (out / "mine.txt").write_text("the user's own file")
    path = tmp / "config.yaml"
    path.write_text(SW)
    return ["run", path, "--out", out, "-q", "--force"]


def _replaced(tmp: Path, err: str) -> None:
    out = tmp / "out"
    assert not (out / "old.png").exists()
    assert (out / "fig4.png").read_bytes() == PNG
    assert (out / "mine.txt").exists()  # not an output of jaxslip: kept
    assert "mass: 2.0" in (out / store.RESOLVED).read_text()


case("out-force-replaces-another-run", _force_replaces, code=0, patch=_stub_solve, check=_replaced)


def _hostile_summary(force: bool):
    """An earlier run of this config whose summary.json names files that are no plots
    (the config itself, a path outside the folder) and has entries of the wrong type."""

    def build(tmp: Path) -> list:
        out = tmp / "out"
        out.mkdir()
        (out / store.RESOLVED).write_text(_resolved(SW))
        (out / store.SUMMARY).write_text(
            '{"files": ["config.yaml", {"plots": "../outside.png"}], '
            '"plots_requested": ["config.yaml", "../outside.png", 5, null]}'
        )
        (tmp / "outside.png").write_bytes(PNG)
        path = out / "config.yaml"
        path.write_text(SW)
        return ["run", path, "--out", out, "-q", *(["--force"] if force else [])]

    return build


def _nothing_else_removed(tmp: Path, err: str) -> None:
    assert (tmp / "out" / "config.yaml").is_file() and (tmp / "outside.png").is_file()
    assert (tmp / "out" / "fig4.png").read_bytes() == PNG


for _force in (False, True):
    case(
        f"out-hostile-summary{'-force' if _force else ''}",
        _hostile_summary(_force),
        code=0,
        patch=_stub_solve,
        check=_nothing_else_removed,
    )


# --------------------------------------------------------------------------------------
# The test

_PEAK_RSS_MB = 1536  # above the test process's own peak before the first case
_SECONDS = 10


@pytest.fixture(scope="module")
def rss_baseline():
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


@pytest.fixture
def alarm():
    """A case that hangs fails (after 30 s) instead of stalling the suite."""

    def timeout(signum, frame):
        raise TimeoutError("the case hung")

    old = signal.signal(signal.SIGALRM, timeout)
    signal.alarm(30)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, old)


@pytest.mark.parametrize("name", list(CASES))
def test_hostile_input(name, tmp_path, capsys, monkeypatch, rss_baseline, alarm):
    c = CASES[name]
    for k in list(os.environ):
        if k.startswith("JAXSLIP_MAX_") or k == "JAXSLIP_DEBUG":
            monkeypatch.delenv(k)
    for k, v in c.env.items():
        monkeypatch.setenv(k, v)
    monkeypatch.chdir(tmp_path)
    try:
        argv = [str(a) for a in c.build(tmp_path)]
        if c.patch is not None:
            c.patch(monkeypatch)
        start = time.monotonic()
        code = main(argv)
        elapsed = time.monotonic() - start
        out, err = capsys.readouterr()
    finally:
        while _OPEN_FDS:
            os.close(_OPEN_FDS.pop())
        while _SOCKETS:
            s, p = _SOCKETS.pop()
            s.close()
            p.unlink(missing_ok=True)
    assert code == c.code, (code, err)
    assert ("Traceback" in err) == c.traceback, err
    lines = err.strip().splitlines()
    if c.code != 0:
        assert any(ln.startswith("jaxslip") and "error" in ln for ln in lines), err
    for part in c.where:
        assert part in err, (part, err)
    for part in c.absent:
        assert part not in err and part not in out, (part, err)
    if c.one_problem:
        problems = [ln for ln in lines if not ln.startswith("jaxslip:")]
        assert len(problems) <= 1, err
    if c.check is not None:
        c.check(tmp_path, err)
    assert elapsed < _SECONDS, f"{name} took {elapsed:.1f} s"
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    assert peak < rss_baseline + _PEAK_RSS_MB, f"peak RSS {peak:.0f} MB"


def test_there_are_at_least_a_hundred_cases():
    assert len(CASES) >= 100, len(CASES)


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_output_folder_made_read_only_during_the_run(tmp_path, capsys, monkeypatch):
    _stub_solve(monkeypatch)
    real = runner.write_zarr

    def read_only_then_write(ds, path):
        os.chmod(path.parent, 0o500)
        return real(ds, path)

    monkeypatch.setattr(runner, "write_zarr", read_only_then_write)
    config = tmp_path / "config.yaml"
    config.write_text(SW)
    try:
        code = main(["run", str(config), "--out", str(tmp_path / "out"), "-q"])
    finally:
        os.chmod(tmp_path / "out", 0o700)
    err = capsys.readouterr().err
    assert code == 1 and "Traceback" not in err
    assert "Permission denied" in err and "out" in err
    assert (tmp_path / "out" / store.RESOLVED).is_file()


def test_same_config_runs_again_into_its_folder(tmp_path, capsys, monkeypatch):
    """Rerunning a config into its own folder (or resuming it) is not refused, and the
    earlier run's plots that it no longer draws are removed."""
    _stub_solve(monkeypatch)
    config = tmp_path / "config.yaml"
    config.write_text(SW)
    out = tmp_path / "out"
    assert main(["run", str(config), "--out", str(out), "-q"]) == 0
    assert (out / "fig4.png").is_file()
    config.write_text(SW.replace("[fig4]", "[]").replace("name: hostile", "name: renamed"))
    assert main(["run", str(config), "--out", str(out), "-q", "--resume"]) == 0
    assert not (out / "fig4.png").exists()
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert sorted(p.name for p in out.iterdir()) == [
        store.RESOLVED,
        store.SUMMARY,
        store.TRAJECTORIES,
    ]
