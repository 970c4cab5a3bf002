"""torchrl_fluid: control of fluid-directed solid objects with (meta-)RL.

``import torchrl_fluid`` stays light: it registers the gymnasium ids and
exposes :func:`make_env`; the simulators (Taichi) and envs (TorchRL) load on
first use.
"""
__version__ = "0.1.0"

#: The gymnasium ids of the benchmarks (all registered at import); GYM_IDS_2D, GYM_IDS_3D by dimension.
GYM_IDS_2D = {"Scoop2D": "torchrl_fluid/Scoop2D-v0", "TargetedScoop2D": "torchrl_fluid/TargetedScoop2D-v0"}
GYM_IDS_3D = {
    "Balance3D": "torchrl_fluid/Balance3D-v0",
    "Juggle3D": "torchrl_fluid/Juggle3D-v0",
    "MusicPlayer3D": "torchrl_fluid/MusicPlayer3D-v0",
}
GYM_IDS = {**GYM_IDS_2D, **GYM_IDS_3D}


def make_env(name: str, batch_size: int = 1, seed: int | None = None, **overrides):
    """Build a benchmark env by name (see :func:`torchrl_fluid.envs.registry.make_env`)."""
    from .envs.registry import make_env as _make_env

    return _make_env(name, batch_size=batch_size, seed=seed, **overrides)


def _register_gym_ids() -> None:
    try:
        import gymnasium
    except ImportError:  # gymnasium is a dependency; stay importable without it
        return
    for name, gym_id in GYM_IDS.items():
        if gym_id not in gymnasium.registry:
            gymnasium.register(id=gym_id, entry_point="torchrl_fluid.envs.gym:FluidGymEnv",
                               vector_entry_point="torchrl_fluid.envs.gym_vector:FluidVectorEnv", kwargs={"name": name})


_register_gym_ids()
