"""The error a simulator raises when a scene blows up, and the MLS-MPM solvers' reason codes.

Every solver flags a diverging scene in a per-scene Taichi field with a
reason code (0 while alive) and freezes it; :func:`~.batching.raise_if_diverged`
turns the first flag into :class:`SimulationDiverged` unless the simulator was
built with ``on_divergence="flag"``.
"""

# The reason codes of the 2D and 3D MLS-MPM solvers (the SPH solver words codes 2 and 3 its own way).
DIVERGENCE_REASONS = {
    1: "non-finite particle state",
    2: "particle speed above dx/dt (a particle crossed a cell in one substep)",
    3: "particle volume ratio J fell below 0.05 (extreme compression)",
    4: "non-finite or runaway ball velocity",
}


class SimulationDiverged(RuntimeError):
    """A scene's state went non-finite or ran away; names the scene and its parameters."""

    def __init__(self, scene: int, reason: str, parameters: dict):
        self.scene = scene
        self.reason = reason
        self.parameters = parameters
        super().__init__(
            f"scene {scene} diverged: {reason}. Parameters: {parameters}. "
            "Lower the stiffness or gravity, raise the resolution, or build the simulator with a "
            "smaller cfl; with on_divergence='flag' the scene is frozen and flagged instead."
        )
