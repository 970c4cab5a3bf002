"""Before/after: one benchmark script run against two git revisions of the package, alternated in one run.

Checks both revisions out as temporary git worktrees, then runs the given
benchmark script (taken from the current checkout, so both revisions are
measured by the same code) with each worktree first on ``PYTHONPATH``,
alternating before, after, before, after... ``--repeats`` times. Each run's last
line must be a JSON object (every script under ``benchmarks/`` prints one); the
table gives, for every number in it, the median over the repeats for each
revision and after / before. Alternating puts a change in this machine's speed
during the run on both revisions.

    python benchmarks/compare_revisions.py --before 696cb06 --after HEAD -- benchmarks/sph2d.py --batches 1 8

Needs git and a checkout (not an installed copy). The worktrees are removed at the end.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def flatten(obj, prefix: str = "") -> dict[str, float]:
    """Numeric leaves of a JSON object, keyed by their dotted path."""
    out: dict[str, float] = {}
    if isinstance(obj, dict):
        for k, v in obj.items():
            out.update(flatten(v, f"{prefix}{k}."))
    elif isinstance(obj, (int, float)) and not isinstance(obj, bool):
        out[prefix[:-1]] = float(obj)
    return out


def last_json(text: str, what: str) -> dict:
    for line in reversed(text.strip().splitlines()):
        line = line.strip()
        if line.startswith("{"):
            return json.loads(line)
    raise RuntimeError(f"{what} printed no JSON line; its output ended with:\n{text[-2000:]}")


def run(worktree: Path, script: list[str], label: str) -> dict:
    path = os.pathsep.join([str(worktree), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    env = dict(os.environ, PYTHONPATH=path)
    print(f"[{label}] {' '.join(script)}", flush=True)
    proc = subprocess.run([sys.executable, *script], cwd=ROOT, env=env, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"{label}: the benchmark failed (exit {proc.returncode}):\n{proc.stderr[-3000:]}")
    out = last_json(proc.stdout, label)
    print(f"[{label}] {json.dumps(out)}", flush=True)
    return out


def check_package(worktree: Path, rev: str) -> None:
    """The worktree's package is the one imported (not the installed checkout's)."""
    env = dict(os.environ, PYTHONPATH=str(worktree))
    code = "import torchrl_fluid, pathlib; print(pathlib.Path(torchrl_fluid.__file__).resolve())"
    got = subprocess.run([sys.executable, "-c", code], cwd=tempfile.gettempdir(), env=env, capture_output=True,
                         text=True)
    if str(worktree.resolve()) not in got.stdout:
        raise RuntimeError(f"revision {rev}: PYTHONPATH={worktree} imports {got.stdout.strip() or got.stderr[-500:]}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", required=True, help="git revision measured first (e.g. a commit hash)")
    ap.add_argument("--after", default="HEAD", help="git revision it is compared with (default HEAD)")
    ap.add_argument("--repeats", type=int, default=2, help="runs of each revision, alternated")
    ap.add_argument("script", nargs=argparse.REMAINDER, help="-- then the benchmark script and its arguments")
    args = ap.parse_args()
    script = args.script[1:] if args.script[:1] == ["--"] else args.script
    if not script:
        ap.error("give the benchmark after --, e.g. -- benchmarks/sph2d.py --batches 1 8")
    if args.repeats < 1:
        ap.error(f"--repeats must be >= 1; got {args.repeats}")
    revs = {}
    for label in ("before", "after"):
        rev = getattr(args, label)
        got = subprocess.run(["git", "rev-parse", "--verify", f"{rev}^{{commit}}"], cwd=ROOT, capture_output=True,
                             text=True)
        if got.returncode != 0:
            ap.error(f"--{label} {rev!r} is not a commit of this repository: {got.stderr.strip()}")
        revs[label] = got.stdout.strip()
    with tempfile.TemporaryDirectory(prefix="compare_revisions_") as tmp:
        trees = {label: Path(tmp) / label for label in revs}
        try:
            for label, sha in revs.items():
                subprocess.run(["git", "worktree", "add", "--detach", str(trees[label]), sha], cwd=ROOT, check=True,
                               capture_output=True)
                check_package(trees[label], sha)
            results: dict[str, list[dict[str, float]]] = {"before": [], "after": []}
            for r in range(args.repeats):
                for label in ("before", "after"):
                    results[label].append(flatten(run(trees[label], script, f"{label} {revs[label][:9]} #{r + 1}")))
        finally:
            for tree in trees.values():
                subprocess.run(["git", "worktree", "remove", "--force", str(tree)], cwd=ROOT, capture_output=True)
    keys = [k for k in results["after"][0] if all(k in run_ for runs in results.values() for run_ in runs)]
    table = {}
    print(f"\n{'figure':<48s} {'before':>14s} {'after':>14s} {'after/before':>13s}")
    for k in keys:
        b = statistics.median(x[k] for x in results["before"])
        a = statistics.median(x[k] for x in results["after"])
        ratio = a / b if b else float("nan")
        table[k] = {"before": b, "after": a, "ratio": round(ratio, 4)}
        print(f"{k:<48s} {b:>14.5g} {a:>14.5g} {ratio:>13.3f}")
    print(json.dumps({"before": revs["before"], "after": revs["after"], "repeats": args.repeats,
                      "script": script, "figures": table}))


if __name__ == "__main__":
    main()
