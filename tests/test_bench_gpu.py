"""experiments/bench_gpu.py, the one-call device benchmark, run on the CPU at small sizes (no
device is needed: JAX's default backend is the CPU here)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parent.parent / "experiments" / "bench_gpu.py"


@pytest.mark.slow  # about 2 min of compilation (the circle's and the loader's solves, twice)
def test_small_sizes_on_the_cpu_write_every_row(tmp_path):
    out = tmp_path / "bench.jsonl"
    small = "--sizes 8 16 --chunk 8 --cpu-members 8 --cpu-chunk 8 --loader-seeds 1 --budget 400"
    cmd = [sys.executable, str(SCRIPT), *small.split(), "--out", str(out)]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = [json.loads(x) for x in out.read_text().splitlines()]
    circles = [r for r in rows if r["case"] == "circle"]
    assert [r["members"] for r in circles] == [8, 8, 16]  # the CPU reference, then the sizes
    for r in circles + [r for r in rows if r["case"] == "loader"]:
        assert "error" not in r, r
        assert r["failed"] == 0 and r["members_per_s"] > 0
    assert len([r for r in rows if r["case"] == "loader"]) == 2  # device and CPU
    # The same members on the "device" (here the CPU again) and the CPU subprocess agree.
    acc = [r for r in rows if r["case"] == "accuracy"]  # the size-8 run against the CPU's
    assert len(acc) == 1 and acc[0]["compared"] == 8 and acc[0]["max_rel_diff_vs_cpu"] < 1e-9
    assert "members/s" in proc.stdout
