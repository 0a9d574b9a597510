"""The C tick as embedded code: warning-free sources, no build output in git, aarch64 and Cortex-M7 cross builds.

* Every source of codegen/ and codegen/controller/ compiles with ``gcc -std=c11 -Wall -Wextra -pedantic
  -Werror``; CasADi's unused parameters are cast to void by :func:`biped_slide.codegen.mark_unused_parameters`,
  which changes no machine code.
* The committed folders hold sources and manifests only; ``biped-slide codegen --out codegen --check`` passes
  without the shared library, a build output git ignores.
* The example cross-compiled for aarch64 and run under qemu reproduces the recorded log as the native one must
  (tests/tick_example.py); the library compiled for a Cortex-M7 with a double FPU has no warning, its step calls no
  allocator and no I/O, and its code size and worst-case stack are measured (tests/cross_build.py).

The cross builds are slow tests that skip without Debian's toolchains (``apt-get install -y gcc-aarch64-linux-gnu
qemu-user gcc-arm-none-eabi``), except with ``BIPED_SLIDE_REQUIRE_CROSS=1`` (CI), where they fail instead.
"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from biped_slide import codegen
from biped_slide.cli import main
from biped_slide.controller.compiled_qp import controller_functions
from biped_slide.errors import CodegenError
from biped_slide.model import BipedModel
from tests import cross_build, tick_example

REPO = Path(__file__).resolve().parents[1]
STRICT = ("-std=c11", "-Wall", "-Wextra", "-pedantic", "-Werror")


def _gcc() -> str:
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.skip("no gcc here")
    return gcc


# ---------------------------------------------------------------- warnings
def test_mark_unused_parameters_casts_only_what_a_body_does_not_name() -> None:
    source = (
        "/* generated */\n"
        "static int f(const double** arg, double** res, long long* iw, double* w, int mem) {\n"
        "  double a0, a1;\n"
        "  a0=arg[0][0];\n"
        "  res[0][0]=a0*w[0];\n"
        "  return 0;\n"
        "}\n"
        "void f_release(int mem) {\n"
        "}\n"
        "int f_n_in(void) { return 1;}\n"
        "double sq(double x, double y) { return x*x;}\n"
    )
    want = (
        "/* generated */\n"
        + codegen.MARK_NOTE
        + "static int f(const double** arg, double** res, long long* iw, double* w, int mem) {\n"
        "  double a0, a1;\n"
        "  (void)iw; (void)mem;\n"
        "  a0=arg[0][0];\n"
        "  res[0][0]=a0*w[0];\n"
        "  return 0;\n"
        "}\n"
        "void f_release(int mem) {\n"
        "  (void)mem;\n"
        "}\n"
        "int f_n_in(void) { return 1;}\n"
        "double sq(double x, double y) { (void)y; return x*x;}\n"
    )
    assert codegen.mark_unused_parameters(source) == want
    with pytest.raises(CodegenError, match="no closing brace at column 0"):
        codegen.mark_unused_parameters("int g(int x) {\n  return 0;\n  }\n")


def test_every_committed_source_compiles_without_a_warning(tmp_path: Path) -> None:
    """The committed tick's sources (the generated ones of codegen/controller with the hand-written ones its
    manifest names) and the committed terms compile under -std=c11 -Wall -Wextra -pedantic -Werror."""
    gcc = _gcc()
    folder = tmp_path / "controller"
    folder.mkdir()
    tick_example.complete_folder(folder)
    sources = [*sorted(folder.glob("*.c")), REPO / "codegen" / f"{codegen.LIBRARY_STEM}.c"]
    assert {p.name for p in sources} >= {"main.c", *cross_build.library_sources(folder)}
    procs = [subprocess.Popen([gcc, *STRICT, "-O2", "-c", str(src), "-o", str(tmp_path / f"{k}.o")], cwd=src.parent,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for k, src in enumerate(sources)]  # fmt: skip
    for src, proc in zip(sources, procs, strict=True):
        printed = proc.communicate()[0]
        assert proc.returncode == 0 and not printed, f"{src.name}:\n{printed}"


@pytest.mark.slow  # compiles the generated terms twice at -O2
def test_the_casts_change_no_machine_code(tmp_path: Path, model: BipedModel) -> None:
    """CasADi's text and the marked text compile to byte-identical objects (no other change than the casts)."""
    gcc = _gcc()
    functions = controller_functions(model)
    name = f"{codegen.LIBRARY_STEM}.c"
    raw = codegen.casadi_sources(functions)[name]
    marked = codegen.generate_sources(functions)[name]
    assert raw != marked and marked.count(b"(void)") >= 3 * len(functions)
    objects = []
    for label, text in (("raw", raw), ("marked", marked)):
        work = tmp_path / label
        work.mkdir()
        (work / name).write_bytes(text)
        subprocess.run([gcc, "-std=c11", "-O2", "-c", name, "-o", "terms.o"], cwd=work, check=True)
        objects.append((work / "terms.o").read_bytes())
    assert objects[0] == objects[1]


# ---------------------------------------------------------------- build outputs
def test_no_build_output_is_committed() -> None:
    if shutil.which("git") is None or not (REPO / ".git").exists():
        pytest.skip("not a git work tree")
    tracked = subprocess.run(["git", "ls-files"], cwd=REPO, capture_output=True, text=True, check=True).stdout.split()
    outputs = [p for p in tracked if p.endswith((".so", ".o", ".su", ".dylib", ".dll")) or Path(p).name == ".coverage"]
    assert not outputs, f"build outputs in git: {outputs}"
    generated = [p for p in tracked if p.startswith("codegen/")]
    by_content: dict[bytes, list[str]] = {}
    for p in generated:
        by_content.setdefault((REPO / p).read_bytes(), []).append(p)
    copies = [names for names in by_content.values() if len(names) > 1]
    assert not copies, f"files committed twice under codegen/: {copies}"  # each generated file once
    probes = ["codegen/libbiped_slide_terms.so", ".coverage", ".coverage.host.1", "codegen/controller/bs_tick_example"]
    ignored = subprocess.run(["git", "check-ignore", *probes], cwd=REPO, capture_output=True, text=True, check=False)
    assert sorted(ignored.stdout.split()) == sorted(probes)


def test_check_passes_without_the_library(tmp_path: Path, model: BipedModel) -> None:
    folder = tmp_path / "codegen"
    folder.mkdir()
    for p in (REPO / "codegen").iterdir():
        if p.is_file() and p.name != codegen.library_name():
            shutil.copy(p, folder / p.name)
    assert main(["codegen", "--out", str(folder), "--check"]) == 0
    functions = controller_functions(model)
    assert codegen.check_library(folder, functions, require_library=False) == []
    assert codegen.check_library(folder, functions) == ["no compiled library recorded in the manifest"]
    # a compiled folder whose library is gone (not kept in git) still checks; a library that is there must match
    compiled = tmp_path / "compiled"
    codegen.generate(compiled, functions)
    lib = compiled / codegen.library_name()
    lib.write_bytes(lib.read_bytes() + b"\0")
    assert main(["codegen", "--out", str(compiled), "--check"]) == 1
    lib.unlink()
    assert codegen.check_library(compiled, functions, require_library=False) == []
    assert codegen.check_library(compiled, functions) == [f"library {lib.name} is missing"]


# ---------------------------------------------------------------- cross builds
@pytest.mark.slow  # cross-compiles the whole tick and replays 300 ticks under qemu (a few seconds)
@pytest.mark.parametrize("flavour", sorted(cross_build.AARCH64_CFLAGS))
def test_aarch64_example_under_qemu_reproduces_the_recorded_log(tmp_path: Path, flavour: str) -> None:
    cross_build.require(cross_build.AARCH64_CC, cross_build.QEMU_AARCH64, "make")
    example = cross_build.build_aarch64(tmp_path, cross_build.AARCH64_CFLAGS[flavour])
    assert b"\x7fELF" == example.read_bytes()[:4] and example.read_bytes()[18] == 183  # e_machine EM_AARCH64
    rows, timing = cross_build.replay_aarch64(example, tmp_path)
    diff, modes = tick_example.compare(rows)
    assert diff <= tick_example.TOLERANCE and modes == 0, f"{flavour}: {diff:.3g} N m, {modes} mode differences"
    assert timing["ticks"] == rows.shape[0]


@pytest.fixture(scope="module")
def m7(tmp_path_factory: pytest.TempPathFactory) -> cross_build.M7Build:
    cross_build.require(cross_build.ARM_CC, cross_build.ARM_SIZE, cross_build.ARM_NM)
    return cross_build.build_cortex_m7(tmp_path_factory.mktemp("m7"))


@pytest.mark.slow  # compiles the library for the Cortex-M7 (a few seconds)
def test_cortex_m7_library_compiles_and_its_step_neither_allocates_nor_prints(m7: cross_build.M7Build) -> None:
    external = set(cross_build.undefined_symbols(m7.objects))
    assert external <= cross_build.STEP_EXTERNALS | {"malloc", "calloc", "free"}, external
    report = cross_build.stack_report(m7)
    assert set(report["external_calls"]) <= cross_build.STEP_EXTERNALS, report["external_calls"]
    assert not set(report["external_calls"]) & (cross_build.ALLOCATION | cross_build.IO)
    assert set(report["allocation_callers"]) <= {"bs_tick_create", "bs_tick_destroy"}, report["allocation_callers"]
    assert report["non_static_frames"] == []  # no variable-length array, no alloca
    linked = cross_build.defined_symbols(m7.image)  # the main uses bs_tick_init: no allocator, no stdio is linked
    assert "bs_tick_step" in linked and not linked & (cross_build.ALLOCATION | cross_build.IO)


@pytest.mark.slow
def test_cortex_m7_size_and_stack(m7: cross_build.M7Build) -> None:
    """The numbers of docs/embedded.md, with room: a change that doubles them is worth a look."""
    size = cross_build.code_size(m7.objects)
    assert 0 < size["text"] < 150_000 and size["data"] == 0 and size["bss"] == 0, size
    report = cross_build.stack_report(m7)
    assert 0 < report["own"] <= report["worst_chain_bytes"] <= report["worst_chain_with_libm_bytes"] < 8192, report
    assert report["worst_chain"][0].startswith("bs_tick_step (")


def test_a_missing_toolchain_skips_unless_required(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("BIPED_SLIDE_REQUIRE_CROSS", raising=False)
    with pytest.raises(pytest.skip.Exception, match="no-such-cc-xyz not found"):
        cross_build.require("no-such-cc-xyz")
    monkeypatch.setenv("BIPED_SLIDE_REQUIRE_CROSS", "1")
    with pytest.raises(pytest.fail.Exception, match="BIPED_SLIDE_REQUIRE_CROSS=1 but no-such-cc-xyz not found"):
        cross_build.require("no-such-cc-xyz")
