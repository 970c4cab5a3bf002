"""TorchRL transforms of the method: task reordering (section 4.4.1), velocity encoding (section 4.1),
and residual control over a base controller (a CPU-budget aid, not in the paper)."""
from .residual_action import ResidualAction
from .task_reorder import DEFAULT_BALL_KEYS, TaskReorder, reorder_by_task, task_order
from .velocity_encoding import VelocityEncoding

__all__ = ["DEFAULT_BALL_KEYS", "ResidualAction", "TaskReorder", "VelocityEncoding", "reorder_by_task", "task_order"]
