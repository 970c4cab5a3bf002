"""Every combination of the config groups composes (hydra's compose API) into a valid config, and the presets
mean what they say."""
from __future__ import annotations

import itertools
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from torchrl_fluid.envs import SimulatorDistribution
from torchrl_fluid.training import evaluation_env_config
from torchrl_fluid.training.config import TrainRecipeConfig, parse

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
GROUPS = ("env", "algo", "buffer", "collector", "logger", "encoder")


def options(group: str) -> list[str]:
    return sorted(p.stem for p in (CONFIGS / group).glob("*.yaml"))


#: the presets of the 3D configs (3D sizes, 3D simulator parameters) apart from those of the 2D ones
EXPERIMENTS_3D_ONLY = ["sac_fixed3d", "tiny3d"]
EXPERIMENTS = [None, *(x for x in options("experiment") if x not in EXPERIMENTS_3D_ONLY)]
EXPERIMENTS_3D = [None, "sac_random", "no_her", "no_task_repr", *EXPERIMENTS_3D_ONLY]
ENVS_2D = ["scoop2d", "targeted_scoop2d", "targeted_scoop2d_paper_density"]
CONFIGS_3D = {"balance3d": "Balance3D", "juggle3d": "Juggle3D", "music_player3d": "MusicPlayer3D"}


@pytest.fixture(scope="module", autouse=True)
def hydra_dir():
    with initialize_config_dir(config_dir=str(CONFIGS), version_base="1.3"):
        yield


def test_groups_exist():
    assert options("env") == sorted([*ENVS_2D, *CONFIGS_3D])
    assert options("benchmark3d") == sorted(["common3d", *CONFIGS_3D])
    assert options("algo") == ["meta_sac", "sac"]
    assert set(options("experiment")) >= {"demo", "tiny", "sac_random", "sac_fixed", "no_her", "no_task_repr"}
    assert set(options("collector")) == {"single", "multi", "ray"}


@pytest.mark.parametrize("config_name", ["scoop", "targeted_scoop"])
def test_every_combination_composes(config_name):
    """All env x algo x buffer x experiment combinations (the groups presets override), then each option of
    the leaf groups (collector, logger, encoder: no preset touches them, so they compose independently)."""
    core = list(itertools.product(ENVS_2D, options("algo"), options("buffer"), EXPERIMENTS))
    runs = [[f"env={e}", f"algo={a}", f"buffer={b}"] + ([f"experiment={x}"] if x else []) for e, a, b, x in core]
    runs += [[f"{g}={o}"] for g in ("collector", "logger", "encoder") for o in options(g)]
    for overrides in runs:
        cfg = compose(config_name=config_name, overrides=overrides)
        resolved = OmegaConf.to_container(cfg, resolve=True)  # every interpolation resolves
        parse(TrainRecipeConfig, cfg)  # every value is valid (a ConfigError lists any that is not)
        assert resolved["env"]["name"] in ("Scoop2D", "TargetedScoop2D")
        assert resolved["train"]["total_frames"] > 0
        for o in overrides:
            group, option = o.split("=")
            if group == "env":
                assert resolved["env"]["name"] == {"scoop2d": "Scoop2D", "targeted_scoop2d": "TargetedScoop2D",
                                                   "targeted_scoop2d_paper_density": "TargetedScoop2D"}[option]
    assert len(core) == 3 * 2 * 2 * len(EXPERIMENTS)


@pytest.mark.parametrize("config_name", sorted(CONFIGS_3D))
def test_every_3d_combination_composes(config_name):
    """Each 3D config with each algo and each preset that applies to it: its benchmark, Table 4's grid, no
    task representation, experiments last (over the benchmark's own sections)."""
    for algo, experiment in itertools.product(options("algo"), EXPERIMENTS_3D):
        overrides = [f"algo={algo}"] + ([f"experiment={experiment}"] if experiment else [])
        cfg = parse(TrainRecipeConfig, compose(config_name=config_name, overrides=overrides))
        assert cfg.env.name == CONFIGS_3D[config_name] and cfg.exp_name == config_name
        assert len(cfg.env.obs_grid) == 3 and not cfg.algo.task_representation and cfg.env.residual is None
        assert cfg.algo.use_context == (algo == "meta_sac")  # a command-line algo wins over a preset's
        if experiment == "tiny3d":  # the preset wins over the benchmark's own sizes
            assert cfg.env.distribution["resolutions"] == [40] and cfg.evaluation.transfer == ()
            assert cfg.train.total_frames == 160
        if experiment == "sac_fixed3d":
            assert cfg.env.distribution["resolutions"] == [80] and cfg.evaluation.ranges == "paper"


def test_balance3d_config_is_table8s_protocol():
    """Meta-RL on 80-120 cells, the SAC baseline on one simulator at 80, both tested at 80, 120 and 160
    without the cuboid's faces; juggling and music keep their own evaluation options."""
    meta = parse(TrainRecipeConfig, compose(config_name="balance3d"))
    sac = parse(TrainRecipeConfig, compose(config_name="balance3d", overrides=["experiment=sac_fixed3d"]))
    assert meta.env.distribution["resolutions"] == [80, 100, 120] and meta.env.options == {"cuboid_enabled": True}
    assert meta.evaluation.transfer == sac.evaluation.transfer == (
        {"resolutions": [80]}, {"resolutions": [120]}, {"resolutions": [160]})
    assert meta.evaluation.options == sac.evaluation.options == {"cuboid_enabled": False}
    assert sac.env.distribution["fixed"] and not sac.algo.use_context
    tested = evaluation_env_config(sac.env, sac.evaluation.ranges, sac.evaluation.options)
    assert tested["distribution"]["fixed"] == {} and tested["options"] == {"cuboid_enabled": False}
    music = parse(TrainRecipeConfig, compose(config_name="music_player3d"))
    assert music.evaluation.options == {"melodies": ["c_major_scale", "frere_jacques", "ode_to_joy", "twinkle"]}
    assert parse(TrainRecipeConfig, compose(config_name="juggle3d")).evaluation.options is None


@pytest.mark.parametrize("config_name", ["pretrain_encoder", "evaluate", "render"])
def test_other_recipes_compose(config_name):
    cfg = compose(config_name=config_name, overrides=["+checkpoint_dummy=1"] if config_name == "render" else [])
    assert cfg.taichi.arch == "cpu"


def test_compare_config_composes():
    cfg = compose(config_name="compare", overrides=["+runs={a: runs/x, b: runs/y}"])
    assert dict(cfg.runs) == {"a": "runs/x", "b": "runs/y"} and "eval/metric" in cfg.curves


def test_presets_change_what_they_name():
    base = compose(config_name="scoop")
    assert base.env.name == "Scoop2D" and base.algo.use_context and not base.buffer.her
    assert base.env.distribution.ranges is None  # the paper's ranges
    targeted = compose(config_name="targeted_scoop")
    assert targeted.env.name == "TargetedScoop2D" and targeted.env.num_bad == 4 and targeted.buffer.her
    # the targeted default is the literal density reading: one fluid/solid ratio per simulator
    assert targeted.env.distribution.density_per == "simulator"
    assert list(targeted.env.distribution.ranges.fluid_solid_density) == [0.8, 1.6]
    per_ball = compose(config_name="targeted_scoop", overrides=["env=targeted_scoop2d"])
    assert per_ball.env.distribution.density_per == "ball" and per_ball.env.distribution.ranges is None
    assert targeted.exp_name == "targeted_scoop"
    sac = compose(config_name="scoop", overrides=["experiment=sac_random"])
    assert not sac.algo.use_context and sac.variant == "sac_random"
    fixed = compose(config_name="scoop", overrides=["experiment=sac_fixed"])
    assert not fixed.algo.use_context and fixed.env.distribution.ranges is None  # fixed wins over the ranges
    assert fixed.env.distribution.fixed.gravity == 40.0 and fixed.evaluation.ranges == "paper"
    no_her = compose(config_name="targeted_scoop", overrides=["experiment=no_her"])
    assert not no_her.buffer.her and no_her.env.name == "TargetedScoop2D"
    paper = compose(config_name="targeted_scoop", overrides=["env=targeted_scoop2d_paper_density"])
    assert paper.env.name == "TargetedScoop2D" and paper.env.num_bad == 4 and paper.env.distribution.density_per == "simulator"
    assert list(paper.env.distribution.ranges.fluid_solid_density) == [0.8, 1.6]
    assert "density_ratio" not in paper.env.distribution.ranges and base.env.distribution.density_per == "ball"
    no_repr = compose(config_name="targeted_scoop", overrides=["experiment=no_task_repr"])
    assert not no_repr.algo.task_representation and no_repr.buffer.her
    tiny = compose(config_name="targeted_scoop", overrides=["experiment=tiny"])
    assert tiny.env.max_steps == 10 and tiny.env.name == "TargetedScoop2D"


def test_sac_fixed_preset_fixes_the_simulator_on_every_env_config():
    """experiment=sac_fixed trains on one simulator, also where the env config names its own ranges."""
    for name, env in (("scoop", "scoop2d"), ("targeted_scoop", "targeted_scoop2d_paper_density")):
        cfg = compose(config_name=name, overrides=[f"env={env}", "experiment=sac_fixed"])
        dist = SimulatorDistribution.from_config(OmegaConf.to_container(cfg.env.distribution))
        p, _ = dist.sample(32, 6, 6, generator=torch.Generator().manual_seed(1))
        for key in ("gravity", "stiffness", "density_ratio", "spoon_shape"):
            value = getattr(p, key)
            assert torch.equal(value, value[:1].expand_as(value)), (name, key)  # one simulator
        assert float(p.gravity[0]) == 40.0 and abs(float(p.density_ratio[0, 0]) - 0.9) < 1e-6


def test_sac_fixed_is_evaluated_on_the_env_configs_own_draw():
    """evaluation.ranges=paper unfixes the simulator and keeps the env's ranges and density draw."""
    for name, env, per in (("scoop", "scoop2d", "ball"), ("targeted_scoop", "targeted_scoop2d_paper_density", "simulator")):
        cfg = compose(config_name=name, overrides=[f"env={env}", "experiment=sac_fixed"])
        eval_cfg = evaluation_env_config(cfg.env, cfg.evaluation.ranges)
        dist_cfg = eval_cfg["distribution"]
        assert dist_cfg["fixed"] == {} and dist_cfg["density_per"] == per
        assert cfg.env.distribution.fixed.gravity == 40.0  # the training config is left as it was
        p, _ = SimulatorDistribution.from_config(dist_cfg).sample(64, 6, 6, generator=torch.Generator().manual_seed(3))
        assert float(p.gravity.min()) >= 10.0 and float(p.gravity.max()) <= 70.0 and float(p.gravity.std()) > 5.0
        ratio = p.density_ratio[:, :6]
        if per == "simulator":  # one ratio per scene, uniform in fluid/solid 0.8-1.6
            assert torch.equal(ratio, ratio[:, :1].expand_as(ratio))
            assert 0.8 - 1e-5 <= float((1 / ratio).min()) and float((1 / ratio).max()) <= 1.6 + 1e-5
        else:  # one per ball, ball/water 0.625-1.25
            assert float((ratio - ratio[:, :1]).abs().max()) > 0.1
            assert 0.625 - 1e-6 <= float(ratio.min()) and float(ratio.max()) <= 1.25 + 1e-6
    plain = OmegaConf.to_container(compose(config_name="scoop", overrides=["experiment=sac_fixed"]).env, resolve=True)
    train_cfg = evaluation_env_config(plain, "train")
    assert train_cfg["distribution"]["fixed"]["gravity"] == 40.0
    train_cfg["distribution"]["resolutions"] = [512]  # a change to the copy leaves the caller's config alone
    evaluation_env_config(plain, "paper")["distribution"]["ranges"] = {}
    assert plain["distribution"]["resolutions"] == [64] and plain["distribution"]["ranges"] is None
    assert plain["distribution"]["fixed"]["gravity"] == 40.0
    with pytest.raises(ValueError, match="evaluation.ranges must be one of"):
        evaluation_env_config(compose(config_name="scoop").env, "paper_ranges")


def test_unknown_option_is_a_clear_error():
    from hydra.errors import MissingConfigException

    with pytest.raises(MissingConfigException, match="algo"):
        compose(config_name="scoop", overrides=["algo=ppo"])


@pytest.mark.parametrize("config_name", ["scoop", "targeted_scoop"])
def test_paper_preset_is_the_papers_settings(config_name):
    cfg = compose(config_name=config_name, overrides=["experiment=paper"])
    parse(TrainRecipeConfig, cfg)
    env, train = cfg.env, cfg.train
    assert list(env.distribution.resolutions) == [128, 144, 160, 176, 192]  # Table 2: 128^2 ~ 192^2
    assert list(env.obs_grid) == [128, 128] and env.max_steps == 150 and env.residual is None
    assert cfg.encoder.num_fields == 80000  # section 5
    assert train.env_batch_size == 15 and train.updates_per_iteration == 2000  # Table 9
    assert train.simulator_set == 20  # appendix A
    assert train.prefill.policy == "random" and train.prefill.demo_scenes == 0
    agent = cfg.algo.agent
    assert list(agent.actor_cells) == [300] * 3 and list(agent.critic_cells) == [300] * 3  # Table 5
    assert list(agent.encoder_cells) == [200] * 3 and agent.bc_weight == 0.0
    assert cfg.taichi.arch == "cuda" and cfg.evaluation.protocol == "continual"
    assert [dict(t) for t in cfg.evaluation.transfer] == [{"resolutions": [512]}, {"solvers": ["sph"]}]
    assert cfg.env.name == {"scoop": "Scoop2D", "targeted_scoop": "TargetedScoop2D"}[config_name]
    # every value the paper gives is cited in the preset, every other one marked "not given"
    text = (CONFIGS / "experiment" / "paper.yaml").read_text()
    lines = [line for line in text.splitlines() if ":" in line and not line.lstrip().startswith("#")
             and not line.rstrip().endswith(":")]
    assert all("#" in line for line in lines), [line for line in lines if "#" not in line]
