"""MkDocs hooks: the pages generated from the code at build time.

* ``reference/config.md``: every config key, from the pydantic schemas
  (:func:`jaxslip.cli.reference.config_reference`);
* ``reference/cli.md``: the help page of every command (the argparse parser itself);
* ``reference/api/*.md``: one page per subpackage, every public module (mkdocstrings);
* ``changelog.md``: ``CHANGELOG.md``;
* ``assets/results/*``: the figures under ``experiments/results``.
"""

from __future__ import annotations

import contextlib
import io
import pkgutil
import re
from pathlib import Path

from mkdocs.structure.files import File

ROOT = Path(__file__).resolve().parents[1]

# Bottom up, as the layers import each other (pyproject.toml's contracts).
PACKAGES = {
    "tires": "Tire and traction models: slip, traction curves, `.tir` files and the Magic Formula.",
    "vehicles": "Vehicles: the single wheel, the omni robot, the backhoe loader, inputs, roads, "
    "physical effects and effect-augmented models.",
    "control": "Control laws, references, the closed loop, tracking metrics, error dynamics.",
    "simulation": "Solving: `simulate`, Rosenbrock solvers, sweeps and executors, synthetic runs.",
    "identification": "Curve fits, dynamics fits, `.tir` fits, gain tuning, the loader's "
    "optimisation, the diagnosis.",
    "sensing": "Ultrasonic sensing (EERUF) and obstacle avoidance.",
    "design": "The run that separates candidate models or pins parameters.",
    "io": "Measured runs from CSV files, tables, limits, results on disk.",
    "plot": "Every figure, as a matplotlib `Figure` of library results.",
}


def _modules(package: str) -> list[str]:
    path = ROOT / "jaxslip" / package
    return [
        f"jaxslip.{package}.{m.name}"
        for m in pkgutil.iter_modules([str(path)])
        if not m.name.startswith("_")
    ]


def _api_pages() -> dict[str, str]:
    pages = {}
    index = [
        "# API reference",
        "",
        "Generated from the docstrings. Each subpackage imports only those above it in this",
        "list; the common entry points are also at the top level (`jaxslip.simulate`,",
        "`jaxslip.sweep`, `jaxslip.fit_dynamics`, `jaxslip.diagnose`, ...).",
        "",
    ]
    for pkg, what in PACKAGES.items():
        index.append(f"- [`jaxslip.{pkg}`]({pkg}.md): {what}")
        body = [f"# `jaxslip.{pkg}`", "", what, ""]
        for mod in _modules(pkg):
            body += [f"::: {mod}", ""]
        pages[f"reference/api/{pkg}.md"] = "\n".join(body)
    pages["reference/api/index.md"] = "\n".join(index) + "\n"
    return pages


def _cli_page() -> str:
    from jaxslip.cli.main import build_parser

    parser = build_parser()
    out = ["# Command line", "", "The help page of every `jaxslip` command, as printed.", ""]
    texts = [("jaxslip", parser.format_help())]
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    for name, p in sub.choices.items():
        texts.append((f"jaxslip {name}", p.format_help()))
    for title, text in texts:
        out += [f"## `{title}`", "", "```text", text.rstrip(), "```", ""]
    return "\n".join(out)


def _config_page() -> str:
    from jaxslip.cli.reference import config_reference

    with contextlib.redirect_stdout(io.StringIO()):
        return config_reference()


def on_files(files, config):
    pages = {
        **_api_pages(),
        "reference/config.md": _config_page(),
        "reference/cli.md": _cli_page(),
        "changelog.md": (ROOT / "CHANGELOG.md").read_text(encoding="utf-8"),
    }
    for uri, content in pages.items():
        files.append(File.generated(config, uri, content=content))
    # The figures the experiments wrote (experiments/results), for the pages that show them.
    for png in sorted((ROOT / "experiments" / "results").rglob("*.png")):
        rel = png.relative_to(ROOT / "experiments" / "results").as_posix()
        files.append(File.generated(config, f"assets/results/{rel}", content=png.read_bytes()))
    return files


_ROLE = re.compile(r":(?:class|func|meth|mod|attr|data|exc|obj):(<code>)~?")


def on_page_content(html, page, config, files):
    # The docstrings use Sphinx roles (:func:`x`), which Markdown renders as the role's name
    # before the code: keep the code, drop the role and Sphinx's "~" (show the last name).
    return _ROLE.sub(r"\1", html)
