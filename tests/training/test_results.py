"""One results writer for training and evaluation runs, one schema, read back by the cross-run comparison."""
from __future__ import annotations

import json

import pytest
import torch

from torchrl_fluid.evaluation import EvaluationResult
from torchrl_fluid.training import comparison_rows
from torchrl_fluid.training.results import SCHEMA_VERSION, TrainingRun, printable, results_summary, write_results

SIMS = [{"solver": "mpm", "resolution": 64, "gravity": 20.0}, {"solver": "mpm", "resolution": 64, "gravity": 40.0}]


def result(label: str, values, sims=SIMS) -> EvaluationResult:
    return EvaluationResult("balls_scooped", torch.tensor(values, dtype=torch.float32), list(sims), label=label)


def test_a_training_run_writes_its_length_its_results_and_the_pairing(tmp_path):
    run = TrainingRun(iterations=4, frames=160, train_hours=0.01, selected_iteration=2, best_check=1.5)
    results = [result("meta_sac", [[2.0, 1.0], [1.0, 1.0]]), result("scripted", [[1.0, 1.0], [1.0, 1.0]]),
               result("meta_sac [solvers=['sph']]", [[0.0, 0.0], [1.0, 0.0]], [{"solver": "sph"}] * 2)]
    summary = write_results(tmp_path, results, training=run)
    kept = json.loads((tmp_path / "results.json").read_text())
    assert kept == summary
    assert kept["schema"] == SCHEMA_VERSION and kept["kind"] == "training" and kept["run_dir"] == str(tmp_path)
    assert {k: kept[k] for k in ("iterations", "frames", "train_hours", "selected_iteration", "best_check")} == {
        "iterations": 4, "frames": 160, "train_hours": 0.01, "selected_iteration": 2, "best_check": 1.5}
    assert [r["label"] for r in kept["results"]] == ["meta_sac", "scripted", "meta_sac [solvers=['sph']]"]
    assert kept["results"][0]["values"] == [[2.0, 1.0], [1.0, 1.0]] and kept["results"][0]["simulators"] == SIMS
    # paired with the baseline met on the same simulators only (the SPH setting met other ones)
    assert [(p["a"], p["b"]) for p in kept["paired"]] == [("meta_sac", "scripted")]
    assert kept["paired"][0]["mean_difference"] == pytest.approx(0.25) and kept["paired"][0]["simulators_above"] == 1
    text = (tmp_path / "results.md").read_text()
    assert text.startswith("| method | metric | mean |") and "| meta_sac | scripted | balls_scooped | +0.250 |" in text
    assert text.count("### ") == 3 and "### meta_sac [solvers=['sph']]" in text
    assert not list(tmp_path.glob(".results.*"))  # written atomically: no temporary file left


def test_an_evaluation_run_has_no_training_keys_and_both_kinds_compare(tmp_path):
    trained = TrainingRun(iterations=1, frames=40, train_hours=0.5, selected_iteration=1)
    write_results(tmp_path / "train", [result("meta_sac", [[1.0], [0.0]]), result("scripted", [[1.0], [1.0]])],
                  training=trained)
    evaluated = write_results(tmp_path / "eval", [result("tiny [train]", [[2.0], [2.0]]),
                                                  result("scripted [train]", [[1.0], [1.0]])])
    assert evaluated["kind"] == "evaluation" and not {"frames", "iterations", "train_hours"} & set(evaluated)
    assert [(p["a"], p["b"]) for p in evaluated["paired"]] == [("tiny [train]", "scripted [train]")]
    rows = comparison_rows({"meta-RL": tmp_path / "train", "transfer": tmp_path / "eval"})
    # a training run's first result takes the run's label and budget; an evaluation's rows keep theirs
    assert [(r["label"], r["frames"]) for r in rows] == [("meta-RL", 40), ("scripted", None),
                                                         ("tiny [train]", None), ("scripted [train]", None)]


def test_the_printed_line_leaves_the_episodes_out_and_an_empty_list_is_refused(tmp_path):
    summary = results_summary(tmp_path, [result("a", [[1.0], [0.0]])])
    brief = printable(summary)
    assert "values" not in brief["results"][0] and brief["results"][0]["mean"] == 0.5
    assert "values" in summary["results"][0]  # the summary itself is left as it was
    with pytest.raises(ValueError, match="at least one evaluation result"):
        results_summary(tmp_path, [])
