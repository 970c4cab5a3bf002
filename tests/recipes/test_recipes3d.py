"""The 3D benchmarks' configs of recipes/train.py run end to end with tiny overrides (experiment=tiny3d:
40x24x16 simulators, an 8x6x4 observation, 10-step episodes): pretraining Table 4's encoder, training,
resume (Balance3D, Juggle3D), the final protocol beside the scripted controller, videos; and
recipes/evaluate.py on a 3D checkpoint, with the paper's test setup (no cuboid faces).

As in test_recipes.py, the module-scoped fixtures run each recipe once and the tests check one output each.
"""
from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from .running import Run, run_recipe, scalars

TINY3D = ["experiment=tiny3d", "torch_threads=1"]
SMALL_SIMULATORS = ["env.obs_grid=[8,6,4]", "env.distribution.resolutions=[40]",
                    "+env.distribution.fixed.ball_radius=0.06"]
#: MusicPlayer3D's tiny episode: 30 steps of 0.006 s hold a random script's first note (and its 0.15 s window)
MUSIC_TINY = ["env.max_steps=30", "train.total_frames=240", "+env.options={note_start: 0.01}",
              "evaluation.options.melodies=null"]


@pytest.fixture(scope="module")
def work(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("recipes3d")


@pytest.fixture(scope="module")
def encoder_run(work) -> Run:
    """recipes/pretrain_encoder.py on Balance3D's random-action fields."""
    return run_recipe("pretrain_encoder", work / "pretrain", "env=balance3d", *SMALL_SIMULATORS, "encoder.mirror=false",
                      "encoder.num_fields=64", "encoder.epochs=2", "encoder.env_batch_size=4",
                      "encoder.episode_steps=10", f"out={work / 'encoder3d.pt'}")


@pytest.fixture(scope="module")
def balance_run(work) -> Run:
    """4 iterations of 4 scenes x 10 steps; the encoder pretrained into the run folder; wandb offline, videos; the
    protocol also at 50 cells (a transfer setting, as Table 8's resolutions are)."""
    return run_recipe("train", work / "balance", *TINY3D, "logger.mode=offline",
                      "evaluation.transfer=[{resolutions: [50]}]", config_name="balance3d")


@pytest.fixture(scope="module")
def balance_resumed(work) -> tuple[Run, Run]:
    """The same run stopped after 2 of 4 iterations, then the same command again (it resumes)."""
    common = [*TINY3D, "logger.mode=offline", "video.enabled=false", "evaluation.scripted=false"]
    first = run_recipe("train", work / "balance_resumed", *common, "train.total_frames=80", config_name="balance3d")
    return first, run_recipe("train", work / "balance_resumed", *common, config_name="balance3d")


@pytest.fixture(scope="module")
def juggle_run(work, encoder_run) -> Run:
    return run_recipe("train", work / "juggle", *TINY3D, f"encoder.path={work / 'encoder3d.pt'}", "logger=csv",
                      "train.eval_every=0", config_name="juggle3d")


@pytest.fixture(scope="module")
def juggle_resumed(work, encoder_run) -> tuple[Run, Run]:
    """Juggle3D stopped after 2 of 4 iterations, then resumed (its instructions are drawn per episode)."""
    common = [*TINY3D, f"encoder.path={work / 'encoder3d.pt'}", "logger=csv", "train.eval_every=0",
              "video.enabled=false", "evaluation.scripted=false"]
    first = run_recipe("train", work / "juggle_resumed", *common, "train.total_frames=80", config_name="juggle3d")
    return first, run_recipe("train", work / "juggle_resumed", *common, config_name="juggle3d")


@pytest.fixture(scope="module")
def music_run(work, encoder_run) -> Run:
    return run_recipe("train", work / "music", *TINY3D, *MUSIC_TINY, f"encoder.path={work / 'encoder3d.pt'}",
                      "logger=csv", "train.eval_every=0", "video.enabled=false", config_name="music_player3d")


# ------------------------------------------------------------------ pretraining Table 4's encoder
def test_pretrain_encoder_recipe_fits_table4s_encoder_on_3d_fields(encoder_run, work):
    summary = encoder_run.summary()
    from torchrl_fluid.modules import load_autoencoder

    model = load_autoencoder(work / "encoder3d.pt")
    assert model.config.grid == (8, 6, 4) and model.config.in_channels == 3 and model.feature_dim == 64
    assert model.config.strides[0] == (2, 2, 2) and model.config.kernels[-1] == (4, 3, 2)  # Table 4's form
    assert summary["num_fields"] == 64 and summary["num_held_out"] == 8
    assert 0.0 < summary["val_loss"] < float("inf") and summary["val_zero_baseline"] > 0.0


def test_balance3d_pretrains_its_encoder_into_the_run_folder(balance_run):
    balance_run.summary()
    from torchrl_fluid.modules import load_autoencoder

    assert load_autoencoder(balance_run.run_dir / "velocity_encoder.pt").config.grid == (8, 6, 4)
    assert "pretraining a velocity encoder into" in balance_run.stdout + balance_run.stderr


# ------------------------------------------------------------------ Balance3D: training, checks, resume, protocol
def test_balance3d_trains_and_logs_every_iteration(balance_run):
    summary = balance_run.summary()
    assert summary["iterations"] == 4 and summary["frames"] == 160
    for name in ("train/loss_qvalue", "train/loss_actor", "train/loss_kl", "train/alpha", "train/metric"):
        rows = scalars(balance_run.run_dir, name)
        assert [s for s, _ in rows] == [40, 80, 120, 160], name
        assert all(torch.isfinite(torch.tensor(v)) for _, v in rows), name
    # a random start (the paper), then the learner: no demonstrations in the 3D configs
    assert not (balance_run.run_dir / "csv" / "scalars" / "train" / "demo_return.csv").exists()
    # frames balanced of 10-step training episodes (the faces bounce the balls at training)
    assert all(0 <= v <= 10 for _, v in scalars(balance_run.run_dir, "train/metric"))
    assert list((balance_run.run_dir / "wandb").rglob("offline-run-*")), "wandb wrote no offline run"


def test_balance3d_agent_reads_the_3d_observations(balance_run):
    from torchrl_fluid.training import load_checkpoint

    ckpt = load_checkpoint(balance_run.run_dir / "checkpoint.pt")
    config = ckpt["config"]
    assert config["env"]["name"] == "Balance3D" and config["algo"]["task_representation"] is False
    assert config["algo"]["agent"]["obs_keys"] == ["velocity_features", "spouts", "balls", "ball_target"]
    # the actor's first layer reads 64 features + 2 x 7 spout entries + 3 x 13 ball entries + 3 x 3 targets + z (4)
    first = next(v for k, v in ckpt["agent"].items() if "actor" in k and k.endswith("weight"))
    assert first.shape[1] == 64 + 14 + 39 + 9 + 4


def test_balance3d_protocol_is_table8s_beside_the_scripted_controller(balance_run):
    summary = balance_run.summary()
    kept = json.loads((balance_run.run_dir / "results.json").read_text())
    setting = "[resolutions=[50]]"
    assert [(r["label"], r["metric"]) for r in kept["results"]] == [
        ("meta_sac", "frames_balanced"), ("scripted", "frames_balanced"),
        (f"meta_sac {setting}", "frames_balanced"), (f"scripted {setting}", "frames_balanced")]
    # each paired with the scripted controller on its own simulators: the training draw, then 50 cells
    assert [(p["a"], p["b"]) for p in kept["paired"]] == [("meta_sac", "scripted"),
                                                          (f"meta_sac {setting}", f"scripted {setting}")]
    assert all(sim["resolution"] == 50 for sim in kept["results"][2]["simulators"])
    assert kept["results"][2]["simulators"] == kept["results"][3]["simulators"]
    for key in ("video", "scripted_video"):
        assert Path(summary[key]).is_file() and Path(summary[key]).stat().st_size > 1000, key
    assert Path(summary["curves"]).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_balance3d_resumed_run_continues_with_the_same_losses(balance_run, balance_resumed):
    first, second = balance_resumed
    assert first.summary()["frames"] == 80
    assert second.summary()["frames"] == 160 and "resumed" in second.stdout
    for name in ("train/loss_qvalue", "train/loss_actor", "train/loss_value", "train/loss_kl", "train/episode_return"):
        assert scalars(second.run_dir, name) == scalars(balance_run.run_dir, name), name


def test_evaluate_recipe_on_a_3d_checkpoint_at_another_resolution(work, balance_run):
    """recipes/evaluate.py on a Balance3D checkpoint: its own distribution and 50 cells, faces off, beside the
    scripted controller on the same simulators."""
    run = run_recipe("evaluate", work / "evaluate3d", "env=balance3d",
                     f"checkpoints={{tiny: {balance_run.run_dir / 'checkpoint.pt'}}}", "num_simulators=2", "trials=1",
                     "+setting_overrides.res50={resolutions: [50]}", "settings=[train,res50]",
                     "options={cuboid_enabled: false}", "video=false")
    summary = run.summary()
    assert [r["label"] for r in summary["results"]] == ["tiny [train]", "scripted [train]", "tiny [res50]",
                                                        "scripted [res50]"]
    kept = json.loads((run.run_dir / "results.json").read_text())
    assert [(p["a"], p["b"]) for p in kept["paired"]] == [("tiny [train]", "scripted [train]"),
                                                          ("tiny [res50]", "scripted [res50]")]
    assert all(sim["resolution"] == 50 for sim in kept["results"][2]["simulators"])


# ------------------------------------------------------------------ Juggle3D and MusicPlayer3D
def test_juggle3d_trains_and_counts_swaps(juggle_run):
    summary = juggle_run.summary()
    assert summary["iterations"] == 4 and summary["frames"] == 160
    assert [(r["label"], r["metric"]) for r in summary["results"]] == [("meta_sac", "swaps_completed"),
                                                                       ("scripted", "swaps_completed")]
    assert all(r["mean"] >= 0 for r in summary["results"])
    assert Path(summary["video"]).stat().st_size > 1000


def test_juggle3d_resumed_run_continues_with_the_same_losses(juggle_run, juggle_resumed):
    first, second = juggle_resumed
    assert first.summary()["frames"] == 80 and second.summary()["frames"] == 160 and "resumed" in second.stdout
    for name in ("train/loss_qvalue", "train/loss_actor", "train/loss_kl", "train/episode_return"):
        assert scalars(second.run_dir, name) == scalars(juggle_run.run_dir, name), name


def test_music_player3d_trains_and_scores_the_hit_rate(music_run):
    summary = music_run.summary()
    assert summary["iterations"] == 2 and summary["frames"] == 240  # 4 scenes x 30 steps per iteration
    assert [(r["label"], r["metric"]) for r in summary["results"]] == [("meta_sac", "hit_rate"),
                                                                       ("scripted", "hit_rate")]
    assert all(0.0 <= r["mean"] <= 1.0 for r in summary["results"])
    rows = scalars(music_run.run_dir, "train/loss_qvalue")
    assert len(rows) == 2 and all(torch.isfinite(torch.tensor(v)) for _, v in rows)
