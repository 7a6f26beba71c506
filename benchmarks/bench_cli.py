"""How long a user waits: the paper bench's commands as a user runs them (a fresh process each,
figures included), beside the figures issue 14 measured before (identify 9.3 s, evaluate 10.8 s,
paper-figures 42-47 s) and its goals (identify < 5 s, evaluate < 10 s, paper-figures < 30 s).

Wall-clock time is what the user waits; CPU time (user + system of the child) is printed beside
it because on a shared machine the wall clock also counts the other processes.  Each command
runs ``--repeat`` times (default 1) and the best is kept.

    .venv/bin/python benchmarks/bench_cli.py [--repeat N] [--skip-paper-figures]
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
EXE = str(Path(sys.executable).with_name("acc-bench"))
PROTOCOL = str(ROOT / "protocols" / "paper_bench.toml")

#: command label -> (seconds before, goal seconds) from issue 14
BEFORE = {"identify": ("9.3", 5.0), "synthesize": ("-", None), "evaluate": ("10.8", 10.0),
          "evaluate --report": ("-", None), "paper-figures": ("42-47", 30.0)}


def _timed(args: list[str]) -> tuple[float, float]:
    """(wall seconds, child CPU seconds) of one run of ``acc-bench args``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    proc = subprocess.run([EXE, *args], capture_output=True, text=True, check=False,
                          env={**os.environ, "OPENBLAS_NUM_THREADS": "1"})
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"acc-bench {' '.join(args)} exited {proc.returncode}: {proc.stderr[-800:]}")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--skip-paper-figures", action="store_true")
    a = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench_cli_") as tmp:
        run = str(Path(tmp) / "bench.h5")
        steps = [("identify", ["identify", PROTOCOL, "-o", run, "--force"]),
                 ("synthesize", ["synthesize", run, "--force"]),
                 ("evaluate", ["evaluate", run, "--force"]),
                 ("evaluate --report", ["evaluate", run, "--force", "--report"])]
        if not a.skip_paper_figures:
            steps.append(("paper-figures", ["paper-figures", "--out", str(Path(tmp) / "figures")]))
        print(f"the paper bench's commands, a fresh process each, best of {a.repeat} "
              f"({os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f})")
        print(f"{'command':<20}{'wall [s]':>10}{'CPU [s]':>10}{'before [s]':>12}{'goal [s]':>10}")
        for label, args in steps:
            best = min((_timed(args) for _ in range(max(a.repeat, 1))), key=lambda x: x[0])
            before, goal = BEFORE[label]
            goal_s = "-" if goal is None else f"< {goal:g}"
            print(f"{label:<20}{best[0]:>10.1f}{best[1]:>10.1f}{before:>12}{goal_s:>10}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
