"""The ``jaxslip`` command: ``jaxslip run CONFIG --out DIR`` and ``jaxslip validate CONFIG``."""

from __future__ import annotations

import argparse
import os
import sys
import traceback
from collections.abc import Sequence

from jaxslip.cli.errors import EXIT_FAULT, EXIT_USAGE, CliError
from jaxslip.io.limits import limits_help

__all__ = ["main", "build_parser"]

_EXIT_STATUS = """\
exit status:
  0  success
  1  the run finished but some member's solve failed (summary.json status "partial"
     or "failed"; all outputs are still written), or a plot failed ("plots_error");
     or a fault while running: an output that cannot be written (a read-only folder,
     a full disk; one line naming the path), an internal error (one line; --debug
     shows the traceback)
  2  a config or usage error (each problem on one line of stderr, with its dotted path),
     an input over a limit (see limits), an output folder in use by another run or
     holding another config's results
"""

_OUT_DIR = """\
the output folder:
  A run locks DIR (DIR/.jaxslip.lock, removed when it ends): a second run into DIR is
  refused while the first one writes. A DIR holding an earlier run's results is used
  only for the same config (every key but name, description, executor and the plot
  options): the run is repeated, or resumed where the kind can (the robot's sweep.zarr;
  --resume says so explicitly). Another config's results are refused unless --force,
  which first removes the earlier outputs (plots included).
"""

_CONFIG_SHAPE = """\
config (YAML; unknown keys are errors; `1e-6` is a float):
  name: single_wheel_fig4
  experiment: single_wheel            # the experiment kind
  model:                              # the experiment kind's model section
    mass: 2.0                         # kg
    traction: {model: piecewise_linear, mu_peak: 0.3}
    torque: {signal: trapezoid, peak: 2.0, t_start: 0.5, t_rise: 1.0, t_hold: 2.0, t_fall: 1.0}
  initial_state: {x: 0, v: 0, theta: 0, thetadot: 0}
  time: {t0: 0.0, t1: 6.0, n_save: 601}           # s
  solver: {name: Kvaerno5, rtol: 1e-8, atol: 1e-10, max_steps: 16384}
  sweep:                              # members, solved in one vmapped call
    grid: {model.traction.mu_peak: [0.1, 0.3, 0.8]}   # dotted paths; product grid
    zip: {}                           # paths varied together (equal-length lists)
  output: {plots: [fig4], dpi: 150}
"""


_NAMES = """\
names and keys a config may use (jaxslip list WHAT [--json]):
  kinds        experiment kinds          curves       traction curves
  signals      input signals             controllers  control laws and gains
  references   reference paths           vehicles     the model sections' keys
  effects      physical effects          solvers      ODE solvers and their keys
"""


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``jaxslip`` command."""
    from jaxslip import __version__

    fmt = argparse.RawDescriptionHelpFormatter
    parser = argparse.ArgumentParser(
        prog="jaxslip",
        description=(
            "Run and check jaxslip experiments described in YAML configs.\n\n"
            "  jaxslip validate CONFIG.yaml        check a config (nothing is solved)\n"
            "  jaxslip run CONFIG.yaml --out DIR   run it and write its outputs into DIR\n"
            "  jaxslip list curves                 list what a config may name (curves, signals,\n"
            "                                      controllers, vehicles, effects, solvers, ...)"
        ),
        epilog=_CONFIG_SHAPE + "\n" + _EXIT_STATUS,
        formatter_class=fmt,
    )
    parser.add_argument("--version", action="version", version=f"jaxslip {__version__}")
    debug_help = "show the traceback of an unexpected error (also: JAXSLIP_DEBUG=1)"
    parser.add_argument("--debug", action="store_true", help=debug_help)
    sub = parser.add_subparsers(
        dest="command", metavar="{run,validate,diagnose,design,list,effects}"
    )

    def add_debug(p: argparse.ArgumentParser) -> None:
        # Also after the command; SUPPRESS keeps a --debug given before it.
        p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help=debug_help)

    def add_cache_options(p: argparse.ArgumentParser) -> None:
        group = p.add_mutually_exclusive_group()
        group.add_argument(
            "--cache-dir",
            metavar="CACHE",
            default=None,
            help="keep compiled programs in CACHE (default: $JAXSLIP_CACHE_DIR, else the "
            "user cache folder, e.g. ~/.cache/jaxslip/jax): a rerun of a config skips "
            "most of its compilation",
        )
        group.add_argument(
            "--no-cache",
            action="store_true",
            help="compile everything afresh and keep nothing (also: JAXSLIP_NO_CACHE=1)",
        )

    def add_verbosity(p: argparse.ArgumentParser) -> None:
        group = p.add_mutually_exclusive_group()
        group.add_argument(
            "--quiet", "-q", action="store_true", help="no progress messages (errors still shown)"
        )
        group.add_argument(
            "--verbose",
            "-v",
            action="store_true",
            help="a progress line for every item of a loop, every Levenberg-Marquardt step of "
            "a dynamics fit (whose program is then compiled without the cache) and a "
            "still-running line every 5 s (default: a bar on a terminal, else a line every "
            "5 s; a silent stage says it is still running every 30 s)",
        )

    def add_out_options(p: argparse.ArgumentParser) -> None:
        add_cache_options(p)
        p.add_argument(
            "--cpu-cores",
            type=_cpu_cores,
            metavar="N",
            default=_cpu_cores(os.environ.get("JAXSLIP_CPU_CORES", "1")),
            help="compute on the N least busy CPU cores, or all (default 1, also: "
            "$JAXSLIP_CPU_CORES): XLA splits jaxslip's many small steps over threads that "
            "mostly wait on each other, so one core is as fast or faster and keeps its speed "
            "beside a busy process (experiments/bench_cpu_cores.py); executors with worker "
            "processes get every core back for their workers",
        )
        group = p.add_mutually_exclusive_group()
        group.add_argument(
            "--force",
            action="store_true",
            help="DIR may hold another config's results: remove them first (plots included)",
        )
        group.add_argument(
            "--resume",
            action="store_true",
            help="continue the earlier run of this same config in DIR (refused for another "
            "config's results); the robot kind resumes its unfinished sweep chunks, diagnose "
            "continues after its last finished round (from diagnosis.ckpt), the other kinds "
            "run again from the start",
        )

    run = sub.add_parser(
        "run",
        help="run an experiment config and write its outputs",
        description=(
            "Validate CONFIG (every sweep member), then solve the members vmapped (the\n"
            "robot kind: in fixed-size chunks through jaxslip.sweep) and write into DIR:\n"
            "  config.resolved.yaml  the validated config with every default filled in\n"
            "  trajectories.zarr     xarray Dataset, dims (member, time): states, derived\n"
            "                        outputs, a `status` per member, swept parameters as\n"
            "                        coordinates (xarray.open_zarr(DIR/trajectories.zarr))\n"
            "  sweep.zarr            (robot) the chunked sweep store: metrics and status per\n"
            "                        member, a done flag per chunk; rerunning `jaxslip run`\n"
            "                        on the same DIR resumes unfinished chunks\n"
            "  summary.json          status, per-member status and key figures, versions,\n"
            "                        wall times (written atomically)\n"
            "  NAME.png              the plots of output.plots (NAME.svg or .pdf with\n"
            "                        output.format; drawn after the data is written; a\n"
            "                        failing plot is reported, nothing is lost)\n"
            "  fit_tir.md, .csv      (fit_tir) the table of fit errors and fitted peaks\n\n"
            "Kinds that read data (fit_curve, fit_dynamics) name a CSV file in data.file,\n"
            "relative to the config; --data PATH (relative to the current folder) replaces\n"
            "it, and config.resolved.yaml records the file read (absolute path, sha256). A\n"
            "bad data file is an error naming the file, line, data row and column."
        ),
        epilog=_NAMES + "\n" + _OUT_DIR + "\n" + limits_help() + "\n" + _EXIT_STATUS,
        formatter_class=fmt,
    )
    run.add_argument("config", metavar="CONFIG.yaml", help="the experiment config")
    run.add_argument(
        "--out", "-o", required=True, metavar="DIR", help="output directory (created if missing)"
    )
    run.add_argument(
        "--data",
        metavar="PATH",
        help="data file replacing the config's data.file (relative to the current folder; "
        "the config's own data.file is relative to the config's folder)",
    )
    run.add_argument(
        "--executor",
        metavar="SPEC",
        help="replace the config's executor section: in_process, processes[:N], dask "
        "(a local cluster), dask:local[:N] or dask:ADDRESS (tcp://host:8786)",
    )
    add_verbosity(run)
    add_out_options(run)
    add_debug(run)
    run.set_defaults(handler=_run)

    validate = sub.add_parser(
        "validate",
        help="check a config without running it",
        description=(
            "Check CONFIG: read it, validate every section and every sweep member, and\n"
            "build the models (so the models' own range checks run). Every problem is\n"
            "printed on its own line with the dotted path of its field."
        ),
        epilog=_CONFIG_SHAPE + "\n" + _NAMES + "\n" + limits_help() + "\n" + _EXIT_STATUS,
        formatter_class=fmt,
    )
    validate.add_argument("config", metavar="CONFIG.yaml", help="the experiment config")
    validate.add_argument(
        "--print-resolved",
        action="store_true",
        help="print the resolved config (every default filled in) to stdout",
    )
    validate.add_argument(
        "--data", metavar="PATH", help="data file replacing the config's data.file (as for run)"
    )
    validate.add_argument("--quiet", "-q", action="store_true", help="print nothing on success")
    add_debug(validate)
    validate.set_defaults(handler=_validate)

    def kind_command(name: str, help: str, description: str) -> argparse.ArgumentParser:
        """A command that runs configs of one experiment kind (as `run` does)."""
        epilog = _OUT_DIR + "\n" + limits_help() + "\n" + _EXIT_STATUS
        p = sub.add_parser(
            name, help=help, description=description, epilog=epilog, formatter_class=fmt
        )
        p.add_argument("config", metavar="CONFIG.yaml", help=f"a config with experiment: {name}")
        p.add_argument(
            "--out",
            "-o",
            required=True,
            metavar="DIR",
            help="output directory (created if missing)",
        )
        return p

    diag = kind_command(
        "diagnose",
        help="find the physical effects a model misses in measured runs",
        description=(
            "Run a `diagnose` config (experiment: diagnose; the same as `jaxslip run` on it):\n"
            "calibrate the baseline on the training runs, locate where it disagrees with\n"
            "the data, screen the effect library (jaxslip effects), add the effects that\n"
            "explain the gap and stop at the noise floor. Writes into DIR, besides the\n"
            "files of `jaxslip run`:\n"
            "  report.md     verdict, gaps before/after, rounds, windows, identifiability\n"
            "  rounds.jsonl  one line per finished screening round (kept if interrupted)\n"
            "  summary.json  named_effects, gap_before, gap_after, verdict, ...; while the\n"
            "                diagnosis runs, status running and the finished rounds\n"
            "  diagnosis.ckpt  the state after the last finished step, while unfinished:\n"
            "                a rerun on the same DIR (or --resume) continues from it"
        ),
    )
    diag.add_argument(
        "--executor",
        metavar="SPEC",
        help="where the candidate fits run (as for run): in_process, processes[:N], dask, "
        "dask:local[:N] or dask:ADDRESS",
    )
    add_verbosity(diag)
    diag.add_argument(
        "--max-time",
        type=float,
        metavar="SECONDS",
        help="a wall-clock budget (compilation included; replaces the config's max_time): "
        "checked after the calibration and after each round, the diagnosis then ends with "
        "status stopped and what it found so far",
    )
    add_out_options(diag)
    add_debug(diag)
    diag.set_defaults(handler=_diagnose)

    des = kind_command(
        "design",
        help="design the run that separates candidate models (or pins parameters)",
        description=(
            "Run a `design` config (experiment: design; the same as `jaxslip run` on it):\n"
            "find, by gradient through the solves, the torque profile within the rig's\n"
            "limits that best separates the candidate models (a diagnosis's ambiguous\n"
            "finding, or a list), or pins a model's parameters. Writes into DIR, besides\n"
            "the files of `jaxslip run`:\n"
            "  input.csv      the designed run: t (s), torque (N m) at the sample rate\n"
            "  predicted.csv  each candidate's channels under it\n"
            "  summary.json   the criterion and the separation, beside a reference chirp's"
        ),
    )
    add_verbosity(des)
    add_out_options(des)
    add_debug(des)
    des.set_defaults(handler=_design, executor=None)

    lister = sub.add_parser(
        "list",
        help="list what a config may name: kinds, curves, signals, controllers, ...",
        description="List the names a config may use, each with its keys (allowed values "
        "with units, default, meaning), read from the schemas that validate configs.",
        epilog=_NAMES,
        formatter_class=fmt,
    )
    lister.add_argument(
        "what", choices=_LIST_CHOICES, metavar="WHAT", help=", ".join(_LIST_CHOICES)
    )
    lister.add_argument("--json", action="store_true", help="print them as JSON")
    add_debug(lister)
    lister.set_defaults(handler=_list)

    effects = sub.add_parser(
        "effects",
        help="list the physical effects that can augment a model",
        description=(
            "List jaxslip's library of named, parameterised physical effects\n"
            "(jaxslip.vehicles.effects): id, one-line physics, parameters with units."
        ),
        formatter_class=fmt,
    )
    effects.add_argument("--json", action="store_true", help="print them as JSON")
    add_debug(effects)
    effects.set_defaults(handler=_effects)
    return parser


def _effects(args: argparse.Namespace) -> int:
    from jaxslip.vehicles.effects import list_effects

    infos = list_effects()
    if args.json:
        import json

        print(json.dumps(infos, indent=2))
        return 0
    for info in infos:
        print(f"{info['id']}  ({info['kind']})\n    {info['description']}")
        for name, what in info["parameters"].items():
            print(f"    {name}: {what}")
        if info["states"]:
            print(f"    adds states: {', '.join(info['states'])}")
        if info["excitation"]:
            print(f"    excited by: {info['excitation']}")
    return 0


_LIST_CHOICES = (
    "kinds",
    "curves",
    "signals",
    "controllers",
    "references",
    "vehicles",
    "effects",
    "solvers",
)


def _list(args: argparse.Namespace) -> int:
    from jaxslip.cli.reference import catalogue, format_catalogue

    entries = catalogue(args.what)
    if args.json:
        import dataclasses
        import json

        def plain(e):
            keys = [
                {k: v for k, v in dataclasses.asdict(key).items() if k != "section"}
                for key in e.get("keys", [])
            ]
            return {**e, "keys": keys}

        print(json.dumps([plain(e) for e in entries], indent=2))
    else:
        sys.stdout.write(format_catalogue(args.what, entries))
    return 0


def _run(args: argparse.Namespace) -> int:
    return _run_command(args, data=args.data)


def _cpu_cores(text: str) -> int | None:
    """``--cpu-cores``: a positive integer, or ``all`` (``None``: XLA's default)."""
    if text == "all":
        return None
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer or all, got {text!r}")
    return n


def _run_command(args: argparse.Namespace, **options) -> int:
    """``run_config`` with the options that ``run`` and ``diagnose`` share."""
    from jaxslip._cpu import use_cpu_cores  # first: before anything starts JAX's backend

    reporter_kw = dict(quiet=args.quiet, debug=args.debug, verbose=args.verbose)
    cores = use_cpu_cores(args.cpu_cores, strict=False)  # None: JAX already runs here
    from jaxslip.cli.cache import enable

    enable(args.cache_dir, args.no_cache)
    from jaxslip.cli.runner import Reporter, run_config

    reporter = Reporter(**reporter_kw)
    if cores is not None:
        reporter.info(
            f"computing on CPU core{'s' * (len(cores) > 1)} {', '.join(map(str, cores))} "
            "(--cpu-cores all: XLA's threads on every core)"
        )
    return run_config(
        args.config,
        args.out,
        reporter,
        executor=args.executor,
        force=args.force,
        resume=args.resume,
        **options,
    )


def _check_kind(config: str, kind: str) -> None:
    """Refuse a config of another experiment kind than the command's."""
    from jaxslip.cli.errors import UsageError
    from jaxslip.cli.yaml_loader import load_yaml

    data = load_yaml(config)[0]
    got = data.get("experiment") if isinstance(data, dict) else None
    if got != kind:
        raise UsageError(
            f"{config}: experiment is {got!r}; `jaxslip {kind}` runs configs with "
            f"experiment: {kind} (use `jaxslip run` for the others)"
        )


def _diagnose(args: argparse.Namespace) -> int:
    _check_kind(args.config, "diagnose")
    overrides = None if args.max_time is None else {"max_time": args.max_time}
    return _run_command(args, overrides=overrides)


def _design(args: argparse.Namespace) -> int:
    _check_kind(args.config, "design")
    return _run_command(args)


def _validate(args: argparse.Namespace) -> int:
    from jaxslip.cli.output import dump_yaml
    from jaxslip.cli.runner import Reporter, load_plan

    plan, _ = load_plan(args.config, Reporter(quiet=True), data=args.data)
    if args.print_resolved:
        sys.stdout.write(dump_yaml(plan.resolved()))
    elif not args.quiet:
        n = len(plan.members)
        labels = "; ".join(plan.label(m) for m in plan.members[:6])
        more = f"; ... ({n - 6} more)" if n > 6 else ""
        print(
            f"{args.config}: OK (experiment {plan.config.experiment}, "
            f"{n} member{'s' * (n != 1)}: {labels}{more})"
        )
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``jaxslip`` console script; returns the exit status.

    Config and usage errors print one line per problem on stderr (no traceback) and
    return 2; a run whose solves partly or wholly failed returns 1, and so does a fault
    while running (an output that cannot be written: one line naming the path) or any
    unexpected error (one line; ``--debug`` or ``JAXSLIP_DEBUG=1`` adds the traceback).
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as e:  # --help, --version, or argparse's own usage errors
        return e.code if isinstance(e.code, int) else (0 if e.code is None else EXIT_USAGE)
    if args.command is None:
        parser.print_usage(sys.stderr)
        print(
            "jaxslip: error: a command is required: run, validate, diagnose, design, list or "
            "effects",
            file=sys.stderr,
        )
        return EXIT_USAGE
    debug = bool(getattr(args, "debug", False) or os.environ.get("JAXSLIP_DEBUG"))
    args.debug = debug
    try:
        return args.handler(args)
    except CliError as e:
        if debug:
            traceback.print_exc()
        for line in e.lines():
            print(line, file=sys.stderr)
        return e.exit_code
    except KeyboardInterrupt:
        print("jaxslip: interrupted", file=sys.stderr)
        return 130
    except Exception as e:  # a fault, or a bug: one line, the traceback with --debug
        if debug:
            traceback.print_exc()
        print(_fault_line(e, debug), file=sys.stderr)
        return EXIT_FAULT


def _fault_line(e: BaseException, debug: bool) -> str:
    more = "" if debug else "; rerun with --debug for the traceback"
    if isinstance(e, MemoryError):
        return f"jaxslip: error: out of memory{more}"
    if isinstance(e, OSError) and (e.filename is not None or e.filename2 is not None):
        name = e.filename2 if e.filename2 is not None else e.filename
        return f"jaxslip: error: {name}: {e.strerror or e}{more}"
    text = " ".join(str(e).split())
    if len(text) > 300:
        text = text[:297] + "..."
    return f"jaxslip: internal error: {type(e).__name__}: {text}{more}"


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
