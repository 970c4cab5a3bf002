"""TorchRL transforms of the method: task reordering (section 4.4.1), velocity encoding (section 4.1),
and residual control over a base controller (a CPU-budget aid, not in the paper)."""
from .residual_action import ResidualAction
from .task_reorder import TaskReorder
from .velocity_encoding import VelocityEncoding

__all__ = ["ResidualAction", "TaskReorder", "VelocityEncoding"]
