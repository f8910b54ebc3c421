"""The command line's persistent compilation cache (jaxslip.cli.cache)."""

import json
import os
import subprocess
import sys
import textwrap

import pytest

from jaxslip.cli import cache
from jaxslip.cli.main import main

CONFIG = """\
name: cached
experiment: single_wheel
model:
  mass: 2.0
  radius: 0.3
  traction: {model: piecewise_linear, mu_peak: 0.3}
  torque: {signal: trapezoid, peak: 2.0, t_start: 0.1, t_rise: 0.2, t_hold: 0.2, t_fall: 0.2}
time: {t0: 0.0, t1: 1.0, n_save: 11}
solver: {name: Tsit5, rtol: 1e-6, atol: 1e-8}
output: {plots: []}
"""


def _env(**extra):
    """A user's environment: no JAX cache of the test session, the command's own on."""
    env = {
        k: v
        for k, v in os.environ.items()
        if not k.startswith("JAX_") and k not in ("JAXSLIP_NO_CACHE", "EQX_ON_ERROR")
    }
    # Every program counts (the tiny config compiles fast); the folder is the test's.
    env["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"
    env.update(extra)
    return env


_TWICE = """\
import json, os, sys
import jax
from jaxslip.cli.main import main

cfg, out, where = sys.argv[1:4]
seen = []
for run in "ab":
    code = main(["run", cfg, "--out", os.path.join(out, run), "--cache-dir", where])
    seen.append([code, sorted(os.listdir(where))])
    jax.clear_caches()  # the second run compiles again: only the folder can serve it
print(json.dumps(seen))
"""


def test_a_rerun_loads_every_program_from_the_cache(tmp_path):
    # Both runs in one fresh process (one import of JAX, not two): after
    # ``jax.clear_caches()`` the second run finds no program in memory, as a new process would.
    cfg = tmp_path / "config.yaml"
    cfg.write_text(CONFIG)
    where = tmp_path / "cache"
    proc = subprocess.run(
        [sys.executable, "-c", _TWICE, str(cfg), str(tmp_path), str(where)],
        env=_env(),
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    (code_a, first), (code_b, second) = json.loads(proc.stdout.strip().splitlines()[-1])
    assert code_a == code_b == 0, proc.stderr
    # The solve itself (with equinox's checks, callbacks unless they are NaNs) is cached.
    assert any(name.startswith("jit__solve") for name in first), first
    assert second == first  # every program was found: nothing new was written
    a, b = (json.loads((tmp_path / d / "summary.json").read_text()) for d in "ab")
    assert a["status"] == b["status"] == "success"
    assert a["members"] == b["members"]  # the same numbers from the loaded programs


def test_no_cache_creates_no_folder(tmp_path, monkeypatch):
    monkeypatch.delenv("JAXSLIP_NO_CACHE", raising=False)
    monkeypatch.setenv("JAXSLIP_CACHE_DIR", str(tmp_path / "default-cache"))
    assert cache.enable(None, no_cache=True) is None
    monkeypatch.setenv("JAXSLIP_NO_CACHE", "1")
    assert cache.enable(None, no_cache=False) is None
    assert not (tmp_path / "default-cache").exists()


def test_the_default_folder_and_the_opt_outs(monkeypatch):
    monkeypatch.setenv("JAXSLIP_CACHE_DIR", "/somewhere/else")
    assert cache.default_cache_dir() == "/somewhere/else"
    monkeypatch.delenv("JAXSLIP_CACHE_DIR")
    assert cache.default_cache_dir().endswith(os.path.join("jaxslip", "jax"))
    monkeypatch.delenv("JAXSLIP_NO_CACHE", raising=False)
    assert cache._wanted(["run", "c.yaml"])
    assert not cache._wanted(["run", "c.yaml", "--no-cache"])
    for off in ("1", "yes"):
        monkeypatch.setenv("JAXSLIP_NO_CACHE", off)
        assert not cache._wanted(["run", "c.yaml"])
    monkeypatch.setenv("JAXSLIP_NO_CACHE", "0")
    assert cache._wanted(["run", "c.yaml"])


def test_an_unusable_cache_folder_is_one_line_and_the_run_goes_on(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    assert cache._usable(str(blocker / "jax")) is False
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "compilation cache is off" in err[0] and str(blocker) in err[0]
    assert cache._usable(str(tmp_path / "fine")) is True


@pytest.mark.parametrize("flags", [["--no-cache", "--cache-dir", "x"]])
def test_no_cache_and_cache_dir_exclude_each_other(tmp_path, capsys, flags):
    cfg = tmp_path / "config.yaml"
    cfg.write_text(textwrap.dedent(CONFIG))
    code = main(["run", str(cfg), "--out", str(tmp_path / "o"), *flags])
    assert code == 2
    assert "not allowed with argument" in capsys.readouterr().err
