"""The biped-slide command line: help, the two commands, one-line errors with exit status 2."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from biped_slide import codegen
from biped_slide.cli import main


def _run(*args: str) -> subprocess.CompletedProcess:
    exe = shutil.which("biped-slide")
    cmd = [exe, *args] if exe else [sys.executable, "-m", "biped_slide.cli", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300, check=False)


def test_codegen_help_explains_every_option() -> None:
    out = _run("codegen", "--help")
    assert out.returncode == 0
    for option in ("--out", "--urdf", "--foot-frame", "--cc", "--cflags", "--no-compile", "--check"):
        assert option in out.stdout
    assert "manifest.json" in out.stdout


@pytest.mark.slow
def test_codegen_writes_and_checks(tmp_path: Path) -> None:
    out = _run("codegen", "--out", str(tmp_path / "gen"))
    assert out.returncode == 0, out.stderr
    assert "model_terms, sliding_terms, standing_terms" in out.stdout
    manifest = json.loads((tmp_path / "gen" / "manifest.json").read_text())
    assert manifest["library"]["file"] == codegen.library_name()
    assert _run("codegen", "--out", str(tmp_path / "gen"), "--check").returncode == 0
    (tmp_path / "gen" / "biped_slide_terms.h").write_text("/* edited */")
    check = _run("codegen", "--out", str(tmp_path / "gen"), "--check")
    assert check.returncode == 1 and "does not match its hash" in check.stderr


def test_codegen_no_compile(tmp_path: Path) -> None:
    assert main(["codegen", "--out", str(tmp_path), "--no-compile"]) == 0
    assert json.loads((tmp_path / "manifest.json").read_text())["library"] is None
    assert not (tmp_path / codegen.library_name()).exists()


def test_codegen_controller_honours_robot_and_set(tmp_path: Path, capsys) -> None:
    out = tmp_path / "tick"
    args = ["codegen", "--controller", "--no-compile", "--robot", "biped_with_arm", "--out", str(out)]
    assert main([*args, "--set", "sliding.epsilon=0.03"]) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["sizes"] == {"nq": 6, "n_act": 3, "n_posture": 2} and manifest["library"] is None
    assert manifest["input_columns"][-2:] == ["fx", "fy"] and len(manifest["input_columns"]) == 1 + 12 + 2
    assert ".sliding_epsilon = 0.03," in (out / "bs_tick_params.c").read_text()  # the values: there only
    assert "0.03" not in (out / "bs_tick_model.c").read_text()
    assert {"bs_tick.h", "bs_tick.c", "main.c", "Makefile"} <= {p.name for p in out.iterdir()}
    assert main([*args, "--set", "sliding.epsilon=0.03", "--check"]) == 0
    assert main([*args, "--check"]) == 1  # other parameters: stale
    assert "stale" in capsys.readouterr().err
    assert main(["codegen", "--controller", "--out", str(out), "--set", "controller.backend=fortran"]) == 2


@pytest.mark.slow
def test_verify_command() -> None:
    out = _run("verify", "--states", "20")
    assert out.returncode == 0, out.stderr
    assert out.stdout.count("passed") == 2


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["codegen", "--out", "{blocker}/sub"], "cannot create output directory"),
        (["codegen", "--out", "{tmp}/x", "--urdf", "{tmp}/missing.urdf"], "URDF file not found"),
        (["codegen", "--out", "{tmp}/x", "--urdf", "{bad}"], "malformed URDF"),
        (["codegen", "--out", "{tmp}/x", "--cc", "no-such-cc-xyz"], "no C compiler found"),
        (["codegen", "--out", "{tmp}/x", "--cflags", "'-O2"], "cannot parse --cflags"),
        (["codegen"], "the following arguments are required: --out"),
        (["verify", "--states", "zero"], "expected a positive integer, got 'zero'"),
        (["verify", "--tolerance", "-1"], "expected a positive number, got '-1'"),
        (["verify", "--foot-frame", "toe"], "no frame 'toe'"),
        (["walk"], "invalid choice: 'walk'"),
        (["bench", "--quick", "--out", "/proc/x"], "cannot create output directory /proc/x"),
        (["reproduce", "--out", "/proc/x", "--duration", "0.01"], "cannot create output directory /proc/x"),
        (["reproduce", "--out", "{blocker}"], "is not a directory"),
        (["simulate", "stand-recovery", "--out", "{blocker}/sub", "--duration", "0.01"], "cannot create output"),
    ],
)
def test_bad_input_is_one_line_exit_2(tmp_path: Path, args: list[str], message: str, capsys) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot")
    argv = [a.format(tmp=tmp_path, blocker=blocker, bad=bad) for a in args]
    try:
        status = main(argv)
    except SystemExit as exc:  # argparse's own errors
        status = exc.code
    assert status == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert message in lines[0] and "Traceback" not in err
    assert lines[0].startswith("biped-slide")


def test_the_console_script_gives_one_line_and_status_2(tmp_path: Path) -> None:
    out = _run("reproduce", "--out", "/proc/x", "--duration", "0.01")
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "cannot create output directory /proc/x" in lines[0], out.stderr
    assert "Traceback" not in out.stderr
