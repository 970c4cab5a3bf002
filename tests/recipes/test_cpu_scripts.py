"""The ``recipes/cpu_*.sh`` wrappers build the commands their docs give, with a recording interpreter.

``PY`` points at a stand-in that appends its arguments to a file (and, for the encoder pretraining, writes
the encoder file where hydra's run folder would be), so each script runs in well under a second: what is
checked is the wrapper (the encoder step once and first, one ``recipes/train.py`` process per run, the
per-run overrides), not the training, which ``tests/recipes/test_recipes*.py`` run for real.
"""
import os
import shlex
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

RECORDER = """#!/usr/bin/env bash
printf '%s\\n' "$*" >> "$CALLS"
for arg in "$@"; do
  if [[ $1 == recipes/pretrain_encoder.py && $arg == hydra.run.dir=* ]]; then
    mkdir -p "${arg#hydra.run.dir=}" && touch "${arg#hydra.run.dir=}/velocity_encoder.pt"
  fi
done
if [[ -n ${FAIL_TRAIN:-} && $1 == recipes/train.py ]]; then exit 3; fi
"""


def run_script(tmp_path: Path, script: str, **env) -> list[list[str]]:
    """Runs ``recipes/<script>`` with the recorder as ``PY``; returns each recorded call's arguments."""
    recorder = tmp_path / "py"
    recorder.write_text(RECORDER)
    recorder.chmod(0o755)
    calls = tmp_path / "calls.txt"
    calls.write_text("")
    full_env = {**os.environ, "PY": str(recorder), "CALLS": str(calls), "OUT": str(tmp_path / "out"), **env}
    subprocess.run(["bash", str(ROOT / "recipes" / script)], cwd=ROOT, env=full_env, check=True,
                   capture_output=True, text=True, timeout=60)
    return [shlex.split(line) for line in calls.read_text().splitlines()]


def train_runs(calls: list[list[str]]) -> dict[str, list[str]]:
    """The ``recipes/train.py`` calls by their run folder's last two parts (``<benchmark>/<variant>``)."""
    runs = {}
    for args in calls:
        if args[0] == "recipes/train.py":
            folder = Path(next(a for a in args if a.startswith("hydra.run.dir=")).split("=", 1)[1])
            runs[f"{folder.parent.name}/{folder.name}"] = args
    return runs


@pytest.mark.parametrize("script, benchmarks, expected", [
    ("cpu_juggle_music.sh", None, {"juggle3d/meta_sac", "music_player3d/meta_sac"}),
    ("cpu_juggle_music.sh", "music_player3d", {"music_player3d/meta_sac"}),
    ("cpu_table8.sh", None, {"balance3d/meta_sac", "balance3d/sac_fixed"}),
])
def test_3d_scripts_pretrain_the_shared_encoder_once_then_train_each_run_with_it(tmp_path, script, benchmarks,
                                                                                  expected):
    env = {"HOURS": "0.5", **({"BENCHMARKS": benchmarks} if benchmarks else {})}
    calls = run_script(tmp_path, script, **env)
    assert calls[0][:3] == ["recipes/pretrain_encoder.py", "env=balance3d", "encoder=pretrain3d"]
    assert sum(args[0] == "recipes/pretrain_encoder.py" for args in calls) == 1
    runs = train_runs(calls)
    assert set(runs) == expected
    encoder = tmp_path / "out" / "encoder3d" / "velocity_encoder.pt"
    for args in runs.values():
        assert f"encoder.path={encoder}" in args
        assert {"torch_threads=1", "taichi.num_threads=1", "train.max_wall_hours=0.5"} <= set(args)
    if "balance3d/sac_fixed" in runs:
        assert "experiment=sac_fixed3d" in runs["balance3d/sac_fixed"]
        assert "experiment=sac_fixed3d" not in runs["balance3d/meta_sac"]
    # a second call finds the encoder and trains with it without pretraining again
    again = run_script(tmp_path, script, **env)
    assert [args[0] for args in again] == [args[0] for args in calls[1:]]


def test_cpu_results_runs_each_named_method_at_the_frame_budget(tmp_path):
    calls = run_script(tmp_path, "cpu_results.sh", FRAMES="1000", RUNS="scoop/meta_sac targeted_scoop/no_her")
    assert calls[0][0] == "recipes/pretrain_encoder.py"
    runs = train_runs(calls)
    assert set(runs) == {"scoop/meta_sac", "targeted_scoop/no_her"}
    assert runs["scoop/meta_sac"][1:3] == ["--config-name", "scoop"]
    assert "experiment=no_her" in runs["targeted_scoop/no_her"]
    for args in runs.values():
        assert "train.total_frames=1000" in args
        assert f"encoder.path={tmp_path / 'out' / 'encoder' / 'velocity_encoder.pt'}" in args


def test_a_failed_run_fails_the_script_after_every_run_has_ended(tmp_path):
    with pytest.raises(subprocess.CalledProcessError):
        run_script(tmp_path, "cpu_juggle_music.sh", FAIL_TRAIN="1")
    calls = [shlex.split(line) for line in (tmp_path / "calls.txt").read_text().splitlines()]
    assert set(train_runs(calls)) == {"juggle3d/meta_sac", "music_player3d/meta_sac"}
