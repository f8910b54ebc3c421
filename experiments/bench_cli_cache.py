"""First and second run of each shipped config: what the command line's compilation cache
saves (jaxslip.cli.cache).

Each config in ``configs/`` is run twice with ``jaxslip run CONFIG --out DIR`` in fresh
processes, into a fresh cache folder: the first run compiles and writes its programs, the
second loads them. A third run with ``--no-cache`` gives the uncached wall time in the
same conditions as the second (JAX already imported from a warm disk). Wall times are of
the whole command (start-up, imports, validation, solves, outputs and plots).

    python experiments/bench_cli_cache.py                        # every shipped config
    python experiments/bench_cli_cache.py --configs wmr_table1 fit_curve

Results are appended per config to ``experiments/results/bench_cli_cache.jsonl`` (a crash
keeps the finished ones) and printed as a table.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
RESULTS = Path(__file__).parent / "results"


def _run(config: Path, out: Path, cache: Path, *extra: str) -> tuple[float, int, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_")}
    env.pop("JAXSLIP_NO_CACHE", None)
    env.pop("EQX_ON_ERROR", None)
    cmd = [sys.executable, "-m", "jaxslip", "run", str(config), "--out", str(out), "--quiet"]
    cmd += ["--cache-dir", str(cache), *extra] if "--no-cache" not in extra else list(extra)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, cwd=ROOT)
    wall = time.perf_counter() - t0
    last = proc.stderr.strip().splitlines()[-1:]
    return wall, proc.returncode, last[0] if last else ""


def _entries(folder: Path) -> int:
    return sum(1 for _ in folder.iterdir()) if folder.exists() else 0


def bench(name: str) -> dict:
    config = ROOT / "configs" / f"{name}.yaml"
    work = Path(tempfile.mkdtemp(prefix=f"jaxslip-cache-{name}-"))
    cache = work / "cache"
    try:
        first, rc1, err1 = _run(config, work / "first", cache)
        n_first = _entries(cache)
        second, rc2, err2 = _run(config, work / "second", cache)
        n_second = _entries(cache)
        uncached, rc3, err3 = _run(config, work / "uncached", cache, "--no-cache")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return {
        "config": name,
        "first_s": round(first, 1),
        "second_s": round(second, 1),
        "no_cache_s": round(uncached, 1),
        "exit": [rc1, rc2, rc3],
        "programs_written": n_first,
        "programs_added_by_second": n_second - n_first,
        "errors": [e for e, rc in ((err1, rc1), (err2, rc2), (err3, rc3)) if rc],
    }


def table(rows: list[dict]) -> str:
    lines = [
        "| config | first run (s) | second run (s) | --no-cache (s) | saved | programs cached |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        saved = 1 - r["second_s"] / r["no_cache_s"] if r["no_cache_s"] else float("nan")
        lines.append(
            f"| `{r['config']}` | {r['first_s']:.1f} | {r['second_s']:.1f} | "
            f"{r['no_cache_s']:.1f} | {saved:.0%} | {r['programs_written']} |"
        )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    shipped = sorted(p.stem for p in (ROOT / "configs").glob("*.yaml"))
    ap.add_argument("--configs", nargs="+", default=shipped, choices=shipped, metavar="NAME")
    ap.add_argument("--out", type=Path, default=RESULTS / "bench_cli_cache.jsonl")
    args = ap.parse_args()
    rows = []
    for name in args.configs:
        r = bench(name)
        r["date"] = time.strftime("%Y-%m-%d")
        rows.append(r)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        with args.out.open("a") as f:
            f.write(json.dumps(r) + "\n")
        print(table([r]).splitlines()[-1], flush=True)
    print(table(rows))


if __name__ == "__main__":
    main()
