"""Each recipe runs end to end with tiny overrides: logs, a checkpoint, results, a video.

The module-scoped fixtures run each recipe once and return what it left (no
checks in them); the tests below each check one output, so one failure does
not hide the others. One pretraining gives the encoder every other run uses
(so they skip pretraining); one uninterrupted training run serves the output,
resume, evaluate and render tests.
"""
from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from .running import Run, run_recipe, run_recipe_subprocess, scalars, steps

TINY = ["experiment=tiny", "torch_threads=1"]
ENV_TINY = ["env.obs_grid=[16,16]", "env.distribution.resolutions=[64]"]


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("recipes")


@pytest.fixture(scope="module")
def encoder_run(work) -> Run:
    return run_recipe("pretrain_encoder", work / "pretrain", *ENV_TINY, "encoder.num_fields=64", "encoder.epochs=1",
                      "encoder.env_batch_size=4", "encoder.episode_steps=10", f"out={work / 'encoder16.pt'}")


@pytest.fixture(scope="module")
def encoder(work, encoder_run) -> Path:
    return work / "encoder16.pt"


@pytest.fixture(scope="module")
def full_run(work, encoder) -> Run:
    """4 iterations of 4 scenes x 10 steps, checks every 2 iterations, wandb offline, videos."""
    return run_recipe("train", work / "scoop_full", *TINY, f"encoder.path={encoder}", "logger.mode=offline",
                      "video.size=64")


@pytest.fixture(scope="module")
def resumed_runs(work, encoder) -> tuple[Run, Run]:
    """The same run stopped after 2 of 4 iterations, then the same command again (it resumes)."""
    run_dir = work / "scoop_resumed"
    common = [*TINY, f"encoder.path={encoder}", "logger.mode=offline", "video.enabled=false",
              "evaluation.scripted=false"]
    first = run_recipe("train", run_dir, *common, "train.total_frames=80")
    return first, run_recipe("train", run_dir, *common)


@pytest.fixture(scope="module")
def targeted_run(work, encoder) -> Run:
    """Targeted scooping as a config of the same script; demonstrations without the residual, cloned."""
    return run_recipe("train", work / "targeted", *TINY, f"encoder.path={encoder}", "logger=csv",
                      "train.total_frames=80", "video.size=64", "evaluation.scripted=false", "env.residual=null",
                      "train.prefill.policy=scripted", "train.prefill.demo_scenes=1", "algo.agent.bc_weight=5",
                      "train.eval_every=0", config_name="targeted_scoop")


@pytest.fixture(scope="module")
def paper_run(work, encoder) -> Run:
    """experiment=paper at a CPU size: its own choices (no residual, random start, a set of simulators drawn
    once, the continual protocol) with the sizes shrunk."""
    small = ["taichi.arch=cpu", "torch_threads=1", *ENV_TINY, "env.max_steps=10", f"encoder.path={encoder}",
             "train.env_batch_size=4", "train.total_frames=80", "train.updates_per_iteration=3",
             "train.simulator_set=3", "train.num_trajectories=4", "train.steps_per_trajectory=2",
             "algo.agent.actor_cells=[32,32]", "algo.agent.critic_cells=[32,32]", "algo.agent.encoder_cells=[32,32]",
             "algo.agent.latent_dim=4", "algo.agent.context_length=4", "buffer.capacity=64", "train.eval_every=0",
             "evaluation.num_simulators=2", "evaluation.trials=2", "evaluation.batch_size=4", "evaluation.transfer=[]",
             "video.enabled=false", "logger=csv", "train.compile=false"]  # tests/training/test_compiled_update.py
    return run_recipe("train", work / "paper", "experiment=paper", *small)


# ------------------------------------------------------------------ pretraining
def test_pretrain_encoder_recipe_writes_a_loadable_encoder(encoder_run, encoder):
    summary = encoder_run.summary()
    from torchrl_fluid.modules import load_autoencoder

    assert tuple(load_autoencoder(encoder).config.grid) == (16, 16)
    assert summary["num_fields"] == 64 and summary["epochs"] == 1
    assert 0.0 < summary["val_loss"] < float("inf") and summary["val_zero_baseline"] > 0.0
    assert (encoder_run.run_dir / "encoder.json").is_file()


# ------------------------------------------------------------------ training: one run, one output per test
def test_scoop_logs_every_iteration_to_csv_and_wandb(full_run):
    summary = full_run.summary()
    assert summary["iterations"] == 4 and summary["frames"] == 160  # 4 scenes x 10 steps per iteration
    for name in ("train/loss_qvalue", "train/loss_actor", "train/loss_kl", "train/loss_bc", "train/alpha"):
        rows = scalars(full_run.run_dir, name)
        assert [s for s, _ in rows] == [40, 80, 120, 160], name
        assert all(torch.isfinite(torch.tensor(v)) for _, v in rows)
    assert list((full_run.run_dir / "wandb").rglob("offline-run-*")), "wandb wrote no offline run"


def test_scoop_logs_the_demonstrations_apart_from_the_learner(full_run):
    # the default acts through the residual on the scripted controller and demonstrates the zero residual: the
    # first iteration is all demonstrations (tiny: prefill 1 iteration, then 1 of 4 scenes demonstrated)
    run_dir = full_run.run_dir
    assert steps(run_dir, "train/demo_return") == [40, 80, 120, 160]
    assert steps(run_dir, "train/episode_return") == [80, 120, 160]
    # the default does not clone them (bc_weight 0): no batch counts demonstrations for cloning
    assert [v for _, v in scalars(run_dir, "train/bc_demos")] == [0.0] * 4


def test_scoop_checkpoint_holds_what_a_resume_needs_and_only_the_filled_buffer(full_run):
    from torchrl_fluid.training import load_checkpoint

    ckpt = load_checkpoint(full_run.run_dir / "checkpoint.pt")
    assert ckpt["iteration"] == 4 and ckpt["frames"] == 160
    assert {"agent", "optimizer", "buffer", "rng", "logger_run_id", "config", "best"} <= set(ckpt)
    assert any(k.endswith("log_alpha") for k in ckpt["agent"])
    assert ckpt["config"]["env"]["residual"] == {"base": "scripted", "scale": 0.01, "observe_base": True,
                                                 "choose_target": True}
    buffer = ckpt["buffer"]
    assert buffer["num_inserted"] == 16  # 4 iterations x 4 trajectories
    # of the buffer's 64 slots only the 16 filled trajectories are saved, and what they repeat is not
    packed = buffer["trajectories"]
    assert packed["batch_size"] == [16, 10]
    kinds = {"/".join(k): e["kind"] for k, e in packed["entries"]}
    assert kinds["next/balls"] == "shifted" and kinds["sim_params/gravity"] == "constant"
    assert kinds["next/sim_params/gravity"] == "constant" and kinds["action"] == "full"
    assert not list(full_run.run_dir.glob(".checkpoint.pt.*"))  # no temporary file left behind


def test_scoop_keeps_the_best_checked_controller(full_run):
    summary = full_run.summary()
    run_dir = full_run.run_dir
    from torchrl_fluid.training import load_checkpoint, load_trained

    # eval_every=2, and train.check_start checks the untrained controller (the scripted one) at frame 0
    checks = dict(scalars(run_dir, "eval/metric"))
    assert sorted(checks) == [0, 80, 160]
    best = load_checkpoint(run_dir / "best.pt")
    assert best["iteration"] in (0, 2, 4) and best["frames"] == 40 * best["iteration"]
    assert best["metric"] == pytest.approx(checks[best["frames"]]) == pytest.approx(max(checks.values()))
    # a later check replaces the kept controller only when it is better
    assert best["frames"] == min(f for f, v in checks.items() if v == max(checks.values()))
    assert tuple(load_checkpoint(run_dir / "checkpoint.pt")["best"]) == (best["metric"], best["iteration"])
    _, kept, _ = load_trained(run_dir / "best.pt", 4)  # best.pt is a checkpoint evaluate.py and render.py load
    assert all(torch.equal(v, best["agent"][k]) for k, v in kept.state_dict().items())
    assert summary["selected_iteration"] == best["iteration"] and summary["best_check"] == best["metric"]


def test_scoop_writes_the_results_schema_beside_the_scripted_baseline(full_run):
    full_run.summary()
    kept = json.loads((full_run.run_dir / "results.json").read_text())
    assert kept["schema"] == 1 and kept["kind"] == "training" and kept["run_dir"] == str(full_run.run_dir)
    assert (kept["iterations"], kept["frames"]) == (4, 160) and kept["train_hours"] > 0
    assert [(r["label"], r["metric"]) for r in kept["results"]] == [("meta_sac", "balls_scooped"),
                                                                     ("scripted", "balls_scooped")]
    # the trained controller paired with the scripted one on the same simulators, from the episodes kept
    pair = kept["paired"][0]
    n, trials = kept["results"][0]["num_simulators"], kept["results"][0]["trials"]
    assert (pair["a"], pair["b"]) == ("meta_sac", "scripted")
    assert pair["simulators_above"] + pair["simulators_below"] + pair["simulators_level"] == n
    assert all(len(r["values"]) == n and len(r["simulators"]) == n for r in kept["results"])
    diff = (sum(map(sum, kept["results"][0]["values"])) - sum(map(sum, kept["results"][1]["values"]))) / (n * trials)
    assert pair["mean_difference"] == pytest.approx(diff, abs=1e-3)
    text = (full_run.run_dir / "results.md").read_text()
    assert "| meta_sac | balls_scooped |" in text and "### scripted" in text
    assert "| meta_sac | scripted | balls_scooped |" in text


def test_scoop_records_both_controllers_and_the_curves(full_run):
    summary = full_run.summary()
    for key in ("video", "scripted_video"):
        assert Path(summary[key]).is_file() and Path(summary[key]).stat().st_size > 1000, key
    assert Path(summary["curves"]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_resumed_run_continues_with_the_same_losses(full_run, resumed_runs):
    """Stopped after 2 of 4 iterations, the same command again: iterations 3-4 equal the uninterrupted run's."""
    first, second = resumed_runs
    assert first.summary()["frames"] == 80
    assert second.summary()["frames"] == 160 and "resumed" in second.stdout
    for name in ("train/loss_qvalue", "train/loss_actor", "train/loss_value", "train/loss_kl", "train/episode_return"):
        assert scalars(second.run_dir, name) == scalars(full_run.run_dir, name), name
    ids = {p.name.rsplit("-", 1)[-1] for p in (second.run_dir / "wandb").rglob("offline-run-*")}
    assert len(ids) == 1, f"the resumed run logged to another wandb run: {ids}"


# ------------------------------------------------------------------ targeted scooping: a config of the same script
def test_targeted_scoop_config_trains_with_her_from_demonstrations(targeted_run):
    summary = targeted_run.summary()
    run_dir = targeted_run.run_dir
    assert [(r["label"], r["metric"]) for r in summary["results"]] == [("meta_sac", "success")]
    assert len(scalars(run_dir, "train/relabeled")) == 2
    # the first iteration is all demonstrations; then the demonstrator keeps one scene, and the cloning term
    # sees the demonstrated share of each batch
    assert steps(run_dir, "train/demo_return") == [40, 80] and steps(run_dir, "train/episode_return") == [80]
    demos = dict(scalars(run_dir, "train/bc_demos"))
    assert demos[40] == 1.0 and 0.0 < demos[80] < 1.0
    assert all(torch.isfinite(torch.tensor(v)) for _, v in scalars(run_dir, "train/loss_bc"))


def test_targeted_scoop_without_checks_or_baseline_evaluates_the_last_controller(targeted_run):
    summary = targeted_run.summary()
    run_dir = targeted_run.run_dir
    # train.eval_every=0 turns the checks off, the start's too: nothing kept, the last controller evaluated
    assert not (run_dir / "csv" / "scalars" / "eval" / "metric.csv").exists() and not (run_dir / "best.pt").exists()
    assert summary["selected_iteration"] == summary["iterations"] == 2 and summary["best_check"] is None
    # evaluation.scripted=false: only the trained controller is evaluated and recorded (a sweep's other runs)
    assert "scripted_video" not in summary and not (run_dir / "videos" / "scripted.mp4").exists()
    assert Path(summary["video"]).is_file() and (run_dir / "checkpoint.pt").is_file()


# ------------------------------------------------------------------ evaluation and rendering of the trained run
def test_paper_preset_runs_end_to_end_at_a_cpu_size(paper_run):
    summary = paper_run.summary()
    assert summary["iterations"] == 2 and summary["frames"] == 80
    kept = json.loads((paper_run.run_dir / "results.json").read_text())
    assert [r["label"] for r in kept["results"]] == ["meta_sac_paper", "scripted"]
    assert all(r["protocol"] == "continual" and r["trials"] == 2 for r in kept["results"])
    assert [(p["a"], p["b"]) for p in kept["paired"]] == [("meta_sac_paper", "scripted")]
    from torchrl_fluid.training import load_checkpoint

    config = load_checkpoint(paper_run.run_dir / "checkpoint.pt")["config"]
    assert config["env"].get("residual") is None and config["train"]["prefill"]["policy"] == "random"
    assert config["train"]["simulator_set"] == 3
    # no demonstrations: every episode is the learner's (after the random start)
    assert not (paper_run.run_dir / "csv" / "scalars" / "train" / "demo_return.csv").exists()


def test_evaluate_recipe_on_a_checkpoint_and_the_scripted_baseline(work, full_run):
    run = run_recipe("evaluate", work / "evaluate", f"checkpoints={{tiny: {full_run.run_dir / 'checkpoint.pt'}}}",
                     "num_simulators=2", "trials=1", "settings=[train]")
    summary = run.summary()
    assert [r["label"] for r in summary["results"]] == ["tiny [train]", "scripted [train]"]
    assert all(r["num_simulators"] == 2 and r["trials"] == 1 for r in summary["results"])
    # the run kept a best-checked controller: evaluating its checkpoint.pt says that this is the last one
    assert f"its results.json reports the kept one, {full_run.run_dir / 'best.pt'}" in run.stdout
    # progress after each batch of episodes (a long protocol is not silent)
    assert "[evaluate] tiny [train]: 2/2 episodes" in run.stdout
    assert "[evaluate] scripted [train]: 2/2 episodes" in run.stdout
    # the one results schema: both met the same two simulators, so they are paired
    kept = json.loads((run.run_dir / "results.json").read_text())
    assert kept["schema"] == 1 and kept["kind"] == "evaluation" and "frames" not in kept
    assert [(p["a"], p["b"]) for p in kept["paired"]] == [("tiny [train]", "scripted [train]")]
    assert (run.run_dir / "results.md").is_file() and (run.run_dir / "videos" / "tiny_train.mp4").stat().st_size > 1000


def test_table7_sweep_and_the_papers_sph_row_run_by_name_and_say_how_long_they_take(work):
    """--config-name sweep_bad_balls (settings bad4..bad10) and the sph_paper setting, at a reduced size."""
    run = run_recipe("evaluate", work / "sweep", "num_simulators=1", "trials=1", "env.max_steps=5", *ENV_TINY,
                     "settings=[bad6,sph_paper]", "setting_overrides.sph_paper.resolutions=[64]",
                     config_name="sweep_bad_balls")
    summary = run.summary()
    assert [r["label"] for r in summary["results"]] == ["scripted [bad6]", "scripted [sph_paper]"]
    for label in ("scripted [bad6]", "scripted [sph_paper]"):  # the estimate comes before the protocol starts
        estimate = [i for i, line in enumerate(run.stdout.splitlines()) if line.startswith(f"[evaluate] {label}: 1 "
                                                                                             "simulators x 1 trials")]
        done = [i for i, line in enumerate(run.stdout.splitlines()) if line == f"[evaluate] {label}: 1/1 episodes"]
        assert estimate and done and estimate[0] < done[0] and "s per step here: at most" in run.stdout
    kept = json.loads((run.run_dir / "results.json").read_text())
    bad6, sph = kept["results"]
    assert all(len(sim["density_ratio"]) == 8 for sim in bad6["simulators"])  # 2 good + 6 bad balls
    assert all(sim["solver"] == "sph" and 30.0 <= sim["gravity"] <= 50.0 for sim in sph["simulators"])
    assert all(0.5 <= d <= 1.0 for sim in sph["simulators"] for d in sim["density_ratio"])  # Table 6's SPH ranges


def test_a_trained_controller_is_not_swept_over_other_ball_counts(full_run):
    from torchrl_fluid.training import refuse_other_ball_counts

    ckpt = {"tiny": str(full_run.run_dir / "checkpoint.pt")}  # Scoop2D: 5 balls, no bad ones
    refuse_other_ball_counts(ckpt, {"train": ({}, {}), "res512": ({"resolutions": [512]}, {})})
    with pytest.raises(ValueError, match=r"setting 'bad6' changes \{'num_bad': 6\} but 'tiny' was trained with "
                                         r"\{'num_bad': None\}: a trained controller observes its own number of balls"):
        refuse_other_ball_counts(ckpt, {"bad6": ({}, {"num_bad": 6})})


def test_render_recipe_adapts_then_records_at_a_higher_resolution(work, full_run):
    summary = run_recipe("render", work / "render", f"checkpoint={full_run.run_dir / 'checkpoint.pt'}",
                         "resolution=80", "size=80").summary()
    assert summary["resolution"] == 80 and summary["steps"] == 10  # trained at 64
    assert len(summary["adaptation_returns"]) == 2
    assert Path(summary["video"]).stat().st_size > 1000


# ------------------------------------------------------------------ a bad config
def test_a_bad_config_stops_the_recipe_before_anything_is_built(work):
    run = run_recipe_subprocess("train", work / "bad", *TINY, "algo.agent.lr=-1", "train.num_trajectories=-4",
                                "+train.totl_frames=5", "collector.kind=threads", timeout=300)
    assert run.returncode != 0
    for message in ("4 config problems", "algo.agent.lr must be > 0; got -1",
                    "train.num_trajectories must be >= 1; got -4", "train has unknown keys ['totl_frames']",
                    "collector.kind must be one of ('single', 'multi', 'ray'); got 'threads'"):
        assert message in run.stderr, message
    # raised at the start: no Taichi runtime, no encoder pretrained, no log, no checkpoint
    assert "Starting on arch" not in run.stdout + run.stderr
    assert not any(p.name in ("velocity_encoder.pt", "checkpoint.pt", "csv") for p in run.run_dir.rglob("*"))
