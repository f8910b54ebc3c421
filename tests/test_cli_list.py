"""``jaxslip list`` and the help pages: what a config may name, read from the schemas,
and a command line that answers without loading JAX."""

import json
import subprocess
import sys

import pytest

import jaxslip
from jaxslip.cli import main
from jaxslip.cli.reference import LISTS, catalogue, config_reference, keys_of

_NO_JAX = (
    "import sys\n"
    "from jaxslip.cli.main import main\n"
    "try:\n"
    "    main({argv!r})\n"
    "except SystemExit:\n"
    "    pass\n"
    "heavy = sorted(m for m in ('jax', 'equinox', 'diffrax', 'xarray') if m in sys.modules)\n"
    "assert not heavy, heavy\n"
)


@pytest.mark.parametrize("argv", [["--help"], ["run", "--help"], ["validate", "--help"]])
def test_help_pages_load_no_jax(argv):
    p = subprocess.run(
        [sys.executable, "-c", _NO_JAX.format(argv=argv)], capture_output=True, text=True
    )
    assert p.returncode == 0, p.stderr
    assert "jaxslip list" in p.stdout


def test_import_jaxslip_is_lazy_and_complete():
    code = (
        "import sys, jaxslip\n"
        "assert 'jax' not in sys.modules\n"
        "assert jaxslip.SingleWheel.__module__ == 'jaxslip.vehicles.single_wheel'\n"
        "assert 'jax' in sys.modules\n"
        "missing = [n for n in jaxslip.__all__ if not hasattr(jaxslip, n)]\n"
        "assert not missing, missing\n"
        "print(jaxslip.__version__)\n"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    from importlib import metadata

    assert p.stdout.strip() == metadata.version("jaxslip") == jaxslip.__version__
    with pytest.raises(AttributeError, match="no_such_name"):
        jaxslip.no_such_name  # noqa: B018


@pytest.mark.parametrize("what", list(LISTS))
def test_every_list_prints_as_text_and_json(what, capsys):
    assert main(["list", what]) == 0
    text = capsys.readouterr().out
    assert text.startswith(LISTS[what][0])
    assert main(["list", what, "--json"]) == 0
    entries = json.loads(capsys.readouterr().out)
    assert [e["name"] for e in entries] == [e["name"] for e in catalogue(what)]
    for e in entries:
        assert e["name"] in text


def test_lists_name_what_the_registries_and_schemas_hold(capsys):
    assert {e["name"] for e in catalogue("curves")} == set(jaxslip.TRACTION_CURVES.names())
    assert {e["name"] for e in catalogue("signals")} == set(jaxslip.SIGNALS.names())
    assert {e["name"] for e in catalogue("references")} == set(jaxslip.REFERENCES.names())
    assert set(jaxslip.solver_names()) <= {e["name"] for e in catalogue("solvers")}
    wheel = {e["name"]: e for e in catalogue("vehicles")}["single_wheel"]
    keys = {k.name: k for k in wheel["keys"]}
    # the keys a user looked for in vain, with their units and defaults
    assert {"inertia", "normal_load", "traction", "torque"} <= set(keys)
    assert "kg m^2" in keys["inertia"].allowed and keys["inertia"].default == "null"
    robot = {e["name"]: e for e in catalogue("vehicles")}["omni_robot"]
    assert "wheel_loads" in {k.name for k in robot["keys"]}
    pid = catalogue("controllers")[0]
    assert {k.name for k in pid["keys"]} == {"law", "kp", "kv", "ki", "frame"}


def test_an_unknown_list_is_a_usage_error(capsys):
    assert main(["list", "tyres"]) == 2
    assert "invalid choice: 'tyres'" in capsys.readouterr().err


def test_the_config_reference_has_every_kind_and_key():
    from jaxslip.cli.experiments import EXPERIMENTS
    from jaxslip.cli.experiments.single_wheel import SingleWheelConfig

    ref = config_reference()
    for name in EXPERIMENTS.names():
        assert f"## `experiment: {name}`" in ref
    for key in keys_of(SingleWheelConfig):
        assert f"| `{key.name}` |" in ref
    assert "object at 0x" not in ref and "PlainValidator" not in ref
