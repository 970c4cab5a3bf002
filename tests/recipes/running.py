"""Running a recipe as its command line would, in this test process or in a fresh interpreter.

``run_recipe`` runs the recipe file as ``__main__`` in the test process with the command line in
``sys.argv``, its output captured: hydra composes, checks and runs it exactly as
``python recipes/<name>.py ...`` does, but without a new interpreter's imports and with the
simulators this process already compiled (the pool hands a released simulator to the next env of
its shape). ``run_recipe_subprocess`` runs it in a fresh interpreter, for what only a fresh process
shows (nothing started before the config is checked).
"""
from __future__ import annotations

import contextlib
import io
import json
import os
import runpy
import subprocess
import sys
import traceback
from dataclasses import dataclass
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[2]


@dataclass
class Run:
    """What one recipe run left: its exit status, its output and its run folder."""

    name: str
    run_dir: Path
    returncode: int
    stdout: str
    stderr: str

    def summary(self) -> dict:
        """The JSON line the recipe printed last; fails the calling test, with the recipe's output, if it failed."""
        assert self.returncode == 0, f"{self.name} failed ({self.returncode}):\n{self.stdout[-3000:]}\n{self.stderr[-3000:]}"
        lines = [line for line in self.stdout.splitlines() if line.startswith("{")]
        assert lines, f"{self.name} printed no JSON summary:\n{self.stdout[-2000:]}"
        return json.loads(lines[-1])


def _command(name: str, run_dir: Path, overrides, config_name: str | None) -> list[str]:
    return [str(ROOT / "recipes" / f"{name}.py"), *(["--config-name", config_name] if config_name else []),
            f"hydra.run.dir={run_dir}", *overrides]


def run_recipe(name: str, run_dir: Path, *overrides: str, config_name: str | None = None) -> Run:
    """Run recipes/<name>.py (with ``--config-name``) in this process; return what it left."""
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    out, err = io.StringIO(), io.StringIO()
    argv, env = sys.argv, {k: os.environ.get(k) for k in ("WANDB_SILENT", "WANDB_MODE")}
    os.environ.update({"WANDB_SILENT": "true", "WANDB_MODE": "offline"})
    sys.argv = _command(name, run_dir, overrides, config_name)
    code, threads = 0, torch.get_num_threads()  # the recipe's torch_threads must not outlive it
    try:
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:  # as `python recipes/<name>.py`: the file runs as __main__, so hydra finds ../configs beside it
                runpy.run_path(sys.argv[0], run_name="__main__")
            except SystemExit as exc:  # hydra exits 1 on an error it reported
                code = exc.code if isinstance(exc.code, int) else 1
            except Exception:  # noqa: BLE001 - the test reads the traceback from the run's stderr
                traceback.print_exc()
                code = 1
    finally:
        sys.argv = argv
        torch.set_num_threads(threads)
        for key, value in env.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
    return Run(name, run_dir, code, out.getvalue(), err.getvalue())


def run_recipe_subprocess(name: str, run_dir: Path, *overrides: str, config_name: str | None = None,
                          timeout: int = 600) -> Run:
    """Run recipes/<name>.py (with ``--config-name``) in a fresh interpreter; return what it left."""
    cmd = [sys.executable, *_command(name, run_dir, overrides, config_name)]
    env = {**os.environ, "WANDB_SILENT": "true", "WANDB_MODE": "offline", "PYTHONPATH": str(ROOT)}
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    proc = subprocess.run(cmd, cwd=run_dir.parent, env=env, capture_output=True, text=True, timeout=timeout)
    return Run(name, run_dir, proc.returncode, proc.stdout, proc.stderr)


def scalars(run_dir: Path, name: str) -> list[tuple[int, float]]:
    """The (step, value) rows of a run's CSV log of ``name``."""
    path = run_dir / "csv" / "scalars" / f"{name}.csv"
    assert path.is_file(), f"no CSV log {path}"
    return [(int(a), float(b)) for a, b in (line.split(",") for line in path.read_text().splitlines() if line)]


def steps(run_dir: Path, name: str) -> list[int]:
    return [s for s, _ in scalars(run_dir, name)]
