"""The examples of docs/ecosystem.md run as written: gymnasium's vector env, stable-baselines3 SAC, a TorchRL loop."""
import re
from pathlib import Path

DOC = Path(__file__).resolve().parents[1] / "docs" / "ecosystem.md"
EXAMPLES = re.findall(r"<!-- runs in tests -->\s*```python\n(.*?)```", DOC.read_text(), re.S)


def run_example(index: int) -> dict:
    namespace = {"__name__": f"ecosystem_example_{index}"}
    exec(compile(EXAMPLES[index], f"{DOC}:example{index}", "exec"), namespace)
    return namespace


def test_the_page_has_its_three_examples():
    assert len(EXAMPLES) == 3, "docs/ecosystem.md lost a runnable example"


def test_gymnasium_vector_env_example(capsys):
    ns = run_example(0)
    assert "scene-steps: 48" in capsys.readouterr().out
    assert ns["envs"].num_envs == 4 and ns["episode_return"].shape == (4,)
    assert ns["envs"].env.is_closed


def test_stable_baselines3_example(capsys, monkeypatch, tmp_path):
    monkeypatch.setenv("SB3_LOGDIR", str(tmp_path))  # SB3's logger folder, else a new /tmp/SB3-<date> per run
    ns = run_example(1)
    assert "in the action space: True" in capsys.readouterr().out
    assert ns["model"].num_timesteps == 60 and ns["model"].replay_buffer.size() == 60


def test_torchrl_collector_and_sac_loss_example(capsys):
    ns = run_example(2)
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("return")]
    assert len(lines) == 3  # one line per collected batch
    assert len(ns["buffer"]) == 3 * ns["B"] * ns["STEPS"]
    assert all("nan" not in line for line in lines)
