"""The package's architecture: each subpackage imports only those below it
(the contracts in pyproject.toml, checked by import-linter)."""

import ast
import pathlib
import subprocess
import sys

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
LAYERS = [
    "tires", "vehicles", "control", "simulation", "identification", "sensing", "design", "io",
    "plot",
]  # fmt: skip


def test_the_import_contracts_hold():
    # In a subprocess: import-linter builds the import graph of the jaxslip that this
    # interpreter imports, from the repository root's pyproject.toml.
    p = subprocess.run(
        [sys.executable, "-c", "import sys, importlinter.cli as c; "
         "sys.exit(c.lint_imports(config_filename='pyproject.toml', no_cache=True, no_logo=True))"],
        cwd=ROOT, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert p.returncode == 0, p.stdout + p.stderr
    assert "0 broken" in p.stdout


@pytest.mark.parametrize("layer", LAYERS)
def test_each_subpackage_says_what_it_is_for_and_what_it_may_import(layer):
    doc = ast.get_docstring(ast.parse((ROOT / "jaxslip" / layer / "__init__.py").read_text()))
    assert doc and "import" in doc.lower(), layer


def test_a_broken_layer_is_caught(tmp_path):
    # The contract is not vacuous: a tire module that imports a vehicle breaks it.
    pkg = tmp_path / "jaxslip"
    for d in ["", *LAYERS, "cli"]:
        (pkg / d).mkdir(exist_ok=True)
        (pkg / d / "__init__.py").write_text("")
    (pkg / "tires" / "bad.py").write_text("import jaxslip.vehicles\n")
    cfg = (ROOT / "pyproject.toml").read_text()
    (tmp_path / "pyproject.toml").write_text(
        cfg[cfg.index("[tool.importlinter]") : cfg.index("[tool.pytest")]
    )
    p = subprocess.run(
        [sys.executable, "-c", "import sys, importlinter.cli as c; "
         "sys.exit(c.lint_imports(config_filename='pyproject.toml', no_cache=True, no_logo=True, "
         "limit_to_contracts=('jaxslip-layers',)))"],
        cwd=tmp_path, capture_output=True, text=True, timeout=300,
        env={"PYTHONPATH": str(tmp_path), "PATH": ""},
    )  # fmt: skip
    assert p.returncode == 1, p.stdout + p.stderr
    assert "jaxslip.tires.bad -> jaxslip.vehicles" in p.stdout


def test_an_import_cycle_inside_a_package_is_caught(tmp_path):
    # Between two CLI modules (the config schema and the planner, say): the acyclic
    # contract names the cycle.
    pkg = tmp_path / "jaxslip"
    for d in ["", *LAYERS, "cli"]:
        (pkg / d).mkdir(exist_ok=True)
        (pkg / d / "__init__.py").write_text("")
    (pkg / "cli" / "config.py").write_text("import jaxslip.cli.plan\n")
    (pkg / "cli" / "plan.py").write_text("import jaxslip.cli.config\n")
    cfg = (ROOT / "pyproject.toml").read_text()
    (tmp_path / "pyproject.toml").write_text(
        cfg[cfg.index("[tool.importlinter]") : cfg.index("[tool.pytest")]
    )
    p = subprocess.run(
        [sys.executable, "-c", "import sys, importlinter.cli as c; "
         "sys.exit(c.lint_imports(config_filename='pyproject.toml', no_cache=True, no_logo=True, "
         "limit_to_contracts=('jaxslip-acyclic',)))"],
        cwd=tmp_path, capture_output=True, text=True, timeout=300,
        env={"PYTHONPATH": str(tmp_path), "PATH": ""},
    )  # fmt: skip
    assert p.returncode == 1, p.stdout + p.stderr
    assert "No cycles are allowed in jaxslip.cli." in p.stdout, p.stdout
    assert ".plan -> .config" in p.stdout or ".config -> .plan" in p.stdout, p.stdout


def test_no_module_is_over_800_lines():
    # A module a newcomer can read: longer ones are split into a package of private
    # submodules (the diagnosis, the dynamics fits, the effects, ...).
    lengths = {str(p.relative_to(ROOT)): len(p.read_text().splitlines())
               for p in (ROOT / "jaxslip").rglob("*.py")}  # fmt: skip
    assert len(lengths) > 100
    assert {p: n for p, n in lengths.items() if n > 800} == {}
