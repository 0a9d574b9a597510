"""The examples of the docs run as written: the README's Python API, the new-equation tutorial."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _python_blocks(text: str) -> list[str]:
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


def test_readme_python_api_example_runs(capsys) -> None:
    readme = (ROOT / "README.md").read_text()
    section = readme.split("## Python API", 1)[1].split("\n## ", 1)[0]
    blocks = _python_blocks(section)
    assert len(blocks) == 1
    namespace: dict = {}
    exec(compile(blocks[0], "README.md", "exec"), namespace)
    assert namespace["metrics"]["fell"] is False
    assert namespace["record"].qp_ok
    assert "False" in capsys.readouterr().out


def test_new_equation_example_runs() -> None:
    doc = ROOT / "docs" / "new-convergence-equation.md"
    blocks = _python_blocks(doc.read_text())
    assert len(blocks) == 3
    namespace: dict = {}
    for block in blocks:
        exec(compile(block, str(doc), "exec"), namespace)
    assert namespace["report"].passed and namespace["report"].max_residual < 1e-9
