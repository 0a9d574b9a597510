"""Generated C: equal to in-process CasADi, reproducible, hash-checked, with a safe fallback."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from biped_slide import build, codegen
from biped_slide.controller.compiled_qp import controller_functions
from biped_slide.convergence import Contact, ConvergenceEquation, PostureSymbols
from biped_slide.errors import CodegenError, OutputError
from biped_slide.model import BipedModel
from biped_slide.symbolic import SymbolicModel
from tests.conftest import random_states

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def functions(model: BipedModel) -> list[ca.Function]:
    return controller_functions(model)


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory, functions: list[ca.Function]) -> Path:
    out = tmp_path_factory.mktemp("codegen")
    codegen.generate(out, functions)
    return out


def _inputs(fn: ca.Function, q: np.ndarray, v: np.ndarray, mu: float) -> list:
    if fn.name() == "model_terms":
        return [q, v]
    if fn.name().startswith("qp_"):  # p = [mu, U_task_ref, posture_ddot_ref[0], alpha_min, alpha_max]
        return [q, v, np.array([mu, 0.3, -0.2, 0.5, 2.5])]
    return [q[2:], v[2:], mu][: fn.n_in()]


def test_compiled_equals_casadi(built: Path, functions: list[ca.Function]) -> None:
    lib = codegen.load_library(built, functions, rebuild=False)
    assert lib.compiled and set(lib.functions) == {
        "model_terms",
        "sliding_terms",
        "standing_terms",
        "qp_sliding",
        "qp_stopping",
        "qp_standing",
    }
    rng = np.random.default_rng(0)
    for q, v in random_states(31, 30):
        mu = rng.uniform(-0.1, 0.4)
        for fn in functions:
            args = _inputs(fn, q, v, mu)
            got = lib[fn.name()](*args)
            want = [np.array(x) for x in fn(*args)]
            for k, w in enumerate(want):
                name = fn.name_out(k)
                g = got[name]
                assert g.shape == w.shape
                finite = np.isfinite(w)  # the friction cone's open side is -inf
                assert np.array_equal(np.isfinite(g), finite) and np.array_equal(g[~finite], w[~finite])
                err = np.max(np.abs(g[finite] - w[finite]), initial=0.0) / max(1.0, np.max(np.abs(w[finite])))
                assert err <= 1e-12, f"{fn.name()}.{name}: {err:.2e}"


def test_manifest(built: Path, functions: list[ca.Function]) -> None:
    manifest = json.loads((built / "manifest.json").read_text())
    sig = {f["name"]: f for f in manifest["functions"]}
    assert [i["shape"] for i in sig["model_terms"]["inputs"]] == [[5, 1], [5, 1]]
    assert {o["name"]: o["shape"] for o in sig["model_terms"]["outputs"]}["D"] == [5, 5]
    assert [i["name"] for i in sig["sliding_terms"]["inputs"]] == ["qp", "dqp", "mu"]
    assert {o["name"]: o["shape"] for o in sig["sliding_terms"]["outputs"]}["J_U"] == [1, 3]
    assert manifest["compiler"]["flags"] == list(codegen.DEFAULT_CFLAGS)
    for name, digest in manifest["sources"].items():
        assert build.sha256((built / name).read_bytes()) == digest
    assert build.sha256((built / manifest["library"]["file"]).read_bytes()) == manifest["library"]["sha256"]
    assert codegen.check_library(built, functions) == []


def test_generation_is_reproducible(tmp_path: Path, built: Path, functions: list[ca.Function]) -> None:
    codegen.generate(tmp_path, functions)
    for name in ("biped_slide_terms.c", "biped_slide_terms.h", "manifest.json", codegen.library_name()):
        assert (tmp_path / name).read_bytes() == (built / name).read_bytes(), name


def test_committed_codegen_folder_is_up_to_date(tmp_path: Path, functions: list[ca.Function]) -> None:
    """codegen/ holds what ``biped-slide codegen --out codegen`` writes now, on every CasADi that pyproject allows.

    With the CasADi that wrote it, the sources must be byte for byte what the
    current functions generate.  Whatever the version, the committed sources
    are compiled here and every output of every function must equal the
    current functions' to 1e-12 at seeded states, with the same signatures:
    another CasADi may print other C for the same functions, never other numbers.
    """
    folder = REPO / "codegen"
    manifest = json.loads((folder / "manifest.json").read_text())
    sources = codegen.generate_sources(functions)
    # codegen --controller's folder (test_ctick); a library built here is a build output, not kept in git.
    names = sorted(p.name for p in folder.iterdir() if p.name not in ("controller", codegen.library_name()))
    assert names == sorted([*sources, "manifest.json"]), "codegen/ must hold only what the command writes"
    assert manifest["functions"] == [codegen._signature(fn) for fn in functions], "codegen/ is stale: other functions"
    if manifest["casadi_version"] == ca.__version__:
        for name, data in sources.items():
            assert (folder / name).read_bytes() == data, f"codegen/{name} is stale: biped-slide codegen --out codegen"
    shutil.copy(folder / f"{codegen.LIBRARY_STEM}.c", tmp_path)
    lib_path = tmp_path / codegen.library_name()
    build.compile_shared([f"{codegen.LIBRARY_STEM}.c"], lib_path, cwd=tmp_path)
    lib = build.load_library(lib_path)
    committed = {sig["name"]: codegen.CompiledFunction(lib, sig) for sig in manifest["functions"]}
    rng = np.random.default_rng(5)
    for q, v in random_states(33, 10):
        mu = rng.uniform(-0.1, 0.4)
        for fn in functions:
            args = _inputs(fn, q, v, mu)
            got = committed[fn.name()](*args)
            for k, want in enumerate(fn(*args)):
                w = np.array(want)
                g = got[fn.name_out(k)]
                finite = np.isfinite(w)
                assert np.array_equal(np.isfinite(g), finite) and np.array_equal(g[~finite], w[~finite])
                err = np.max(np.abs(g[finite] - w[finite]), initial=0.0) / max(1.0, np.max(np.abs(w[finite])))
                assert err <= 1e-12, f"codegen/ {fn.name()}.{fn.name_out(k)} is stale: {err:.2e}"


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


@pytest.mark.slow
def test_stale_sources_are_detected(tmp_path: Path, built: Path, model: BipedModel, functions) -> None:
    # Another set of equations (a researcher added one): the library is stale.
    symbols = PostureSymbols(SymbolicModel(model))
    extra = ConvergenceEquation(
        "scaled", symbols, E=2 * symbols.L_c, U=-symbols.x_com, P=ca.SX(2.0), contact=Contact.STANDING
    )
    new_functions = [*functions, *codegen.term_functions(model, [extra])[1:]]
    d = _copy(built, tmp_path / "lib")
    problems = codegen.check_library(d, new_functions)
    assert any("stale" in p for p in problems)
    with pytest.raises(CodegenError, match=r"refusing compiled terms .*stale"):
        codegen.load_library(d, new_functions, rebuild=False)
    lib = codegen.load_library(d, new_functions, rebuild=True)
    assert "scaled_terms" in lib.functions
    assert codegen.check_library(d, new_functions) == []


def test_edited_source_is_detected(tmp_path: Path, built: Path, functions: list[ca.Function]) -> None:
    d = _copy(built, tmp_path / "lib")
    src = d / "biped_slide_terms.c"
    src.write_bytes(src.read_bytes().replace(b"casadi_real", b"double", 1))
    with pytest.raises(CodegenError, match=r"biped_slide_terms.c does not match its hash"):
        codegen.load_library(d, functions, rebuild=False)


@pytest.mark.slow
def test_corrupt_library_is_detected_and_rebuilt(tmp_path: Path, built: Path, functions: list[ca.Function]) -> None:
    d = _copy(built, tmp_path / "lib")
    lib_path = d / codegen.library_name()
    data = bytearray(lib_path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    lib_path.write_bytes(bytes(data))
    with pytest.raises(CodegenError, match="does not match its hash in the manifest \\(corrupt\\)"):
        codegen.load_library(d, functions, rebuild=False)
    lib = codegen.load_library(d, functions, rebuild=True)
    assert lib_path.read_bytes() == (built / codegen.library_name()).read_bytes()
    q, v = random_states(1, 1)[0]
    np.testing.assert_allclose(lib["model_terms"](q, v)["D"], np.array(functions[0](q, v)[0]), atol=1e-12)


def test_missing_manifest(tmp_path: Path, functions: list[ca.Function]) -> None:
    with pytest.raises(CodegenError, match=r"no manifest.json in"):
        codegen.load_library(tmp_path, functions, rebuild=False)
    (tmp_path / "manifest.json").write_text("{not json")
    with pytest.raises(CodegenError, match="corrupt"):
        codegen.load_library(tmp_path, functions, rebuild=False)


def test_load_terms_caches_and_reuses(tmp_path: Path, model: BipedModel) -> None:
    first = codegen.load_terms(model, cache_dir=tmp_path)
    second = codegen.load_terms(model, cache_dir=tmp_path)
    assert first.compiled and second.compiled and first.directory == second.directory
    assert len(list(tmp_path.iterdir())) == 1


def test_fallback_without_compiler(tmp_path: Path, model: BipedModel, functions: list[ca.Function]) -> None:
    with pytest.warns(RuntimeWarning, match="no C compiler found"):
        terms = codegen.load_functions(functions, cache_dir=tmp_path, cc="no-such-compiler-xyz")
    assert not terms.compiled and not list(tmp_path.iterdir())
    q, v = random_states(2, 1)[0]
    for fn in functions:
        args = _inputs(fn, q, v, 0.15)
        got = terms[fn.name()](*args)
        for k, want in enumerate(fn(*args)):
            np.testing.assert_array_equal(got[fn.name_out(k)], np.array(want))


def test_generate_errors(tmp_path: Path, functions: list[ca.Function]) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(OutputError, match=r"cannot create output directory .*file/sub"):
        codegen.generate(blocker / "sub", functions)
    with pytest.raises(CodegenError, match="no C compiler found"):
        codegen.generate(tmp_path / "a", functions, cc="no-such-compiler-xyz")
    with pytest.raises(CodegenError, match="C compiler failed"):
        codegen.generate(tmp_path / "b", functions, cflags=["-O2", "--no-such-flag-xyz"])
    x = ca.SX.sym("x", 2)
    sparse = ca.Function("sparse", [x], [ca.diag(x)])
    with pytest.raises(CodegenError, match="must be dense"):
        codegen.generate(tmp_path / "c", [sparse])


def test_call_errors(built: Path, functions: list[ca.Function]) -> None:
    lib = codegen.load_library(built, functions, rebuild=False)
    with pytest.raises(CodegenError, match=r"model_terms takes 2 inputs \['q', 'v'\], got 1"):
        lib["model_terms"](np.zeros(5))
    with pytest.raises(CodegenError, match="no term function 'walking_terms'"):
        lib["walking_terms"]
