"""Compare finished runs: one Table 6/7-form table and overlaid training curves (Figure 9 form).

    python recipes/compare.py 'runs={meta-RL: runs/cpu/scoop/meta_sac, SAC: runs/cpu/scoop/sac_random}'
    python recipes/compare.py 'runs={...}' 'curves=[eval/metric]' "title='targeted scooping'" out=fig9.png

(hydra's override grammar needs the inner quotes around a title with spaces or parentheses.)

Reads each run folder's ``results.json`` (``recipes/train.py``'s final protocol
or ``recipes/evaluate.py``'s, one schema: :mod:`torchrl_fluid.training.results`) and CSV log; writes ``compare.md`` (the table
with each run's frames and training hours, then each method paired with
``paired_against``'s run on the same simulators) and a PNG with one line per run.
"""
from __future__ import annotations

import json
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from torchrl_fluid.evaluation import paired_rows, paired_table, results_markdown, without_episodes
from torchrl_fluid.training.compare import comparison_rows
from torchrl_fluid.training.config import CompareConfig, parse
from torchrl_fluid.training.plots import plot_runs


@hydra.main(version_base="1.3", config_path="../configs", config_name="compare")
def main(hydra_cfg: DictConfig) -> None:
    cfg = parse(CompareConfig, hydra_cfg)  # every value checked before anything is read
    out_dir = Path(HydraConfig.get().runtime.output_dir)
    runs = cfg.runs
    rows = comparison_rows(runs)
    table = results_markdown(rows)
    pairs = paired_rows(rows, against=cfg.paired_against) if cfg.paired_against else []
    if pairs:  # each method against the baseline on the same simulators
        table += "\n\n" + paired_table(pairs)
    (out_dir / "compare.md").write_text(table + "\n")
    png = plot_runs(runs, list(cfg.curves), out_dir / cfg.out, title=cfg.title)
    print(table)
    brief = [without_episodes(r) for r in rows]
    print(json.dumps({"out_dir": str(out_dir), "curves": str(png) if png else None, "rows": brief, "paired": pairs}))


if __name__ == "__main__":
    main()
