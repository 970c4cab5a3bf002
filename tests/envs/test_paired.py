"""Pairing two methods' protocol scores simulator by simulator (pure torch: no simulator needed)."""
import json

import pytest
import torch

from torchrl_fluid.evaluation import EvaluationResult, can_pair, paired_difference, paired_table, without_episodes

SIMS = [{"solver": "mpm", "resolution": 64, "gravity": g, "stiffness": 700.0, "density_ratio": [0.9, 1.1]}
        for g in (20.0, 40.0, 60.0)]


def result(label, values, sims=SIMS):
    return EvaluationResult("balls_scooped", torch.tensor(values, dtype=torch.float32), list(sims), label=label)


def test_the_paired_difference_is_the_mean_and_stderr_of_per_simulator_differences():
    a = result("learned", [[2, 1], [1, 1], [0, 1]])   # per-simulator means 1.5, 1.0, 0.5
    b = result("scripted", [[1, 1], [1, 1], [1, 0]])  # 1.0, 1.0, 0.5
    p = paired_difference(a, b)
    # differences 0.5, 0, 0: mean 1/6, sample std sqrt(1/12), stderr sqrt(1/12) / sqrt(3) = 1/6
    assert p["mean_difference"] == pytest.approx(1 / 6, abs=1e-4)
    assert p["stderr"] == pytest.approx(1 / 6, abs=1e-4)
    assert (p["simulators_above"], p["simulators_below"], p["simulators_level"]) == (1, 0, 2)
    assert (p["episodes_a"], p["episodes_b"]) == (6, 5)
    # the pairing is antisymmetric
    q = paired_difference(b, a)
    assert q["mean_difference"] == pytest.approx(-p["mean_difference"]) and q["simulators_below"] == 1
    row = paired_table([p]).splitlines()[-1]
    assert row == "| learned | scripted | balls_scooped | +0.167 | 0.167 | 1 / 0 / 2 | 6 vs 5 |"


def test_results_on_other_simulators_or_protocols_are_not_paired():
    a = result("learned", [[1, 1], [1, 1], [1, 1]])
    other_sims = [dict(s, gravity=s["gravity"] + 1) for s in SIMS]
    assert not can_pair(a, result("scripted", [[1, 1], [1, 1], [1, 1]], other_sims))
    with pytest.raises(ValueError, match="different simulators"):
        paired_difference(a, result("scripted", [[1, 1], [1, 1], [1, 1]], other_sims))
    with pytest.raises(ValueError, match="simulators x trials"):
        paired_difference(a, result("scripted", [[1], [1], [1]]))
    success = EvaluationResult("success", a.values, list(SIMS), label="targeted")
    with pytest.raises(ValueError, match="different metrics"):
        paired_difference(a, success)


def test_a_summary_round_trips_through_json_with_its_episodes():
    a = result("learned", [[2, 1], [1, 1], [0, 1]])
    back = EvaluationResult.from_summary(json.loads(json.dumps(a.summary())))
    assert torch.equal(back.values, a.values) and back.simulators == SIMS and back.label == "learned"
    assert can_pair(back, a)
    brief = without_episodes(a.summary())  # what the recipes print: the statistics only
    assert "values" not in brief and "simulators" not in brief and brief["mean"] == pytest.approx(a.mean, abs=1e-4)
    old = {k: v for k, v in a.summary().items() if k != "values"}  # a results.json from before values were kept
    with pytest.raises(ValueError, match="no per-episode 'values'"):
        EvaluationResult.from_summary(old)
