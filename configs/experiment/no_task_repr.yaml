# @package _global_
# Figure 9 ablation: no task representation (balls keep their slots; the task vector is still observed).
variant: no_task_repr
algo:
  task_representation: false
