"""TorchRL environments on the simulators of :mod:`torchrl_fluid.sim`."""
