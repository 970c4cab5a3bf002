"""torchrl_fluid: control of fluid-directed solid objects with (meta-)RL."""
__version__ = "0.1.0"
