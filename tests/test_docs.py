"""The examples of the docs run as written: the README's Python API, the new-equation tutorial end to end.

The tutorial's blocks run in order in a fresh folder outside the repository:
a ``python`` block whose first line is ``# <name>.py`` is written as that
file (the researcher's own module), a ``console`` block's ``$ biped-slide``
lines run as commands there (each must succeed), and the other ``python``
blocks run as code.
"""

from __future__ import annotations

import os
import re
import shlex
from pathlib import Path

import pytest

from biped_slide.cli import main

ROOT = Path(__file__).resolve().parents[1]


def _blocks(text: str) -> list[tuple[str, str]]:
    return re.findall(r"```(python|console)\n(.*?)```", text, flags=re.S)


def test_readme_python_api_example_runs(capsys) -> None:
    readme = (ROOT / "README.md").read_text()
    section = readme.split("## Python API", 1)[1].split("\n## ", 1)[0]
    blocks = [code for kind, code in _blocks(section) if kind == "python"]
    assert len(blocks) == 1
    namespace: dict = {}
    exec(compile(blocks[0], "README.md", "exec"), namespace)
    assert namespace["metrics"]["fell"] is False
    assert namespace["record"].qp_ok
    assert "False" in capsys.readouterr().out


def _run_tutorial(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, heading: str | None) -> dict:
    doc = ROOT / "docs" / "new-convergence-equation.md"
    text = doc.read_text()
    if heading is not None:
        text = text.split(heading, 1)[0]
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    for kind, code in _blocks(text):
        first = code.splitlines()[0].strip()
        if kind == "python" and re.fullmatch(r"# [\w]+\.py", first):
            (tmp_path / first[2:]).write_text(code)
        elif kind == "console":
            for line in code.splitlines():
                if line.startswith("$ biped-slide "):
                    assert main(shlex.split(line[len("$ biped-slide ") :])) == 0, line
        else:
            exec(compile(code, str(doc), "exec"), namespace)
    return namespace


def test_new_equation_example_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    namespace = _run_tutorial(tmp_path, monkeypatch, "## Your equation in closed loop")
    assert namespace["report"].passed and namespace["report"].max_residual < 1e-9


@pytest.mark.slow
def test_the_tutorial_runs_a_researchers_equation_beside_the_papers(tmp_path, monkeypatch) -> None:
    _run_tutorial(tmp_path, monkeypatch, None)
    for name in ("capture.py", "compare-reference/compare.md", "compare-pybullet/compare_torso.png"):
        assert (tmp_path / name).is_file(), name
    assert Path.cwd() == tmp_path and os.path.samefile(Path.cwd(), tmp_path)
