"""Every value of a composed recipe config is checked at the door: the key, what is valid and the bad value.

These go through :func:`torchrl_fluid.training.config.parse` directly (fast, nothing
is built); ``test_recipes.py::test_a_bad_config_stops_the_recipe_before_anything_is_built``
checks the same through a recipe's subprocess.
"""
from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest
from hydra import compose as hydra_compose, initialize_config_dir

from torchrl_fluid.training.config import (CompareConfig, ConfigError, EvaluateConfig, PretrainEncoderConfig,
                                           RenderConfig, TrainRecipeConfig, as_plain, parse)

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def compose(config_name: str, overrides=(), config_dir: Path = CONFIGS):
    """The config hydra composes for a recipe (as ``python recipes/<recipe>.py <overrides>`` would)."""
    with initialize_config_dir(config_dir=str(config_dir), version_base="1.3"):
        return hydra_compose(config_name, list(overrides))


def problems(overrides, config_name="scoop", schema=TrainRecipeConfig, config_dir: Path = CONFIGS) -> list[str]:
    """The problems parse() reports for the composed config (a test failure if it reports none)."""
    cfg = compose(config_name, overrides, config_dir)
    with pytest.raises(ConfigError) as info:
        parse(schema, cfg)
    assert isinstance(info.value, ValueError)
    return info.value.problems


BAD = [  # (overrides of configs/scoop.yaml, the one problem reported)
    (["algo.agent.lr=-1"], "algo.agent.lr must be > 0; got -1"),
    (["algo.agent.gamma=1.5"], "algo.agent.gamma must be in (0, 1]; got 1.5"),
    (["algo.agent.actor_cells=[64,0]"], "algo.agent.actor_cells[1] must be >= 1; got 0"),
    (["algo.agent.critic_cells=[]"], "algo.agent.critic_cells must be a non-empty list, each an int >= 1; got []"),
    (["algo.agent.bc_filter=sometimes"], "algo.agent.bc_filter must be true or false; got 'sometimes'"),
    (["+algo.agent.use_context=false"], "algo.agent has unknown keys ['use_context']"),
    (["train.num_trajectories=-4"], "train.num_trajectories must be >= 1; got -4"),
    (["train.env_batch_size=abc"], "train.env_batch_size must be an int >= 1; got 'abc'"),
    (["train.total_frames=1.5"], "train.total_frames must be an int >= 1; got 1.5"),
    (["train.max_wall_hours=0"], "train.max_wall_hours must be > 0; got 0"),
    (["train.prefill.noise=-0.1"], "train.prefill.noise must be >= 0; got -0.1"),
    (["train.prefill.policy=expert"], "train.prefill.policy must be one of ('random', 'scripted'); got 'expert'"),
    (["+train.totl_frames=5"], "train has unknown keys ['totl_frames']; valid keys: ['check_start', "),
    (["evaluation.batch_size=0"], "evaluation.batch_size must be >= 1; got 0"),
    (["evaluation.ranges=everywhere"], "evaluation.ranges must be one of ('train', 'paper'); got 'everywhere'"),
    (["evaluation.transfer=[{solverz: [sph]}]"], "evaluation.transfer[0] is not a valid distribution override: "
                                                 "unknown simulator-distribution keys ['solverz']"),
    (["evaluation.transfer=[{env: {num_bad: 6}}]"], "evaluation.transfer[0] is not a valid distribution override: the "
                                                    "trained controller's transfer settings change the simulator only"),
    (["collector.kind=threads"], "collector.kind must be one of ('single', 'multi', 'ray'); got 'threads'"),
    (["collector=multi", "collector.num_workers=0"], "collector.num_workers must be >= 1; got 0"),
    (["buffer.capacity=0"], "buffer.capacity must be >= 1; got 0"),
    (["logger.mode=loud"], "logger.mode must be one of ('offline', 'online', 'disabled'); got 'loud'"),
    (["taichi.arch=tpu"], "taichi.arch must be one of ('cpu', 'cuda', 'gpu', 'vulkan', 'metal'); got 'tpu'"),
    (["taichi.num_threads=0"], "taichi.num_threads must be >= 1; got 0"),
    (["video.fps=0"], "video.fps must be >= 1; got 0"),
    (["resume=maybe"], "resume must be true or false; got 'maybe'"),
    (["seed=-1"], "seed must be >= 0; got -1"),
    (["exp_name=null"], "exp_name must be a string; got None"),
    (["env.obs_grid=[16]"], "env.obs_grid must be 2 ints >= 4 for Scoop2D (default [128, 128]); got [16]"),
    (["env.obs_grid=[1,16]"], "env.obs_grid[0] must be >= 2; got 1"),
    (["env.max_steps=0"], "env.max_steps must be >= 1; got 0"),
    (["env.name=Pour2D"], "env.name must be one of ('Scoop2D', 'TargetedScoop2D', 'Balance3D', 'Juggle3D', "
                          "'MusicPlayer3D'); got 'Pour2D'"),
    (["+env.num_bad=3"], "env.num_bad is an option of TargetedScoop2D, not of Scoop2D; got 3"),
    (["env.distribution.resolutions=[3]"], "env.distribution is invalid: resolutions must be ints in [32, 1024]"),
    (["env.residual.scale=0"], "env.residual.scale must be > 0; got 0"),
    (["env.residual.choose_target=maybe"], "env.residual.choose_target must be true, false, or one of "
                                           "('rank', 'position'); got 'maybe'"),
    (["encoder.path=/nonexistent/encoder.pt"], "encoder.path must name an existing encoder file"),
    (["encoder.epochs=0"], "encoder.epochs must be >= 1; got 0"),
    # what one value cannot say alone
    (["train.eval_seed=12345"], "train.eval_seed (12345) must differ from evaluation.seed"),
    (["train.prefill.policy=random"], "train.prefill.demo_scenes needs a demonstrator: use "
                                      "train.prefill.policy=scripted or train.prefill.demo_scenes=0"),
    (["train.prefill.policy=random", "train.prefill.demo_scenes=0", "algo.agent.bc_weight=1"],
     "algo.agent.bc_weight=1.0 imitates demonstrations, and train.prefill.policy=random records none"),
    (["train.prefill.demo_scenes=9"], "train.prefill.demo_scenes must be in [0, train.env_batch_size=8]; got 9"),
    (["algo.agent.context_length=151"], "algo.agent.context_length must be <= env.max_steps=150"),
]


@pytest.mark.parametrize("overrides, message", BAD, ids=[" ".join(o) for o, _ in BAD])
def test_a_bad_value_names_the_key_what_is_valid_and_what_it_got(overrides, message):
    found = problems(overrides)
    assert len(found) == 1 and found[0].startswith(message), found


BAD_3D = [  # (overrides of configs/balance3d.yaml, the one problem reported)
    (["algo.task_representation=true"], "algo.task_representation orders the scooping tasks' good balls first; "
                                        "Balance3D has no such labels: set algo.task_representation=false"),
    (["buffer=her"], "buffer.her relabels the scooping tasks' ball labels; for Balance3D use buffer=trajectory"),
    (["encoder.mirror=true"], "encoder.mirror flips 2D fields left to right; set encoder.mirror=false for Balance3D"),
    (["env.obs_grid=[20,12]"], "env.obs_grid must be 3 ints >= 2 for Balance3D (default [20, 12, 8]); got [20, 12]"),
    (["env.residual={scale: 0.1}"], "env.residual is an option of the 2D benchmarks, not of Balance3D"),
    (["+env.options.keep_steps=5"], "env.options has unknown options ['keep_steps'] for Balance3D; valid: ['cuboid', "),
    (["+evaluation.options.melodies=[twinkle]"], "evaluation.options has unknown options ['melodies'] for Balance3D"),
    (["env.distribution.resolutions=[81]"], "env.distribution is invalid: "),
    (["evaluation.transfer=[{solvers: [sph]}]"], "evaluation.transfer[0] is not a valid distribution override: "
                                                 "unknown 3D simulator-distribution keys ['solvers']"),
]


@pytest.mark.parametrize("overrides, message", BAD_3D, ids=[" ".join(o) for o, _ in BAD_3D])
def test_a_bad_3d_value_is_named_before_anything_is_built(overrides, message):
    found = problems(overrides, config_name="balance3d")
    assert len(found) == 1 and found[0].startswith(message), found


def test_the_3d_encoder_pretraining_refuses_mirroring():
    found = problems(["env=balance3d", "encoder.mirror=true"], config_name="pretrain_encoder",
                     schema=PretrainEncoderConfig)
    assert found == ["encoder.mirror flips 2D fields left to right; set encoder.mirror=false for Balance3D"]


def test_an_unknown_key_in_an_experiment_preset_is_named(tmp_path):
    """A preset is merged into the whole config (``@package _global_``), so a typo there would add a key silently."""
    configs = shutil.copytree(CONFIGS, tmp_path / "configs")
    (configs / "experiment" / "typo.yaml").write_text("# @package _global_\ntrain:\n  totl_frames: 100\nlearning_rate: 1\n")
    found = problems(["experiment=typo"], config_dir=configs)
    assert found[0].startswith("the config has unknown keys ['learning_rate']; valid keys: ['algo', 'buffer', ")
    assert found[1].startswith("train has unknown keys ['totl_frames']")


def test_every_problem_is_reported_at_once():
    found = problems(["algo.agent.lr=-1", "train.num_trajectories=-4", "collector.kind=threads", "video.size=8"])
    assert len(found) == 4
    cfg = compose("scoop", ["algo.agent.lr=-1", "video.size=8"])
    with pytest.raises(ValueError, match=re.escape("2 config problems:\n  - algo.agent.lr must be > 0; got -1")):
        parse(TrainRecipeConfig, cfg)


def test_a_missing_required_value_is_named():
    plain = as_plain(parse(TrainRecipeConfig, compose("scoop")))
    del plain["train"]["total_frames"]
    with pytest.raises(ConfigError, match=re.escape("train needs a 'total_frames' (an int >= 1)")):
        parse(TrainRecipeConfig, plain)
    found = problems([], config_name="render", schema=RenderConfig)  # checkpoint: ??? (omegaconf's mandatory value)
    assert found == ["the config needs a 'checkpoint' (a string)"]


@pytest.mark.parametrize("config_name", ["scoop", "targeted_scoop"])
@pytest.mark.parametrize("experiment", [None, "demo", "tiny", "sac_random", "sac_fixed", "no_her", "no_task_repr"])
def test_every_preset_is_valid_and_survives_a_round_trip(config_name, experiment):
    cfg = parse(TrainRecipeConfig, compose(config_name, [f"experiment={experiment}"] if experiment else []))
    assert parse(TrainRecipeConfig, as_plain(cfg)) == cfg  # what a checkpoint stores parses back to the same config
    assert cfg.env.name == ("TargetedScoop2D" if config_name == "targeted_scoop" else "Scoop2D")


def test_the_parsed_config_is_typed():
    cfg = parse(TrainRecipeConfig, compose("scoop", ["experiment=tiny"]))
    assert cfg.env.obs_grid == (16, 16) and cfg.algo.agent.actor_cells == (32, 32)
    assert isinstance(cfg.algo.agent.lr, float) and cfg.train.total_frames == 160
    assert cfg.env.residual.choose_target is True and cfg.env.residual.scale == 0.01
    # a null option is the library's default: left out of the plain form the factories read
    assert "obs_keys" not in as_plain(cfg)["algo"]["agent"] and "residual" not in as_plain(
        parse(TrainRecipeConfig, compose("scoop", ["env.residual=null"])))["env"]


def test_the_other_recipes_configs_are_checked(tmp_path):
    ckpt = tmp_path / "checkpoint.pt"
    ckpt.write_bytes(b"")
    assert parse(EvaluateConfig, compose("evaluate")).settings == ("train", "res512", "sph")
    assert problems(["scripted=false"], "evaluate", EvaluateConfig) == [
        "nothing to evaluate: give checkpoints={label: path} and/or scripted=true"]
    assert problems(["settings=[train,res256]"], "evaluate", EvaluateConfig) == [
        "settings names unknown settings ['res256']; defined in setting_overrides: "
        "['bad10', 'bad4', 'bad6', 'bad8', 'res512', 'sph', 'sph_paper', 'train']"]
    assert problems([f"checkpoints=[{tmp_path / 'gone.pt'}]"], "evaluate", EvaluateConfig) == [
        f"checkpoints.{tmp_path.name} must name an existing checkpoint file; got '{tmp_path / 'gone.pt'}'"]
    listed = parse(EvaluateConfig, compose("evaluate", [f"checkpoints=[{ckpt}]"]))
    assert listed.labelled_checkpoints() == {tmp_path.name: str(ckpt)}  # a list is labelled by run folder
    assert problems(["+setting_overrides.big={resolutions: [4096]}", "settings=[big]"], "evaluate", EvaluateConfig)[0] \
        .startswith("setting_overrides.big is not a valid setting: resolutions must be ints")
    assert problems(["+setting_overrides.odd={env: {spoon: 2}}", "settings=[odd]"], "evaluate", EvaluateConfig) == [
        "setting_overrides.odd is not a valid setting: its env overrides ['spoon'] are not ball counts "
        "('num_bad', 'num_good', 'num_balls')"]
    assert problems(["+setting_overrides.odd={env: {num_bad: -1}}", "settings=[odd]"], "evaluate",
                    EvaluateConfig) == ["setting_overrides.odd is not a valid setting: env.num_bad must be an int "
                                        ">= 0; got -1"]
    assert parse(RenderConfig, compose("render", [f"checkpoint={ckpt}"])).resolution == 512
    assert problems([f"checkpoint={ckpt}", "resolution=8"], "render", RenderConfig)[0].startswith(
        "resolution=8, solver='mpm': resolutions must be ints in [32, 1024]")
    assert parse(PretrainEncoderConfig, compose("pretrain_encoder")).encoder.num_fields == 24000
    assert problems(["encoder.num_fields=0"], "pretrain_encoder", PretrainEncoderConfig) == [
        "encoder.num_fields must be >= 1; got 0"]
    assert problems(["encoder.negative_slope=2"], "pretrain_encoder", PretrainEncoderConfig) == [
        "encoder.negative_slope must be in [0, 1]; got 2"]
    assert problems(["encoder.lr_milestones=[0.9,0.5]"], "pretrain_encoder", PretrainEncoderConfig) == [
        "encoder.lr_milestones must be increasing; got [0.9, 0.5]"]
    assert problems([], "compare", CompareConfig) == ["give the runs to compare as runs={label: run folder, ...}"]
    assert parse(CompareConfig, compose("compare", ["runs={a: x}"])).runs == {"a": "x"}


def test_compiling_the_updates_without_a_compiler_is_refused_at_the_door(monkeypatch):
    monkeypatch.setenv("CXX", "/nonexistent/c++")
    assert problems(["train.compile=true"]) == [
        "train.compile=true: torch.compile on the CPU needs a C++ compiler (/nonexistent/c++: not found on the PATH; "
        "install one, e.g. apt install g++), or set train.compile=false"]
    assert not parse(TrainRecipeConfig, compose("scoop", ["train.compile=false"])).train.compile
