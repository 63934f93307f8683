"""The README's Python examples run and its claims about them hold."""

import re
from pathlib import Path

import numpy as np

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_python_blocks_run():
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert len(blocks) >= 2
    ns: dict = {}
    for code in blocks:
        exec(compile(code, str(README), "exec"), ns)  # noqa: S102
    assert ns["G"].shape == (600, 2, 24)
    np.testing.assert_allclose(ns["x_drake"], ns["x"], rtol=0, atol=1e-9)


def test_readme_starts_with_the_two_commands():
    text = README.read_text()
    first = re.search(r"```bash\n(.*?)```", text, flags=re.S).group(1)
    cmds = [ln.split("#")[0].strip() for ln in first.strip().splitlines()]
    assert cmds == ["make demo", "make test"]
    assert "make test" in (README.parent / ".ci" / "run").read_text()
