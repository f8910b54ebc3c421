"""Property-based mutation of the shipped configs and data files (issue 15).

Hypothesis mutates a config of ``configs/`` (a key deleted, a value replaced by one of
another type, an unknown key added, the text truncated, a character flipped, a line
dropped or repeated) or a data file of ``configs/data/`` (truncated, a character flipped,
a line dropped, repeated or garbled, a cell replaced), and ``jaxslip validate`` of the
config must either accept it (exit status 0) or refuse it (exit status 2): never a
traceback, never an internal error, never more than 5 s.

The shipped configs are copied into a temporary folder (with their data), so that the
mutations never touch the repository. Two shipped configs are left out for time: the
1024-member ``wmr_sweep.yaml`` (2 s per validation) and ``tune_gains.yaml`` (4 s for its
first validation); ``tests/test_hostile_inputs.py`` covers their kinds' refusals.
"""

import contextlib
import io
import math
import shutil
import signal
import time
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import jaxslip.io.tables
from jaxslip.cli import main
from jaxslip.cli.output import dump_yaml
from jaxslip.cli.yaml_loader import load_yaml_text

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
SLOW = {"wmr_sweep.yaml", "tune_gains.yaml"}
NAMES = sorted(p.name for p in CONFIGS.glob("*.yaml") if p.name not in SLOW)
DATA = sorted(str(p.relative_to(CONFIGS)) for p in (CONFIGS / "data").rglob("*.csv"))
USERS = {  # data file -> a shipped config that reads it
    d: next(n for n in NAMES if Path(d).name in (CONFIGS / n).read_text()) for d in DATA
}
SECONDS = 5.0
FUZZ = settings(
    max_examples=40,
    deadline=5000,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)

OTHER_VALUES = [
    None,
    True,
    False,
    0,
    -1,
    3,
    10**30,
    2**63,
    0.0,
    -1.5,
    0.5,
    1e308,
    1e-300,
    math.nan,
    math.inf,
    -math.inf,
    "",
    "x",
    ".",
    "../nowhere.csv",
    "a" * 300,
    [],
    [1, "a", None],
    [[1, 2], [3]],
    {},
    {"x": 1},
    {"model": "nope"},
]


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    """A copy of ``configs/`` (with ``configs/data``) that the mutations may change."""
    dst = tmp_path_factory.mktemp("fuzz") / "configs"
    shutil.copytree(CONFIGS, dst)
    return dst


@contextlib.contextmanager
def at_most(seconds: float):
    """A hang becomes a failure (after twice the limit), not a stalled suite."""

    def timeout(signum, frame):
        raise TimeoutError(f"validate ran past {2 * seconds:g} s")

    old = signal.signal(signal.SIGALRM, timeout)
    signal.alarm(int(2 * seconds))
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def validate(path: Path) -> tuple[int, str]:
    jaxslip.io.tables._load_cached.cache_clear()  # a mutated file may keep size and mtime
    err = io.StringIO()
    start = time.monotonic()
    with (
        at_most(SECONDS),
        contextlib.redirect_stderr(err),
        contextlib.redirect_stdout(io.StringIO()),
    ):
        code = main(["validate", str(path)])
    elapsed = time.monotonic() - start
    text = err.getvalue()
    assert code in (0, 2), (code, text)
    assert "Traceback" not in text and "internal error" not in text, text
    if code == 2:
        assert text.startswith("jaxslip: error:"), text
    assert elapsed < SECONDS, f"{elapsed:.1f} s"
    return code, text


def paths_of(tree, prefix=()):
    """Every key path of a config tree (mapping keys and list indices)."""
    out = []
    if isinstance(tree, dict):
        for k, v in tree.items():
            out.append((*prefix, k))
            out += paths_of(v, (*prefix, k))
    elif isinstance(tree, list):
        for i, v in enumerate(tree):
            out.append((*prefix, i))
            out += paths_of(v, (*prefix, i))
    return out


def parent_of(tree, path):
    node = tree
    for part in path[:-1]:
        node = node[part]
    return node


@st.composite
def mutated_config(draw):
    """``(name, text)``: a shipped config, mutated in its data or in its text."""
    name = draw(st.sampled_from(NAMES))
    text = (CONFIGS / name).read_text()
    kind = draw(st.sampled_from(["delete", "replace", "add", "truncate", "flip", "drop", "repeat"]))
    if kind in ("delete", "replace", "add"):
        tree = load_yaml_text(text)[0]
        path = draw(st.sampled_from(paths_of(tree)))
        parent = parent_of(tree, path)
        if kind == "delete":
            del parent[path[-1]]
        elif kind == "replace":
            parent[path[-1]] = draw(st.sampled_from(OTHER_VALUES))
        elif isinstance(parent, dict):
            parent[draw(st.sampled_from(["colour", "x", "model", "1", "a.b"]))] = 1
        else:
            parent.append(draw(st.sampled_from(OTHER_VALUES)))
        return name, dump_yaml(tree)
    lines = text.splitlines(keepends=True)
    if kind == "truncate":
        return name, text[: draw(st.integers(0, len(text)))]
    if kind == "flip":
        i = draw(st.integers(0, len(text) - 1))
        c = draw(st.sampled_from(list(":-[]{}&*!|>'\"#%@`, \t\n0a.") + ["\x00", "é"]))
        return name, text[:i] + c + text[i + 1 :]
    i = draw(st.integers(0, len(lines) - 1))
    if kind == "drop":
        return name, "".join(lines[:i] + lines[i + 1 :])
    return name, "".join(lines[: i + 1] + [lines[i]] * draw(st.integers(1, 3)) + lines[i + 1 :])


@given(mutated_config())
@FUZZ
def test_mutated_configs_validate_or_are_refused(folder, case):
    name, text = case
    path = folder / f"_mutated_{name}"
    path.write_text(text, encoding="utf-8")
    validate(path)


@st.composite
def mutated_data(draw):
    """``(data file, bytes)``: a shipped data file, mutated."""
    rel = draw(st.sampled_from(DATA))
    data = (CONFIGS / rel).read_bytes()
    lines = data.splitlines(keepends=True)
    kind = draw(st.sampled_from(["truncate", "flip", "drop", "repeat", "garble", "cell", "header"]))
    if kind == "truncate":
        return rel, data[: draw(st.integers(0, len(data)))]
    if kind == "flip":
        i = draw(st.integers(0, len(data) - 1))
        b = draw(st.sampled_from([b",", b"\n", b"#", b'"', b"-", b"e", b"x", b"\x00", b"\xff"]))
        return rel, data[:i] + b + data[i + 1 :]
    i = draw(st.integers(0, len(lines) - 1))
    if kind == "drop":
        return rel, b"".join(lines[:i] + lines[i + 1 :])
    if kind == "repeat":
        return rel, b"".join(lines[: i + 1] + [lines[i]] + lines[i + 1 :])
    if kind == "garble":
        junk = draw(st.text(min_size=1, max_size=40)).encode("utf-8", "replace")
        return rel, b"".join(lines[:i] + [junk + b"\n"] + lines[i + 1 :])
    header = next(k for k, ln in enumerate(lines) if ln.strip() and not ln.startswith(b"#"))
    if kind == "header":
        cells = lines[header].rstrip(b"\r\n").split(b",")
        j = draw(st.integers(0, len(cells) - 1))
        cells[j] = draw(st.sampled_from([b"", b"time", cells[0], b"x y", b"#c"]))
        return rel, b"".join(lines[:header] + [b",".join(cells) + b"\n"] + lines[header + 1 :])
    i = draw(st.integers(header + 1, len(lines) - 1)) if len(lines) > header + 1 else header
    cells = lines[i].rstrip(b"\r\n").split(b",")
    j = draw(st.integers(0, len(cells) - 1))
    cells[j] = draw(st.sampled_from([b"", b"nan", b"inf", b"-1e400", b"1,2", b"abc", b"0x1"]))
    return rel, b"".join(lines[:i] + [b",".join(cells) + b"\n"] + lines[i + 1 :])


@given(mutated_data())
@FUZZ
def test_mutated_data_files_validate_or_are_refused(folder, case):
    rel, data = case
    target = folder / rel
    original = target.read_bytes()
    target.write_bytes(data)
    try:
        validate(folder / USERS[rel])
    finally:
        target.write_bytes(original)


def test_every_shipped_config_still_validates(folder):
    for name in NAMES:
        assert validate(folder / name)[0] == 0, name
