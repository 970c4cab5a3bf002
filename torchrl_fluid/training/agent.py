"""Build the z-conditioned SAC agent of the paper (Table 5) from a config: networks and loss.

``make_meta_sac(config, observation_spec, action_spec)`` returns a
:class:`MetaSACAgent` holding the actor pi(a | s, g, z), the double Q network
Q(s, a, g, z), the value network V(s, g, z) (Table 5: 3 x 300 ReLU each), the
parameter encoder q(z | s, a, s') (3 x 200) and the
:class:`~torchrl_fluid.objectives.ContextSACLoss` over TorchRL's SACLoss v1.
With ``use_context=False`` the same factory builds plain SAC (no z anywhere),
the baseline of the transfer experiments. What trains it (the optimiser, the
soft target update, the update step) is :mod:`torchrl_fluid.training.updates`,
as in a TorchRL script: loss module here, optimiser beside it.

The config is a dataclass; :meth:`MetaSACConfig.from_dict` accepts a plain
mapping (e.g. an omegaconf ``DictConfig`` turned into a container).
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, fields

import torch
from tensordict.nn import NormalParamExtractor, TensorDictModule, TensorDictSequential
from torch import nn
from torchrl.modules import ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.objectives import SACLoss

from ..modules.adaptation import AdaptivePolicy
from ..modules.context_encoder import ContextEncoder
from ..modules.mlp import KeyedMLP, event_shapes_from_spec
from ..objectives import ContextSACLoss

DEFAULT_OBS_KEYS = ("velocity_features", "spoon", "balls", "task")


@dataclass
class MetaSACConfig:
    """Hyper-parameters of the agent (defaults: the paper's where it gives them).

    Attributes:
        obs_keys: observation entries the actor and critics read (s-bar and g;
            after the task reordering the task entry is constant and may be dropped).
        context_keys: entries of a tuple's s and s' for the parameter encoder
            (default: ``obs_keys``).
        use_context: build the parameter encoder and feed z (False: plain SAC).
        latent_dim: size of z (paper: 20).
        context_length: T, the first tuples of each trajectory that feed q(z | b).
        actor_cells, critic_cells, encoder_cells: hidden widths (Table 5).
        kl_weight: beta of equation (7).
        gamma, tau: discount and soft target update rate.
        lr, encoder_lr: Adam learning rates (actor/critics, encoder; used by
            :func:`~torchrl_fluid.training.updates.make_optimizer`).
        alpha_init: initial entropy temperature (learned).
        bc_weight: weight of the Q-filtered behaviour cloning of demonstrated
            transitions (:class:`ContextSACLoss`); 0 (the paper) turns it off.
        bc_filter: keep only the demonstrations the critic rates above the
            actor's action (the Q-filter); False imitates them all.
        zero_mean_init: start the actor's Gaussian mean at 0 for every input
            (the mean half of its last layer is zeroed), so the untrained
            deterministic action is 0. Under a residual action
            (:class:`~torchrl_fluid.transforms.ResidualAction`) the untrained
            controller is then exactly the base controller, as residual RL
            prescribes (Johannink et al. 2019); the exploration noise is unchanged.
        actor_delay: updates that train only the critic (Q, V and the
            encoder) before the actor and alpha move (a critic warm-up, 0:
            none). With a good start (a residual on a scripted controller and
            ``zero_mean_init``) the actor's first steps then follow a critic
            fitted to the replayed episodes instead of a random one, which
            otherwise moves it away from the start before anything is known.
        z_key, action_key: tensordict keys.
    """

    obs_keys: Sequence = DEFAULT_OBS_KEYS
    context_keys: Sequence | None = None
    use_context: bool = True
    latent_dim: int = 20
    context_length: int = 8
    actor_cells: Sequence[int] = (300, 300, 300)
    critic_cells: Sequence[int] = (300, 300, 300)
    encoder_cells: Sequence[int] = (200, 200, 200)
    kl_weight: float = 0.1
    gamma: float = 0.99
    tau: float = 0.005
    lr: float = 3e-4
    encoder_lr: float = 3e-4
    alpha_init: float = 1.0
    bc_weight: float = 0.0
    bc_filter: bool = True
    zero_mean_init: bool = False
    actor_delay: int = 0
    z_key: str = "z"
    action_key: str = "action"

    @classmethod
    def from_dict(cls, cfg: Mapping) -> "MetaSACConfig":
        """Build from a mapping, rejecting unknown keys (they are typos, not options)."""
        names = {f.name for f in fields(cls)}
        unknown = set(cfg) - names
        if unknown:
            raise ValueError(f"unknown MetaSACConfig keys {sorted(unknown)}; valid keys: {sorted(names)}")
        kw = {}
        for k, v in cfg.items():
            kw[k] = tuple(_keyify(x) for x in v) if k in ("obs_keys", "context_keys") and v is not None else v
        return cls(**kw)

    def __post_init__(self):
        if isinstance(self.actor_delay, bool) or not isinstance(self.actor_delay, int) or self.actor_delay < 0:
            raise ValueError(f"actor_delay must be an int >= 0 (updates before the actor moves); got {self.actor_delay!r}")

    def to_dict(self) -> dict:
        return asdict(self)


def _keyify(k):
    return tuple(k) if isinstance(k, (list, tuple)) else k


class MetaSACAgent(nn.Module):
    """The networks and the loss of one agent (what a checkpoint's ``"agent"`` holds).

    Attributes:
        actor: ProbabilisticActor pi(a | obs, z) (TanhNormal within the action bounds).
        qvalue, value: the critic's networks (SACLoss copies Q into 2 nets).
        context_encoder: the parameter encoder, or None for plain SAC.
        loss_module: :class:`~torchrl_fluid.objectives.ContextSACLoss`.
        num_updates: a 0-d buffer counting the gradient steps the agent has had
            (:class:`~torchrl_fluid.training.updates.MetaSACUpdater` counts them; saved with the
            agent, so a resumed run keeps its place in ``config.actor_delay``).
    """

    def __init__(self, config, actor, qvalue, value, context_encoder, loss_module):
        super().__init__()
        self.config = config
        self.actor = actor
        self.qvalue = qvalue
        self.value = value
        self.context_encoder = context_encoder
        self.loss_module = loss_module
        self.register_buffer("num_updates", torch.zeros((), dtype=torch.int64))

    @property
    def transient_keys(self) -> tuple:
        """Entries the acting policy writes besides the action (z and the Gaussian's parameters):
        pass them as ``TrajectoryReplayBuffer(exclude_keys=...)``."""
        return (self.config.z_key, "loc", "scale", "_actor_param")

    def policy(self, online: bool = True, sample_z: bool = False, reset_on_init: bool = True):
        """The acting policy: the actor itself for plain SAC, else an :class:`AdaptivePolicy`."""
        if self.context_encoder is None:
            return self.actor
        return AdaptivePolicy(self.actor, self.context_encoder, self.config.context_length, self.config.z_key,
                              online=online, sample_z=sample_z, reset_on_init=reset_on_init)

    def load_state_dict(self, state_dict, strict: bool = True, assign: bool = False):
        """Load a saved agent; SACLoss registers its target-entropy buffer lazily, so make it exist first.

        An agent saved before the update counter existed loads with the counter at 0.
        """
        _ = self.loss_module.sac_loss.target_entropy
        if "num_updates" not in state_dict:
            state_dict = {**state_dict, "num_updates": torch.zeros((), dtype=torch.int64)}
        return super().load_state_dict(state_dict, strict=strict, assign=assign)


def make_meta_sac(config: MetaSACConfig | Mapping | None, observation_spec, action_spec) -> MetaSACAgent:
    """Build a :class:`MetaSACAgent` for an env's specs.

    Args:
        config: a :class:`MetaSACConfig` or a mapping of its fields.
        observation_spec: the env's ``observation_spec`` (Composite); every
            ``obs_keys`` / ``context_keys`` entry must be in it, else a ValueError
            names the missing key.
        action_spec: the env's (Bounded) action spec (``env.action_spec``, or
            ``env.full_action_spec[action_key]``).
    """
    if config is None:
        config = MetaSACConfig()
    elif isinstance(config, Mapping):
        config = MetaSACConfig.from_dict(config)
    cfg = config
    obs_keys = [_keyify(k) for k in cfg.obs_keys]
    if not obs_keys:
        raise ValueError("obs_keys must name at least one observation entry")
    if cfg.z_key in obs_keys:
        raise ValueError(f"z_key {cfg.z_key!r} must not be an observation key")
    batch_ndim = len(observation_spec.shape)
    obs_shapes = event_shapes_from_spec(observation_spec, obs_keys, batch_ndim, "actor/critic")
    act_shape = tuple(action_spec.shape[batch_ndim:])
    if len(act_shape) != 1:
        raise ValueError(f"the action must be a vector; its event shape is {act_shape}")
    act_dim = act_shape[0]
    low = action_spec.space.low.reshape(-1, act_dim)[0]
    high = action_spec.space.high.reshape(-1, act_dim)[0]

    z_shape = {cfg.z_key: (cfg.latent_dim,)} if cfg.use_context else {}
    state_shapes = {**obs_shapes, **z_shape}
    state_keys = list(state_shapes)

    actor_mlp = KeyedMLP(state_shapes, 2 * act_dim, cfg.actor_cells)
    if cfg.zero_mean_init:
        last = actor_mlp.net[-1]  # NormalParamExtractor reads its first act_dim outputs as the mean
        with torch.no_grad():
            last.weight[:act_dim].zero_()
            last.bias[:act_dim].zero_()
    actor_net = TensorDictSequential(
        TensorDictModule(actor_mlp, in_keys=state_keys, out_keys=["_actor_param"]),
        TensorDictModule(NormalParamExtractor(), in_keys=["_actor_param"], out_keys=["loc", "scale"]),
    )
    actor = ProbabilisticActor(
        actor_net, in_keys=["loc", "scale"], out_keys=[cfg.action_key], distribution_class=TanhNormal,
        distribution_kwargs={"low": low, "high": high}, return_log_prob=False,
    )
    q_shapes = {**obs_shapes, cfg.action_key: act_shape, **z_shape}
    qvalue = ValueOperator(KeyedMLP(q_shapes, 1, cfg.critic_cells), in_keys=list(q_shapes),
                           out_keys=["state_action_value"])
    value = ValueOperator(KeyedMLP(state_shapes, 1, cfg.critic_cells), in_keys=state_keys, out_keys=["state_value"])

    encoder = None
    if cfg.use_context:
        ctx_keys = obs_keys if cfg.context_keys is None else [_keyify(k) for k in cfg.context_keys]
        ctx_shapes = event_shapes_from_spec(observation_spec, ctx_keys, batch_ndim, "context encoder")
        encoder = ContextEncoder(ctx_shapes, act_shape, cfg.latent_dim, cfg.encoder_cells, cfg.action_key)

    sac = SACLoss(actor, qvalue, value, num_qvalue_nets=2, alpha_init=cfg.alpha_init, loss_function="l2",
                  target_entropy=-float(act_dim))
    sac.set_keys(action=cfg.action_key)
    sac.make_value_estimator(gamma=cfg.gamma)
    loss = ContextSACLoss(sac, encoder, cfg.kl_weight, bc_weight=cfg.bc_weight, bc_filter=cfg.bc_filter)
    loss.set_keys(z=cfg.z_key)
    return MetaSACAgent(cfg, actor, qvalue, value, encoder, loss)
