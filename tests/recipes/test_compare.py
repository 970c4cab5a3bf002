"""Cross-run tables and curves (torchrl_fluid.training.compare / plots, recipes/compare.py) on run folders
written the way the training recipes write them."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from torchrl_fluid.evaluation import paired_rows, results_markdown
from torchrl_fluid.training import RunLogger, comparison_rows, plot_runs, read_scalars

ROOT = Path(__file__).resolve().parents[2]


def summary(label, mean, std=0.1, sims=20, trials=3, values=None):
    out = {"label": label, "metric": "balls_scooped", "mean": mean, "std_over_simulators": std, "stderr": std / 4,
           "num_simulators": sims, "trials": trials}
    if values is not None:  # what results.json holds since per-episode values are kept
        out["values"] = values
        solver = "sph" if "[sph]" in label else "mpm"
        out["simulators"] = [{"solver": solver, "gravity": 10.0 * (i + 1)} for i in range(len(values))]
    return out


def fake_run(run_dir: Path, variant: str, mean: float, frames: int, with_scripted: bool) -> Path:
    logger = RunLogger(run_dir, f"scoop-{variant}", backend="csv", mode="disabled")
    for i in range(1, 4):
        logger.log_scalars({"eval/metric": mean * i / 3, "train/episode_return": 10.0 * i}, step=i * 1200)
    results = [summary(variant, mean)] + ([summary("scripted", 1.1)] if with_scripted else [])
    (run_dir / "results.json").write_text(json.dumps({"run_dir": str(run_dir), "iterations": 3, "frames": frames,
                                                      "train_hours": 0.5, "results": results}))
    return run_dir


@pytest.fixture
def runs(tmp_path):
    return {"meta-RL": fake_run(tmp_path / "meta", "meta_sac", 0.4, 3600, True),
            "SAC": fake_run(tmp_path / "sac", "sac_random", 0.2, 3600, True)}


def test_rows_take_the_run_labels_and_keep_one_scripted_row(runs):
    rows = comparison_rows(runs)
    assert [r["label"] for r in rows] == ["meta-RL", "scripted", "SAC"]
    assert rows[0]["mean"] == 0.4 and rows[0]["frames"] == 3600 and rows[1]["frames"] is None
    table = results_markdown(rows)
    assert "| meta-RL | balls_scooped | 0.400 | 0.100 | 0.025 | 20 x 3 | 3,600 | 0.50 |" in table
    assert "| scripted | balls_scooped | 1.100 |" in table and "| - | - |" in table


def test_evaluate_recipe_lists_are_read_as_rows(tmp_path):
    (tmp_path / "results.json").write_text(json.dumps([summary("meta_sac [res512]", 0.5, sims=2, trials=1)]))
    rows = comparison_rows({"transfer": tmp_path})
    assert rows[0]["label"] == "meta_sac [res512]" and rows[0]["num_simulators"] == 2 and rows[0]["frames"] is None


def test_an_unfinished_run_is_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="has not finished"):
        comparison_rows({"x": tmp_path})


def test_curves_overlay_every_run_and_skip_metrics_nobody_logged(runs, tmp_path):
    assert read_scalars(runs["SAC"], "eval/metric")[-1] == (3600, pytest.approx(0.2))
    png = plot_runs(runs, ["eval/metric", "never/logged"], tmp_path / "fig.png", title="t")
    assert png is not None and png.stat().st_size > 1000 and not list(tmp_path.glob(".*.tmp.png"))
    assert plot_runs(runs, ["never/logged"], tmp_path / "none.png") is None and not (tmp_path / "none.png").exists()


def test_compare_recipe_writes_the_table_and_the_figure(runs, tmp_path):
    out = tmp_path / "cmp"
    spec = "{" + ", ".join(f"{k}: {v}" for k, v in runs.items()) + "}"
    proc = subprocess.run([sys.executable, str(ROOT / "recipes" / "compare.py"), f"runs={spec}", f"hydra.run.dir={out}"],
                          capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "| SAC | balls_scooped | 0.200 |" in (out / "compare.md").read_text()
    assert (out / "curves.png").stat().st_size > 1000
    bad = subprocess.run([sys.executable, str(ROOT / "recipes" / "compare.py"), f"hydra.run.dir={out}"],
                         capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert bad.returncode != 0 and "runs={label: run folder" in bad.stderr


def test_methods_pair_with_the_baseline_met_on_the_same_simulators(tmp_path):
    def write(name, results):
        (tmp_path / name).mkdir()
        (tmp_path / name / "results.json").write_text(json.dumps({"frames": 1200, "train_hours": 0.1, "results": results}))
        return tmp_path / name

    two = [[2.0, 1.0], [1.0, 1.0]]
    runs = {"meta-RL": write("meta", [summary("meta_sac", 1.25, sims=2, trials=2, values=two),
                                      summary("scripted", 1.0, sims=2, trials=2, values=[[1.0, 1.0], [1.0, 1.0]])]),
            "old": write("old", [summary("sac_random", 0.5, sims=2, trials=2)]),  # written without values
            "transfer": write("sph", [summary("meta_sac [sph]", 0.5, sims=2, trials=2, values=[[1.0, 0.0], [0.0, 1.0]]),
                                      summary("scripted [sph]", 1.0, sims=2, trials=2, values=[[1.0, 1.0], [1.0, 1.0]])])}
    pairs = paired_rows(comparison_rows(runs))
    # the SPH row pairs with the scripted SPH row, not the 64^2 one; the run without values is left out
    assert [(p["a"], p["b"]) for p in pairs] == [("meta-RL", "scripted"), ("transfer", "scripted [sph]")]
    assert pairs[0]["mean_difference"] == pytest.approx(0.25) and pairs[0]["simulators_above"] == 1
    assert pairs[1]["mean_difference"] == pytest.approx(-0.5) and pairs[1]["simulators_below"] == 2
    out = tmp_path / "cmp"
    spec = "{" + ", ".join(f"{k}: {v}" for k, v in runs.items()) + "}"
    proc = subprocess.run([sys.executable, str(ROOT / "recipes" / "compare.py"), f"runs={spec}", "curves=[]",
                           f"hydra.run.dir={out}"], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "| meta-RL | scripted | balls_scooped | +0.250 |" in (out / "compare.md").read_text()
