"""TorchRL transforms of the method: task reordering (section 4.4.1) and velocity encoding (section 4.1)."""
from .task_reorder import DEFAULT_BALL_KEYS, TaskReorder, reorder_by_task, task_order
from .velocity_encoding import VelocityEncoding

__all__ = ["DEFAULT_BALL_KEYS", "TaskReorder", "VelocityEncoding", "reorder_by_task", "task_order"]
