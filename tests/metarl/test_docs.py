"""The example in docs/metarl.md runs as written."""
import re
from pathlib import Path

DOC = Path(__file__).resolve().parents[2] / "docs" / "metarl.md"


def test_docs_example_runs(capsys):
    text = DOC.read_text()
    match = re.search(r"<!-- runs in tests -->\s*```python\n(.*?)```", text, re.S)
    assert match, "docs/metarl.md lost its runnable example"
    namespace = {}
    exec(compile(match.group(1), str(DOC), "exec"), namespace)
    out = capsys.readouterr().out
    assert "loss_kl" in out and "loss_actor" in out and "torch.Size([8, 8])" in out
    assert namespace["stats"]["inserted"] == 8
