"""Residual control: a zero residual is the base controller, the applied action is clip(base + scale * a)."""
import pytest
import torch
from tensordict.nn import TensorDictModule
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

import torchrl_fluid
from torchrl_fluid.envs import ScriptedScoopPolicy
from torchrl_fluid.modules import VelocityAEConfig, VelocityAutoencoder, save_autoencoder
from torchrl_fluid.training import make_behaviour_policy, make_scripted_policy, make_training_env
from torchrl_fluid.training.factories import uses_residual
from torchrl_fluid.transforms import ResidualAction

SMALL = dict(distribution={"resolutions": (64,)}, obs_grid=(16, 16))
STEPS = 30


def constant(value: float, batch: int = 2) -> TensorDictModule:
    """A policy that always outputs ``value`` on every action axis."""
    return TensorDictModule(lambda spoon: torch.full((spoon.shape[0], 3), value), in_keys=["spoon"],
                            out_keys=["action"])


@pytest.fixture(scope="module")
def scoop():
    """One Scoop2D env of 2 scenes for the rollouts below; each reseeds it first (same simulators, same start)."""
    return torchrl_fluid.make_env("Scoop2D", batch_size=2, seed=3, **SMALL)


@pytest.fixture(scope="module")
def scripted(scoop):
    """The scripted controller's own rollout from seed 3: what a zero residual must reproduce."""
    scoop.set_seed(3)
    return scoop.rollout(STEPS, ScriptedScoopPolicy.from_env(scoop), break_when_any_done=False)


def residual_env(base, seed: int = 3, base_policy=None, **kwargs) -> TransformedEnv:
    """``base`` reseeded with ``seed`` under a ResidualAction over the scripted controller (or ``base_policy``)."""
    base.set_seed(seed)
    policy = ScriptedScoopPolicy.from_env(base) if base_policy is None else base_policy
    return TransformedEnv(base, ResidualAction(policy, **kwargs))


def test_zero_residual_is_the_base_controller_and_the_data_keeps_the_agents_action(scoop, scripted):
    env = residual_env(scoop, scale=0.3)
    residual = env.rollout(STEPS, constant(0.0), break_when_any_done=False)
    assert torch.equal(residual["action"], torch.zeros_like(residual["action"]))  # the agent's action is stored
    torch.testing.assert_close(residual["next", "applied_action"], scripted["action"])
    torch.testing.assert_close(residual["next", "spoon"], scripted["next", "spoon"])
    torch.testing.assert_close(residual["next", "balls"], scripted["next", "balls"])
    assert scripted["next", "spoon"][:, -1].sub(scripted["spoon"][:, 0]).abs().max() > 0.05  # the spoon moved


def test_applied_action_is_the_clipped_sum_and_changes_the_motion(scoop, scripted):
    env = residual_env(scoop, scale=0.5)
    shifted = env.rollout(STEPS, constant(1.0), break_when_any_done=False)
    first = shifted["next", "applied_action"][:, 0]  # same state at step 0, so the same base action
    torch.testing.assert_close(first, (scripted["action"][:, 0] + 0.5).clamp(-1, 1))
    assert shifted["next", "applied_action"].abs().max() <= 1.0
    assert not torch.allclose(shifted["next", "spoon"], scripted["next", "spoon"])


def test_specs_hold_the_applied_action(scoop):
    env = residual_env(scoop, seed=0, scale=0.3)
    check_env_specs(env)
    assert env.observation_spec["applied_action"] == env.action_spec
    assert uses_residual(env) and not uses_residual(scoop)  # a lone transform, not only a Compose


class Counting(ScriptedScoopPolicy):
    """The scripted controller, counting its calls."""

    calls = 0

    def forward(self, tensordict):
        self.calls += 1
        return super().forward(tensordict)


def test_the_base_action_is_observed_once_per_state_and_drives_the_step(scoop, scripted):
    counting = Counting.from_env(scoop)
    env = residual_env(scoop, base_policy=counting, scale=0.3)
    td = env.rollout(STEPS, constant(0.0), break_when_any_done=False)
    # what the agent sees at each state is what the scripted controller does there
    torch.testing.assert_close(td["base_action"], scripted["action"])
    torch.testing.assert_close(td["base_action"], td["next", "applied_action"])
    assert counting.calls == STEPS + 1  # the reset state and each next state, once: the inverse reuses it
    assert env.observation_spec["base_action"] == env.action_spec
    # a partial reset recomputes the reset scenes' base action and keeps the others'
    last = td[:, -1]["next"].clone()
    last["base_action"][1] = 0.123  # a marker: scene 1 goes on, so its stored action must survive
    out = env.reset(last.set("_reset", torch.tensor([[True], [False]])))
    assert torch.all(out["base_action"][1] == 0.123)
    assert int(out["step_count"][0]) == 0 and int(out["step_count"][1]) == STEPS
    # off: nothing observed, the base is called in the inverse pass on each step's state
    counting = Counting.from_env(scoop)
    env = residual_env(scoop, base_policy=counting, scale=0.3, base_key=None)
    td = env.rollout(STEPS, constant(0.0), break_when_any_done=False)
    assert "base_action" not in td.keys() and counting.calls == STEPS
    torch.testing.assert_close(td["next", "applied_action"], scripted["action"])


def test_bad_scale_and_missing_action_are_named(scoop):
    for scale in (0.0, -0.2, float("nan")):
        with pytest.raises(ValueError, match="residual scale must be > 0"):
            ResidualAction(ScriptedScoopPolicy.from_env(scoop), scale=scale)
    env = residual_env(scoop, seed=0, scale=0.3)
    td = env.reset()
    with pytest.raises(KeyError, match="needs the agent's 'action'"):
        env.transform.inv(td)


@pytest.fixture
def encoder(tmp_path):
    return save_autoencoder(VelocityAutoencoder(VelocityAEConfig.table3((16, 16))), tmp_path / "ae.pt")


def test_env_config_builds_the_residual_and_the_baselines_refuse_it(encoder):
    cfg = {"name": "Scoop2D", "obs_grid": [16, 16], "distribution": {"resolutions": [64]},
           "residual": {"base": "scripted", "scale": 0.3}}
    env = make_training_env(cfg, 2, 0, encoder)
    assert uses_residual(env) and isinstance(env.transform[-1], ResidualAction)
    assert env.transform[-1].scale == 0.3
    with pytest.raises(ValueError, match="scripted baseline needs an env without env.residual"):
        make_scripted_policy(env)
    # on the residual env the demonstrator is the zero residual (the scripted controller itself)
    behaviour, _ = make_behaviour_policy({"policy": "scripted", "iterations": 1, "noise": 0.0}, env, constant(0.5),
                                         300)
    td = env.rollout(3, behaviour, break_when_any_done=False)
    assert torch.equal(td["action"], torch.zeros_like(td["action"])) and bool(td["demonstration"].all())
    # the baseline's env without the residual, wrapping the residual env's own benchmark env (as the train
    # recipe's scripted baseline does): the same simulators, reseeded to the same start
    plain = make_training_env({**cfg, "residual": None}, 2, 0, encoder, base_env=env.base_env)
    assert not uses_residual(plain) and plain.base_env is env.base_env
    plain.set_seed(0)
    shown = plain.rollout(3, make_scripted_policy(plain), break_when_any_done=False)
    torch.testing.assert_close(td["next", "applied_action"], shown["action"])
    for kwargs, message in (({"base_env": env}, "not a TransformedEnv"),
                            ({"batch_size": 3}, r"batch size \(2,\); asked for 3"),
                            ({"name": "TargetedScoop2D"}, "is a Scoop2D; the config's env is TargetedScoop2D"),
                            ({"simulator_set": 4}, "apply to a new env only"),
                            ({"obs_grid": [8, 8]}, "another obs_grid than the config's"),
                            ({"distribution": {"resolutions": [80]}}, "another distribution than the config's")):
        b = kwargs.pop("batch_size", 2)
        cfg_ = {**cfg, "residual": None, **{k: kwargs.pop(k) for k in ("name", "obs_grid", "distribution")
                                            if k in kwargs}}
        with pytest.raises(ValueError, match=message):
            make_training_env(cfg_, b, 0, encoder, **{"base_env": env.base_env, **kwargs})
    assert env.transform[-1].base_key is None and "base_action" not in env.observation_spec.keys()
    from torchrl_fluid.training import make_agent

    small = {"agent": {"actor_cells": [8], "critic_cells": [8], "encoder_cells": [8]}}
    blind = make_agent(small, env).actor.in_keys
    env.close()  # the env below takes its simulators instead of compiling its own
    seen = make_training_env({**cfg, "residual": {**cfg["residual"], "observe_base": True}}, 2, 0, encoder)
    assert seen.transform[-1].base_key == "base_action"
    agent = make_agent(small, seen)
    seen.close()
    assert "base_action" in agent.actor.in_keys and "base_action" not in blind
    for bad, message in (({"base": "pid", "scale": 0.3}, "must be one of"), ({"base": "scripted"}, "needs a 'scale'"),
                         ({"scale": 0.3, "gain": 2}, "unknown keys")):
        with pytest.raises(ValueError, match=message):
            make_training_env({**cfg, "residual": bad}, 2, 0, encoder)


def test_an_untrained_zero_mean_agent_on_the_residual_env_is_the_scripted_controller(encoder):
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from torchrl_fluid.training import make_agent

    cfg = {"name": "Scoop2D", "obs_grid": [16, 16], "distribution": {"resolutions": [64]},
           "residual": {"base": "scripted", "scale": 0.3, "observe_base": True}}
    small = {"actor_cells": [8], "critic_cells": [8], "encoder_cells": [8], "latent_dim": 4, "context_length": 4}
    env = make_training_env(cfg, 2, 0, encoder)
    agent = make_agent({"agent": {**small, "zero_mean_init": True}}, env)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        acted = env.rollout(STEPS, agent.policy(), break_when_any_done=False)
    env.close()  # each env below takes the closed one's simulators instead of compiling its own
    plain = make_training_env({**cfg, "residual": None}, 2, 0, encoder)
    assert not uses_residual(plain)
    shown = plain.rollout(STEPS, make_scripted_policy(plain), break_when_any_done=False)
    plain.close()
    torch.testing.assert_close(acted["next", "applied_action"], shown["action"])
    torch.testing.assert_close(acted["next", "spoon"], shown["next", "spoon"])
    # the default initialisation already corrects the scripted controller before any training
    env = make_training_env(cfg, 2, 0, encoder)
    agent = make_agent({"agent": small}, env)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
        moved = env.rollout(STEPS, agent.policy(), break_when_any_done=False)
    assert not torch.allclose(moved["next", "applied_action"], shown["action"])


def four(correction: float, choice: float) -> TensorDictModule:
    """A policy for a ``choice_key`` env: ``correction`` on the 3 axes, then ``choice``."""
    return TensorDictModule(lambda spoon: torch.tensor([correction] * 3 + [choice]).expand(spoon.shape[0], 4),
                            in_keys=["spoon"], out_keys=["action"])


def test_a_choice_component_picks_the_scripted_target_and_is_not_added_to_the_action():
    plain = torchrl_fluid.make_env("Scoop2D", batch_size=4, seed=5, **SMALL)
    scripted = plain.rollout(4, ScriptedScoopPolicy.from_env(plain), break_when_any_done=False)
    scripted_alone = scripted_targets(plain, seed=5)
    plain.close()  # the env below takes its simulators instead of compiling its own
    base = torchrl_fluid.make_env("Scoop2D", batch_size=4, seed=5, **SMALL)
    residual = ResidualAction(ScriptedScoopPolicy.from_env(base), scale=0.3, choice_key="target_choice")
    env = TransformedEnv(base, residual)
    check_env_specs(env)
    assert env.action_spec.shape[-1] == 4 and env.observation_spec["applied_action"].shape[-1] == 3
    # choice 0: the scripted controller's own target, step for step
    env.set_seed(5)  # check_env_specs ran episodes
    same = env.rollout(4, four(0.0, 0.0), break_when_any_done=False)
    torch.testing.assert_close(same["next", "applied_action"], scripted["action"])
    # choice 0.6 (rank 2): from the second step on it goes for the third-nearest floating ball
    env.set_seed(5)
    td = env.reset()
    start_x = td["spoon"][:, 0].clone()
    ranked = env.rollout(2, four(0.0, 0.6), tensordict=td, auto_reset=False, break_when_any_done=False)
    balls, radius = td["balls"], td["sim_params", "ball_radius"]
    floating = balls[..., 1] + radius > td["sim_params", "pool_box"][:, 3:4] - 0.02
    controller = residual.base.controller
    for b in range(4):
        order = [int(i) for i in (balls[b, :, 0] - start_x[b]).abs().argsort() if floating[b, i]]
        assert int(controller.target[b]) == order[min(2, len(order) - 1)], f"scene {b}"
    assert (controller.target != scripted_alone).any(), "some scene should change target"
    torch.testing.assert_close(ranked["next", "applied_action"][:, 0], scripted["action"][:, 0])  # not yet applied
    with pytest.raises(ValueError, match="4 components"):  # the agent's action must carry the choice
        env.step(env.reset().set("action", torch.zeros(4, 3)))


def scripted_targets(env, seed: int) -> torch.Tensor:
    """The targets the scripted controller alone picks on ``env``'s first state after seeding."""
    env.set_seed(seed)
    policy = ScriptedScoopPolicy.from_env(env)
    policy(env.reset())
    return policy.controller.target.clone()


@pytest.fixture(scope="module")
def targeted_base():
    """One TargetedScoop2D env for the choice-mode rollouts (each reseeds it: same simulators, same start)."""
    return torchrl_fluid.make_env("TargetedScoop2D", batch_size=2, seed=11, num_bad=4, **SMALL)


def _targeted_rollout(base, choice_mode: str, task: torch.Tensor, choice: float, steps: int = 12):
    base.set_seed(11)
    base.set_task(task)
    env = TransformedEnv(base, ResidualAction(ScriptedScoopPolicy.from_env(base, choice_mode=choice_mode), scale=0.3,
                                              choice_key="target_choice"))
    return env.rollout(steps, four(0.2, choice), break_when_any_done=False)


def test_the_position_choice_is_blind_to_the_task_so_a_relabelled_trajectory_is_what_the_env_gives(targeted_base):
    # HER keeps a trajectory's actions and swaps its task; that is exact only if the same actions
    # under the other task give the same motion: with the position choice they do
    first, other = torch.tensor([1.0, 1, 0, 0, 0, 0]), torch.tensor([0.0, 0, 0, 0, 1, 1])
    a = _targeted_rollout(targeted_base, "position", first, 0.3)
    b = _targeted_rollout(targeted_base, "position", other, 0.3)
    assert not torch.equal(a["task"], b["task"])
    torch.testing.assert_close(a["next", "applied_action"], b["next", "applied_action"])
    torch.testing.assert_close(a["next", "spoon"], b["next", "spoon"])
    torch.testing.assert_close(a["next", "balls"], b["next", "balls"])
    # the aim point decides the motion: another aim moves the spoon elsewhere
    c = _targeted_rollout(targeted_base, "position", first, -0.8)
    assert (c["next", "spoon"][:, -1, 0] - a["next", "spoon"][:, -1, 0]).abs().max() > 0.02
    # the rank choice aims at the good balls, so the same actions move the spoon differently under another task
    ranked_a = _targeted_rollout(targeted_base, "rank", first, 0.3)
    ranked_b = _targeted_rollout(targeted_base, "rank", other, 0.3)
    assert not torch.allclose(ranked_a["next", "applied_action"], ranked_b["next", "applied_action"])


def test_env_config_reads_the_choice_mode(encoder):
    cfg = {"name": "TargetedScoop2D", "obs_grid": [16, 16], "distribution": {"resolutions": [64]},
           "residual": {"base": "scripted", "scale": 0.01, "choose_target": "position"}}
    env = make_training_env(cfg, 2, 0, encoder)
    residual = env.transform[-1]
    assert residual.choice_key == "target_choice" and residual.base.choice_mode == "position"
    assert make_training_env({**cfg, "residual": {**cfg["residual"], "choose_target": True}}, 2, 0,
                             encoder).transform[-1].base.choice_mode == "rank"
    with pytest.raises(ValueError, match="choose_target must be true, false, or one of"):
        make_training_env({**cfg, "residual": {**cfg["residual"], "choose_target": "nearest"}}, 2, 0, encoder)
    with pytest.raises(ValueError, match="choice_mode must be one of"):
        ScriptedScoopPolicy(2, ((-1, -1, -1), (1, 1, 1)), choice_mode="nearest")
