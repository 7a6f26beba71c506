"""Before/after check for refactors: the ``--json`` output of identify, synthesize and evaluate.

Runs the three stages on the simulated paper bench (seed 1, the protocol's own) through the
installed ``acc-bench`` entry point and writes their JSON to one file; with ``--against FILE`` it
compares every number with a recorded baseline to a relative/absolute tolerance of 1e-12 and
lists each difference (keys whose values are timings, paths or versions are ignored).

    python benchmarks/compare_json.py --record benchmarks/results/json_baseline.json
    python benchmarks/compare_json.py --against benchmarks/results/json_baseline.json
"""
from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
IGNORED = {"elapsed_s", "wall_s", "report", "figures", "run", "path", "file", "created_utc", "version",
           "acc_bench_version", "run_id", "figures_dir", "report_html", "duration_s"}


def _exe() -> str:
    here = Path(sys.executable).with_name("acc-bench")
    return str(here) if here.exists() else (shutil.which("acc-bench") or "acc-bench")


def run_all() -> dict:
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        run = os.path.join(tmp, "run.h5")
        cmds = {
            "identify": [_exe(), "identify", str(ROOT / "protocols/paper_bench.toml"), "-o", run, "--json"],
            "synthesize": [_exe(), "synthesize", run, "--json"],
            "evaluate": [_exe(), "evaluate", run, "--json"],
        }
        for name, cmd in cmds.items():
            proc = subprocess.run(cmd, capture_output=True, text=True, cwd=tmp,
                                  env={**os.environ, "MPLBACKEND": "Agg"})
            if proc.returncode != 0:
                raise SystemExit(f"{name} exited {proc.returncode}: {proc.stderr.strip()[-400:]}")
            out[name] = json.loads(proc.stdout)
    return out


def diff(a, b, path="", tol=1e-12):
    """Yield a line for every difference between two JSON trees."""
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k in IGNORED:
                continue
            if k not in a or k not in b:
                yield f"{path}/{k}: only in {'after' if k not in a else 'before'}"
            else:
                yield from diff(a[k], b[k], f"{path}/{k}", tol)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            yield f"{path}: length {len(a)} -> {len(b)}"
        else:
            for i, (x, y) in enumerate(zip(a, b)):
                yield from diff(x, y, f"{path}[{i}]", tol)
    elif isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        if not (math.isclose(a, b, rel_tol=tol, abs_tol=tol) or (a != a and b != b)):
            yield f"{path}: {a!r} -> {b!r}"
    elif a != b:
        if isinstance(a, str) and isinstance(b, str) and (os.sep in a or os.sep in b):
            return
        yield f"{path}: {a!r} -> {b!r}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--record", type=Path)
    ap.add_argument("--against", type=Path)
    args = ap.parse_args()
    now = run_all()
    if args.record:
        args.record.parent.mkdir(parents=True, exist_ok=True)
        args.record.write_text(json.dumps(now, indent=1, sort_keys=True))
        print(f"recorded {args.record}")
    if args.against:
        before = json.loads(args.against.read_text())
        lines = list(diff(before, now))
        for line in lines:
            print(line)
        print(f"{len(lines)} difference(s) beyond 1e-12")
        return 1 if lines else 0
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
