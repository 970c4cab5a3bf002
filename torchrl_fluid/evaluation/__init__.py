"""The paper's evaluation protocol and what is computed from it.

* :mod:`.protocol`: :func:`evaluate` (Tables 6 and 7: unseen simulators x trials) and
  :func:`protocol_resets`, the protocol's episodes without a step;
* :mod:`.statistics`: :class:`EvaluationResult` (per-episode scores, mean, spread over
  simulators, the ``results.json`` form) and the paired comparison of two methods on the same
  simulators (:func:`paired_difference`, :func:`paired_rows`);
* :mod:`.tables`: the Markdown tables of results and pairs;
* :mod:`.layouts`: what the protocol's TargetedScoop2D start layouts allow one scooping pass;
* :mod:`.recording`: one episode as a video (:func:`record_episode`).

It reads the benchmark envs of :mod:`torchrl_fluid.envs` through their public
interface and imports no RL library beyond tensordict.
"""
from .layouts import protocol_start_layouts, start_layouts, successes_by_layout, targeted_layout_statistics
from .protocol import evaluate, protocol_resets
from .recording import record_episode
from .statistics import EvaluationResult, can_pair, paired_difference, paired_rows, without_episodes
from .tables import comparison_table, paired_table, results_markdown, simulator_table

__all__ = [
    "EvaluationResult", "can_pair", "comparison_table", "evaluate", "paired_difference", "paired_rows",
    "paired_table", "protocol_resets", "protocol_start_layouts", "record_episode", "results_markdown",
    "simulator_table", "start_layouts", "successes_by_layout", "targeted_layout_statistics", "without_episodes",
]
