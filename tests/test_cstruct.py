"""The structs C and Python share, each defined once (:mod:`biped_slide.cstruct`): the compiler's layout is ctypes'.

For every generated header of the compiled engines a tiny C program that
includes it prints the size and each field's offset of every struct it
declares, as the C compiler lays them out; they must be those of the
``ctypes`` classes made from the same definitions.  No hand-written
``ctypes.Structure`` is left in the package, and no C source declares one
of these structs itself.
"""

from __future__ import annotations

import ast
import ctypes
import importlib
import re
import subprocess
from pathlib import Path

import pytest

from biped_slide.build import find_compiler
from biped_slide.cstruct import CHeader, CStruct, CTypedef, check_layout, write_headers
from biped_slide.errors import CodegenError
from biped_slide.sim import native

PACKAGE = Path(__file__).resolve().parents[1] / "biped_slide"
SIM = PACKAGE / "sim"
#: The engines' bindings, each with the ``LAYOUT`` its C source includes.
ENGINES = ("biped_slide.sim.pybullet_native", "biped_slide.sim.mujoco_compiled", "biped_slide.sim.reference_compiled")

needs_cc = pytest.mark.skipif(find_compiler() is None, reason="needs a C compiler")


def _engine(module: str):
    if module.endswith("mujoco_compiled"):
        pytest.importorskip("mujoco")
    return importlib.import_module(module)


def _engines() -> list:
    """The bindings that import here (MuJoCo is an extra)."""
    out = []
    for module in ENGINES:
        try:
            out.append(importlib.import_module(module))
        except ImportError:
            assert module.endswith("mujoco_compiled"), module
    return out


def _structs(headers: list[CHeader]) -> list[CStruct]:
    return [item for h in headers for item in h.items if isinstance(item, CStruct)]


def _compiled_layouts(headers: list[CHeader], folder: Path, tmp_path: Path) -> dict[str, list[int]]:
    """Each struct's sizeof and its fields' offsetof, printed by a C program that includes ``headers[-1]``."""
    structs = _structs(headers)
    lines = [f'#include "{headers[-1].name}"', "#include <stdio.h>", "int main(void) {"]
    for s in structs:
        values = " ".join("%zu" for _ in range(len(s.fields) + 1))
        args = ", ".join([f"sizeof({s.name})", *(f"offsetof({s.name}, {name})" for name in s.field_names)])
        lines.append(f'    printf("{s.name} {values}\\n", {args});')
    lines += ["    return 0;", "}"]
    program = tmp_path / "layout.c"
    program.write_text("\n".join(lines) + "\n")
    exe = tmp_path / "layout"
    cmd = [find_compiler(), "-std=c11", "-Wall", "-Wextra", "-Werror", f"-I{folder}", f"-I{SIM}", str(program)]
    subprocess.run([*cmd, "-o", str(exe)], check=True, capture_output=True, text=True)
    out = subprocess.run([str(exe)], check=True, capture_output=True, text=True).stdout
    return {name: [int(v) for v in values] for name, *values in (line.split() for line in out.splitlines())}


@needs_cc
@pytest.mark.parametrize("module", [None, *ENGINES])
def test_the_compiler_lays_out_each_struct_as_ctypes_does(module: str | None, tmp_path: Path) -> None:
    headers = [native.LAYOUT] if module is None else [native.LAYOUT, _engine(module).LAYOUT]
    folder = write_headers(headers, tmp_path / "cache")
    compiled = _compiled_layouts(headers, folder, tmp_path)
    structs = _structs(headers)
    assert sorted(compiled) == sorted(s.name for s in structs)
    for s in structs:
        cls = s.ctypes()
        assert [f[0] for f in cls._fields_] == list(s.field_names)
        assert compiled[s.name] == s.layout() == [ctypes.sizeof(cls), *(getattr(cls, n).offset for n in s.field_names)]


@needs_cc
@pytest.mark.parametrize("module", ENGINES)
def test_each_engine_checks_every_struct_it_shares_on_loading(module: str) -> None:
    engine = _engine(module)
    shared = set(_structs([engine.LAYOUT])) | {native.LOOP_IO}
    assert shared <= set(engine.LAYOUT.layouts)
    assert engine.Loop is _structs([engine.LAYOUT])[-1].ctypes()


def _class_defs_of_structures(path: Path) -> list[str]:
    """``ctypes`` structures written by hand in ``path``: classes deriving from one, or ``_fields_`` assigned."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ClassDef):
            bases = [ast.unparse(b) for b in node.bases]
            if any(re.search(r"\b(Structure|Union|BigEndianStructure|LittleEndianStructure)$", b) for b in bases):
                found.append(f"{path.relative_to(PACKAGE)}: class {node.name}")
        targets = node.targets if isinstance(node, ast.Assign) else [getattr(node, "target", None)]
        for t in targets:
            if isinstance(t, ast.Name | ast.Attribute) and getattr(t, "id", getattr(t, "attr", None)) == "_fields_":
                found.append(f"{path.relative_to(PACKAGE)}:{node.lineno}: _fields_")
    return found


def test_no_ctypes_structure_is_written_by_hand() -> None:
    found = [
        hit for p in sorted(PACKAGE.rglob("*.py")) if p.name != "cstruct.py" for hit in _class_defs_of_structures(p)
    ]
    assert not found, "define the struct once with biped_slide.cstruct.CStruct: " + ", ".join(found)


def test_the_engines_structures_are_made_from_their_definitions() -> None:
    for module in [native, *_engines()]:
        classes = [v for v in vars(module).values() if isinstance(v, type) and issubclass(v, ctypes.Structure)]
        assert classes and all(c.__module__ == "biped_slide.cstruct" for c in classes), module.__name__


def test_no_c_source_declares_a_shared_struct_itself() -> None:
    headers = [native.LAYOUT, *(m.LAYOUT for m in _engines())]
    names = {item.name for h in headers for item in h.items} | {"bs_mj_world", "bs_mj_loop"}
    sources = {p.name: p.read_text() for p in sorted(SIM.glob("*.[ch]"))}
    for file, text in sources.items():
        assert "keep in step" not in text.lower(), file
        for name in names:
            assert not re.search(rf"}}\s*{name}\s*;|typedef[^;{{}}]*\b{name}\b[^;{{}}]*;", text), (file, name)


# ------------------------------------------------------------------ the module itself
TICK = CTypedef("t_tick", "int (*)(void *state, double x)", "A tick.")
INNER = CStruct("t_inner", [("n", "int", "a count"), ("x", "double[3]")], "An inner struct.")
OUTER = CStruct(
    "t_outer",
    [
        ("tick", TICK), ("inner", INNER), ("p", INNER.pointer()), ("cp", INNER.pointer(const=True)),
        ("f", "void (*)(const double *in)"), ("name", "char *"), ("values", "const double *"),
        ("ptrs", "double *[2]"), ("big", "long long"), ("size", "size_t"), ("c", "char"),
    ],
    "Two lines\nof doc.",
)  # fmt: skip
TEST_HEADER = CHeader("t_layout.h", (TICK, INNER, OUTER), source="tests", defines={"T_MAX": 4}, layouts=(OUTER,))


def test_a_declaration_is_c_and_its_class_is_ctypes() -> None:
    assert (
        INNER.declaration()
        == "/* An inner struct. */\ntypedef struct {\n    int n;  /* a count */\n    double x[3];\n} t_inner;\n"
    )
    text = OUTER.declaration()
    for line in ("t_tick tick;", "t_inner inner;", "t_inner *p;", "const t_inner *cp;",
                 "void (*f)(const double *in);", "char *name;", "const double *values;", "double *ptrs[2];",
                 "long long big;", "size_t size;", "char c;"):  # fmt: skip
        assert f"    {line}\n" in text
    assert text.startswith("/* Two lines\n * of doc. */\ntypedef struct {")
    assert TICK.declaration() == "/* A tick. */\ntypedef int (*t_tick)(void *state, double x);\n"
    fields = dict(OUTER.ctypes()._fields_)
    assert fields["tick"] is ctypes.c_void_p and fields["f"] is ctypes.c_void_p and fields["name"] is ctypes.c_void_p
    assert fields["inner"] is INNER.ctypes() and fields["p"] is ctypes.POINTER(INNER.ctypes())
    assert fields["ptrs"]._type_ is ctypes.c_void_p and fields["ptrs"]._length_ == 2
    assert fields["big"] is ctypes.c_longlong and fields["size"] is ctypes.c_size_t
    assert OUTER.ctypes() is OUTER.ctypes() and OUTER.ctypes().__name__ == "t_outer"
    assert OUTER.uses() == [TICK, INNER]
    text = TEST_HEADER.text()
    assert "#define T_MAX 4\n" in text and "int t_outer_layout(size_t *out, int room) {" in text
    assert text.index("typedef int (*t_tick)") < text.index("} t_inner;") < text.index("} t_outer;")


def test_a_struct_is_refused_for_what_c_cannot_declare() -> None:
    with pytest.raises(ValueError, match="unknown C type 'handle'"):
        CStruct("t_bad", [("h", "handle")])
    with pytest.raises(ValueError, match="repeats a field"):
        CStruct("t_bad", [("a", "int"), ("a", "double")])
    with pytest.raises(ValueError, match="not a C identifier"):
        CStruct("t_bad", [("in put", "int")])


def test_the_headers_are_written_once_per_content(tmp_path: Path) -> None:
    folder = write_headers([TEST_HEADER], tmp_path)
    assert folder.parent == tmp_path and (folder / "t_layout.h").read_text() == TEST_HEADER.text()
    assert write_headers([TEST_HEADER], tmp_path) == folder
    other = CHeader("t_layout.h", (INNER,), source="tests")
    assert write_headers([other], tmp_path) != folder


@needs_cc
def test_a_layout_function_checks_a_library(tmp_path: Path) -> None:
    folder = write_headers([TEST_HEADER], tmp_path / "cache")
    compiled = _compiled_layouts([TEST_HEADER], folder, tmp_path)
    assert compiled == {"t_inner": INNER.layout(), "t_outer": OUTER.layout()}
    source = tmp_path / "lib.c"
    source.write_text('#include "t_layout.h"\n')
    lib_path = tmp_path / "libt.so"
    subprocess.run([find_compiler(), "-shared", "-fPIC", f"-I{folder}", str(source), "-o", str(lib_path)], check=True)
    lib = ctypes.CDLL(str(lib_path))
    check_layout(lib, OUTER)
    for wrong in ([("first", "int"), *OUTER.fields], OUTER.fields[:-1], [*OUTER.fields, ("last", "double")]):
        with pytest.raises(CodegenError, match=f"{lib_path}: the struct layout of t_outer"):
            check_layout(lib, CStruct("t_outer", wrong), lib_path)
