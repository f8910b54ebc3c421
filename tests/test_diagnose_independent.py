"""The diagnosis on runs jaxslip did not write: cases of ``experiments/diagnose_independent.py``
at the benchmark's size (3 training runs x 2000 samples and one held out, the whole
library screened), scored by the benchmark's own rule. Slow: each is a whole diagnosis.

The fast tests of each step are in test_diagnose.py; the generator's own checks in
test_independent_runs.py."""

import importlib.util
import sys
from pathlib import Path

import pytest

EXPERIMENTS = Path(__file__).resolve().parent.parent / "experiments"


def _load(name):
    if name in sys.modules:
        return sys.modules[name]
    if str(EXPERIMENTS) not in sys.path:
        sys.path.insert(0, str(EXPERIMENTS))  # diagnose_independent imports independent_runs
    spec = importlib.util.spec_from_file_location(name, EXPERIMENTS / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.slow
@pytest.mark.parametrize(
    "case",
    [
        "none:1",  # no effect: nothing named
        "torque_clip",  # a hard clip (the library's limit is smooth), found from its start
        "rolling_moment",  # a moment on the wheel: the friction forms reported together
    ],
)
def test_benchmark_case_is_scored_correct(case):
    di = _load("diagnose_independent")
    row = di.run_case("wheel", case, 2000, 3, 0, max_time=170.0)
    assert di.score(row) == "correct", (row["status"], row["named_labels"], row["alternatives"])
    if row["status"] in ("explained", "ambiguous"):
        assert row["gap_after_rms"] <= di.GAP_OK
    if case == "rolling_moment":
        assert row["status"] == "ambiguous"
