"""Each recipe runs end to end in a subprocess with tiny overrides: logs, a checkpoint, a video.

One module-scoped pretraining gives the encoder every other run uses (so
they skip pretraining); one uninterrupted training run serves the
end-to-end, resume, evaluate and render tests.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[2]
TINY = ["experiment=tiny", "torch_threads=1"]
ENV_TINY = ["env.obs_grid=[16,16]", "env.distribution.resolutions=[64]"]


def run_recipe(name: str, run_dir: Path, *overrides: str, timeout: int = 600) -> dict:
    """Run recipes/<name>.py in a fresh interpreter; return the JSON summary it prints last."""
    cmd = [sys.executable, str(ROOT / "recipes" / f"{name}.py"), f"hydra.run.dir={run_dir}", *overrides]
    env = {**os.environ, "WANDB_SILENT": "true", "WANDB_MODE": "offline", "PYTHONPATH": str(ROOT)}
    proc = subprocess.run(cmd, cwd=run_dir.parent, env=env, capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f"{name} failed ({proc.returncode}):\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    lines = [l for l in proc.stdout.splitlines() if l.startswith("{")]
    assert lines, f"{name} printed no JSON summary:\n{proc.stdout[-2000:]}"
    return {**json.loads(lines[-1]), "_stdout": proc.stdout}


def scalars(run_dir: Path, name: str) -> list[tuple[int, float]]:
    path = run_dir / "csv" / "scalars" / f"{name}.csv"
    assert path.is_file(), f"no CSV log {path}"
    return [(int(a), float(b)) for a, b in (l.split(",") for l in path.read_text().splitlines() if l)]


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("recipes")


@pytest.fixture(scope="module")
def encoder(work) -> Path:
    out = work / "encoder16.pt"
    summary = run_recipe("pretrain_encoder", work / "pretrain", *ENV_TINY, "encoder.num_fields=64", "encoder.epochs=2",
                         "encoder.env_batch_size=4", "encoder.episode_steps=10", f"out={out}")
    from torchrl_fluid.modules import load_autoencoder

    model = load_autoencoder(out)
    assert tuple(model.config.grid) == (16, 16)
    assert summary["num_fields"] == 64 and summary["epochs"] == 2
    assert 0.0 < summary["val_loss"] < float("inf") and summary["val_zero_baseline"] > 0.0
    assert (work / "pretrain" / "encoder.json").is_file()
    return out


@pytest.fixture(scope="module")
def full_run(work, encoder) -> tuple[Path, dict]:
    run_dir = work / "scoop_full"
    summary = run_recipe("scoop", run_dir, *TINY, f"encoder.path={encoder}", "logger.mode=offline")
    return run_dir, summary


def test_pretrain_encoder_recipe_writes_a_loadable_encoder(encoder):
    assert encoder.stat().st_size > 0


def test_scoop_recipe_end_to_end_logs_checkpoint_video_curves(full_run):
    run_dir, summary = full_run
    assert summary["iterations"] == 4 and summary["frames"] == 160  # 4 scenes x 10 steps per iteration
    # logs: every iteration's losses and returns in the CSV, wandb's offline run folder beside it
    for name in ("train/loss_qvalue", "train/loss_actor", "train/loss_kl", "train/loss_bc", "train/alpha"):
        rows = scalars(run_dir, name)
        assert [s for s, _ in rows] == [40, 80, 120, 160], name
        assert all(torch.isfinite(torch.tensor(v)) for _, v in rows)
    # the default acts through the residual on the scripted controller, and demonstrates the zero residual: the
    # first iteration is all demonstrations (tiny: prefill 1 iteration, then 1 of 4 scenes demonstrated); the
    # learner's own episodes are logged from the second on, apart from the demonstrator's
    assert [s for s, _ in scalars(run_dir, "train/demo_return")] == [40, 80, 120, 160]
    assert [s for s, _ in scalars(run_dir, "train/episode_return")] == [80, 120, 160]
    # the default does not clone them (bc_weight 0), so no batch counts demonstrations for cloning
    # (the run with cloning below checks the fraction)
    assert [v for _, v in scalars(run_dir, "train/bc_demos")] == [0.0] * 4
    # eval_every=2, and train.check_start checks the untrained controller (the scripted one) at frame 0
    assert [s for s, _ in scalars(run_dir, "eval/metric")] == [0, 80, 160]
    offline = list((run_dir / "wandb").rglob("offline-run-*"))
    assert offline, "wandb wrote no offline run"
    # checkpoint: everything a resume needs
    from torchrl_fluid.training import load_checkpoint

    ckpt = load_checkpoint(run_dir / "checkpoint.pt")
    assert ckpt["iteration"] == 4 and ckpt["frames"] == 160
    assert ckpt["config"]["env"]["residual"] == {"base": "scripted", "scale": 0.01, "observe_base": True,
                                                 "choose_target": True}
    # keep_best: the final protocol evaluates the best-checked controller, checked on validation simulators
    best = load_checkpoint(run_dir / "best.pt")
    checks = dict(scalars(run_dir, "eval/metric"))
    assert best["iteration"] in (0, 2, 4) and best["frames"] == 40 * best["iteration"]
    assert best["metric"] == pytest.approx(checks[best["frames"]]) == pytest.approx(max(checks.values()))
    assert tuple(ckpt["best"]) == (best["metric"], best["iteration"])
    from torchrl_fluid.training import load_trained

    _, kept, _ = load_trained(run_dir / "best.pt", 4)  # best.pt is a checkpoint evaluate.py and render.py can load
    assert all(torch.equal(v, best["agent"][k]) for k, v in kept.state_dict().items())
    assert summary["selected_iteration"] == best["iteration"] and summary["best_check"] == best["metric"]
    first_best = min(f for f, v in checks.items() if v == max(checks.values()))
    assert best["frames"] == first_best  # a later check replaces the kept controller only when it is better
    assert {"agent", "optimizer", "buffer", "rng", "logger_run_id", "config"} <= set(ckpt)
    assert any(k.endswith("log_alpha") for k in ckpt["agent"])
    assert ckpt["buffer"]["num_inserted"] == 16  # 4 iterations x 4 trajectories
    assert not list(run_dir.glob(".checkpoint.pt.*"))  # no temporary file left behind
    # the final protocol beside the scripted baseline, a video, the curves
    labels = [r["label"] for r in summary["results"]]
    assert labels == ["meta_sac", "scripted"]
    assert all(r["metric"] == "balls_scooped" for r in summary["results"])
    video = Path(summary["video"])
    assert video.is_file() and video.stat().st_size > 1000
    assert Path(summary["curves"]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = (run_dir / "results.md").read_text()
    assert "| meta_sac | balls_scooped |" in text and "### scripted" in text
    # the trained controller paired with the scripted one on the same simulators, and the episodes kept for it
    assert "| meta_sac | scripted | balls_scooped |" in text
    kept = json.loads((run_dir / "results.json").read_text())
    pair = kept["paired"][0]
    n, trials = kept["results"][0]["num_simulators"], kept["results"][0]["trials"]
    assert (pair["a"], pair["b"]) == ("meta_sac", "scripted")
    assert pair["simulators_above"] + pair["simulators_below"] + pair["simulators_level"] == n
    assert all(len(r["values"]) == n and len(r["simulators"]) == n for r in kept["results"])
    mean_diff = (sum(map(sum, kept["results"][0]["values"])) - sum(map(sum, kept["results"][1]["values"]))) / (n * trials)
    assert pair["mean_difference"] == pytest.approx(mean_diff, abs=1e-3)


def test_resumed_run_continues_with_the_same_losses(work, encoder, full_run):
    """Stop after 2 of 4 iterations, rerun the same command: iterations 3-4 equal the uninterrupted run's."""
    full_dir, _ = full_run
    run_dir = work / "scoop_resumed"
    common = [*TINY, f"encoder.path={encoder}", "logger.mode=offline", "video.enabled=false"]
    first = run_recipe("scoop", run_dir, *common, "train.total_frames=80")
    assert first["frames"] == 80
    second = run_recipe("scoop", run_dir, *common)
    assert "resumed" in second["_stdout"] and second["frames"] == 160
    for name in ("train/loss_qvalue", "train/loss_actor", "train/loss_value", "train/loss_kl", "train/episode_return"):
        assert scalars(run_dir, name) == scalars(full_dir, name), name
    ids = {p.name.rsplit("-", 1)[-1] for p in (run_dir / "wandb").rglob("offline-run-*")}
    assert len(ids) == 1, f"the resumed run logged to another wandb run: {ids}"


def test_targeted_scoop_recipe_with_her_from_demonstrations(work, encoder):
    """Demonstrations without the residual: the scripted controller's own actions, cloned."""
    run_dir = work / "targeted"
    summary = run_recipe("targeted_scoop", run_dir, *TINY, f"encoder.path={encoder}", "logger=csv",
                         "train.total_frames=120", "video.size=64", "evaluation.scripted=false", "env.residual=null",
                         "train.prefill.policy=scripted", "train.prefill.demo_scenes=1", "algo.agent.bc_weight=5",
                         "train.eval_every=0")
    # train.eval_every=0 turns the checks off, the start's too: nothing kept, the last controller evaluated
    assert not (run_dir / "csv" / "scalars" / "eval" / "metric.csv").exists() and not (run_dir / "best.pt").exists()
    assert summary["selected_iteration"] == summary["iterations"] == 3 and summary["best_check"] is None
    # evaluation.scripted=false: only the trained controller is evaluated and recorded (a sweep's other runs)
    assert [(r["label"], r["metric"]) for r in summary["results"]] == [("meta_sac", "success")]
    assert "scripted_video" not in summary and not (run_dir / "videos" / "scripted.mp4").exists()
    assert len(scalars(run_dir, "train/relabeled")) == 3
    assert Path(summary["video"]).is_file() and (run_dir / "checkpoint.pt").is_file()
    # the first iteration is all demonstrations; the learner's own episodes are logged from the second on,
    # apart from the demonstrator's, and the cloning term sees the demonstrated share of each batch
    assert [s for s, _ in scalars(run_dir, "train/demo_return")] == [40, 80, 120]
    assert [s for s, _ in scalars(run_dir, "train/episode_return")] == [80, 120]
    demos = dict(scalars(run_dir, "train/bc_demos"))
    assert demos[40] == 1.0 and all(0.0 < demos[s] < 1.0 for s in (80, 120))
    assert all(torch.isfinite(torch.tensor(v)) for _, v in scalars(run_dir, "train/loss_bc"))


def test_evaluate_recipe_on_a_checkpoint_and_the_scripted_baseline(work, full_run):
    full_dir, _ = full_run
    run_dir = work / "evaluate"
    summary = run_recipe("evaluate", run_dir, f"checkpoints={{tiny: {full_dir / 'checkpoint.pt'}}}", "num_simulators=2",
                         "trials=1", "settings=[train]")
    labels = [r["label"] for r in summary["results"]]
    assert labels == ["tiny [train]", "scripted [train]"]
    # the run kept a best-checked controller: evaluating its checkpoint.pt says that this is the last one
    assert f"its results.json reports the kept one, {full_dir / 'best.pt'}" in summary["_stdout"]
    assert all(r["num_simulators"] == 2 and r["trials"] == 1 for r in summary["results"])
    # progress after each batch of episodes (a long protocol is not silent)
    assert "[evaluate] tiny [train]: 2/2 episodes" in summary["_stdout"]
    assert "[evaluate] scripted [train]: 2/2 episodes" in summary["_stdout"]
    # both met the same two simulators, so they are paired
    assert [(p["a"], p["b"]) for p in summary["paired"]] == [("tiny [train]", "scripted [train]")]
    assert (run_dir / "results.md").is_file() and (run_dir / "videos" / "tiny_train.mp4").stat().st_size > 1000


def test_render_recipe_adapts_then_records_at_a_higher_resolution(work, full_run):
    full_dir, _ = full_run
    run_dir = work / "render"
    summary = run_recipe("render", run_dir, f"checkpoint={full_dir / 'checkpoint.pt'}", "resolution=96", "size=96")
    assert summary["resolution"] == 96 and summary["steps"] == 10
    assert len(summary["adaptation_returns"]) == 2
    assert Path(summary["video"]).stat().st_size > 1000


def test_bad_config_is_a_clear_error(work):
    cmd = [sys.executable, str(ROOT / "recipes" / "scoop.py"), f"hydra.run.dir={work / 'bad'}", "algo=ppo"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=work)
    assert proc.returncode != 0 and "algo" in proc.stderr and "meta_sac" in proc.stderr
    cmd = [sys.executable, str(ROOT / "recipes" / "scoop.py"), f"hydra.run.dir={work / 'bad'}",
           "train.eval_seed=12345", "evaluation.seed=12345"]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120, cwd=work)
    assert proc.returncode != 0 and "train.eval_seed (12345) must differ from evaluation.seed" in proc.stderr
