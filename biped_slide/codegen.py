"""Generated C for the per-tick terms: sources, manifest, hash checks and the direct-call runtime.

``generate`` writes CasADi-generated C sources and a header for a list of
``casadi.Function`` objects, compiles them into one shared library
(:mod:`biped_slide.build`), and writes ``manifest.json`` (function names,
input/output shapes, source and library hashes, compiler and flags).
:func:`term_functions` gives the functions of the model and its convergence
equations:

* ``model_terms(q, v)``: every :class:`~biped_slide.terms.ModelTerms` field
  (D, C qd, G, J, Jdot qd, J_pc and its drift, the relative CoM, its
  Jacobian [J_x; J_y] and drift, L_c; Eqs. 6-8, 16, 38-51), and
* ``<equation>_terms(qp, dqp, *params)`` for each convergence equation:
  every :class:`~biped_slide.terms.EquationTerms` field (E, U, J_E, J_U,
  Jdot_U qd_p, Jdot_E qd_p, J_P, P0; Eqs. 1, 10-12, 18-20, 34-35).

The controller adds its compiled QP assembly to the same library
(:mod:`biped_slide.controller.compiled_qp`).  Nothing in the output depends
on the time or on absolute paths, so the same inputs regenerate the same
files.

At run time :class:`CompiledFunction` calls each function directly through
``ctypes`` on preallocated buffers (about 1 us a call, against about 20 us
for ``casadi.Function.__call__``).  A library whose sources no longer match
the current functions, or whose bytes no longer match the manifest, is
detected by hash and rebuilt (``rebuild=True``) or refused.
:func:`load_functions` builds into the cache of :mod:`biped_slide.build` and
falls back, with a warning, to in-process CasADi when no C compiler is
found.  The outputs are read by name (:class:`CompiledFunction.named`),
never by position.
"""

from __future__ import annotations

import ctypes
import json
import os
import re
import tempfile
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np

from biped_slide import build
from biped_slide.convergence import ConvergenceEquation, PostureSymbols, shipped_equations
from biped_slide.errors import CodegenError
from biped_slide.files import prepare_output_dir, write_bytes_atomic
from biped_slide.model import BipedModel
from biped_slide.symbolic import SymbolicModel

#: Base name of the generated source, header and library.
LIBRARY_STEM = "biped_slide_terms"
#: Default compiler flags (position-independent shared library, optimised).
DEFAULT_CFLAGS: tuple[str, ...] = build.DEFAULT_CFLAGS
MANIFEST = "manifest.json"
MANIFEST_FORMAT = 1


def term_functions(model: BipedModel, equations: Sequence[ConvergenceEquation] | None = None) -> list[ca.Function]:
    """``model_terms`` and one ``<equation>_terms`` per equation, as ``casadi.Function`` objects.

    Parameters
    ----------
    model : BipedModel
        The robot.
    equations : sequence of ConvergenceEquation, optional
        Equations to include; the shipped sliding and standing equations
        when omitted (built from ``model``).
    """
    symbolic = SymbolicModel(model)
    if equations is None:
        equations = shipped_equations(PostureSymbols(symbolic))
    names = [eq.name for eq in equations]
    if len(set(names)) != len(names):
        raise CodegenError(f"equation names must be unique, got {names}")
    return [symbolic.model_terms_function(), *(eq.function() for eq in equations)]


def _shape(sp: ca.Sparsity) -> list[int]:
    return [int(sp.size1()), int(sp.size2())]


def _signature(fn: ca.Function) -> dict:
    return {
        "name": fn.name(),
        "inputs": [{"name": fn.name_in(i), "shape": _shape(fn.sparsity_in(i))} for i in range(fn.n_in())],
        "outputs": [{"name": fn.name_out(i), "shape": _shape(fn.sparsity_out(i))} for i in range(fn.n_out())],
    }


def generate_sources(functions: Sequence[ca.Function]) -> dict[str, bytes]:
    """C source and header text for ``functions``, by file name (in memory).

    CasADi's text (:func:`casadi_sources`) with every unused parameter cast
    to void (:func:`mark_unused_parameters`), so that the source compiles
    without a warning under ``-std=c11 -Wall -Wextra -pedantic``.
    """
    for fn in functions:
        for i in range(fn.n_out()):
            if not fn.sparsity_out(i).is_dense():
                raise CodegenError(f"output {fn.name_out(i)!r} of {fn.name()!r} must be dense (use casadi.densify)")
    sources = casadi_sources(functions)
    source = f"{LIBRARY_STEM}.c"
    sources[source] = mark_unused_parameters(sources[source].decode()).encode()
    return sources


def casadi_sources(functions: Sequence[ca.Function]) -> dict[str, bytes]:
    """The C source and header exactly as CasADi's ``CodeGenerator`` writes them for ``functions`` (in memory).

    :func:`generate_sources` is this with :func:`mark_unused_parameters`
    applied to the source.
    """
    with tempfile.TemporaryDirectory() as tmp:
        cg = ca.CodeGenerator(f"{LIBRARY_STEM}.c", {"with_header": True, "casadi_real": "double"})
        for fn in functions:
            cg.add(fn)
        cg.generate(tmp + os.sep)
        return {name: (Path(tmp) / name).read_bytes() for name in (f"{LIBRARY_STEM}.c", f"{LIBRARY_STEM}.h")}


#: A function definition of CasADi's C: at column 0, ``... name(params) {`` with, for a one-line function, its body.
_DEFINITION = re.compile(r"^(?P<head>[A-Za-z_][^#;{}()]*\b\w+\((?P<params>[^()]*)\)\s*\{)(?P<rest>.*)$")
#: A declaration at the top of a generated body (``casadi_real a000, a001;``), which must stay before any statement.
_DECLARATION = re.compile(r"^\s+(const\s+)?(casadi_real|casadi_int|int|double)\b[^=(){}]*;\s*$")
#: The line :func:`mark_unused_parameters` adds after CasADi's opening comment.
MARK_NOTE = "/* biped_slide.codegen: each parameter a function does not use is cast to void; nothing else changed. */\n"


def mark_unused_parameters(source: str) -> str:
    """CasADi's generated C with ``(void)name;`` for every parameter a function's body does not use.

    CasADi gives every function the same calling convention (``arg, res,
    iw, w, mem``) and ``*_release(int mem)``, whether or not the body uses
    them, so ``-Wextra`` (``-Wunused-parameter``) warns about ``iw``, ``w``
    and ``mem`` of most functions, and CasADi has no option against it.
    This adds, to each function definition whose body never names a
    parameter, one statement casting that parameter to void: after the
    body's leading declarations (the code stays valid C90), or right after
    the brace of a one-line function.  A cast to void evaluates nothing and
    generates no code (tests/test_embedded.py compiles both texts and
    compares the machine code), and no other character of CasADi's text
    changes except one comment line that says so after its opening
    comment.

    Parameters
    ----------
    source : str
        The C source as CasADi wrote it (:func:`casadi_sources`).

    Returns
    -------
    str
        The source with the casts.

    Raises
    ------
    CodegenError
        If a multi-line function has no closing brace at column 0 (CasADi's
        layout changed; the text is not guessed at).
    """
    lines = source.splitlines(keepends=True)
    out: list[str] = []
    i = 0
    while i < len(lines):
        line = lines[i]
        match = _DEFINITION.match(line)
        if match is None:
            out.append(line)
            i += 1
            continue
        names = [re.findall(r"\w+", p)[-1] for p in match["params"].split(",") if p.strip() not in ("", "void")]
        if "}" in match["rest"]:  # a one-line function: ``... f(int x) { return x;}``
            unused = [n for n in names if not re.search(rf"\b{n}\b", match["rest"])]
            casts = "".join(f" (void){n};" for n in unused)
            out.append(match["head"] + casts + match["rest"] + line[match.end("rest") :])
            i += 1
            continue
        end = next((k for k in range(i + 1, len(lines)) if lines[k].rstrip("\r\n") == "}"), None)
        if end is None:
            raise CodegenError(f"generated C: no closing brace at column 0 for {line.strip()!r}")
        body = lines[i + 1 : end]
        text = "".join(body)  # one search per parameter over the whole body (the same answer as line by line)
        unused = [n for n in names if not re.search(rf"\b{n}\b", text)]
        k = 0
        while k < len(body) and _DECLARATION.match(body[k]):
            k += 1
        casts = ["  " + " ".join(f"(void){n};" for n in unused) + "\n"] if unused else []
        out += [line, *body[:k], *casts, *body[k:], lines[end]]
        i = end + 1
    text = "".join(out)
    close = text.find("*/\n")
    if text.startswith("/*") and close >= 0:
        text = text[: close + 3] + MARK_NOTE + text[close + 3 :]
    return text


def find_compiler(cc: str | None = None) -> str | None:
    """The C compiler to use: ``cc``, else ``$CC``, else ``cc``; None if absent."""
    return build.find_compiler(cc)


def library_name() -> str:
    """File name of the shared library on this platform."""
    return build.shared_library_name(LIBRARY_STEM)


def generate(
    out_dir: str | Path,
    functions: Sequence[ca.Function],
    *,
    urdf_sha256: str = "",
    compile: bool = True,
    cc: str | None = None,
    cflags: Sequence[str] = DEFAULT_CFLAGS,
) -> dict:
    """Write sources, header, library and ``manifest.json`` into ``out_dir``.

    Parameters
    ----------
    out_dir : str or Path
        Output directory, created if needed.
    functions : sequence of casadi.Function
        Functions to generate, with dense outputs (see :func:`controller_functions`).
    urdf_sha256 : str
        Hash of the robot description the functions came from (recorded).
    compile : bool
        Build the shared library (needs a C compiler).
    cc : str, optional
        C compiler (default ``$CC`` or ``cc``).
    cflags : sequence of str
        Compiler flags; ``-shared`` and ``-fPIC`` are needed for a library.

    Returns
    -------
    dict
        The manifest that was written.

    Raises
    ------
    CodegenError
        If the directory is not writable, no compiler is found, or the build fails.
    """
    out = prepare_output_dir(out_dir)
    sources = generate_sources(functions)
    for name, data in sources.items():
        write_bytes_atomic(out / name, data)
    manifest: dict = {
        "format": MANIFEST_FORMAT,
        "casadi_version": ca.__version__,
        "urdf_sha256": urdf_sha256,
        "functions": [_signature(fn) for fn in functions],
        "sources": {name: build.sha256(data) for name, data in sources.items()},
        "library": None,
        "compiler": None,
    }
    if compile:
        compile_into_manifest(manifest, out, [f"{LIBRARY_STEM}.c"], library_name(), cc, cflags)
    write_bytes_atomic(out / MANIFEST, (json.dumps(manifest, indent=2, sort_keys=True) + "\n").encode())
    return manifest


def compile_into_manifest(
    manifest: dict, out: Path, sources: Sequence[str], library: str, cc: str | None, cflags: Sequence[str]
) -> None:
    """Build ``out/library`` from ``sources`` (in ``out``) and record it and the compiler in ``manifest``.

    Raises
    ------
    CodegenError
        If no compiler is found or the build fails.
    """
    compiler = build.find_compiler(cc)
    if compiler is None:
        raise CodegenError(f"no C compiler found (tried {cc or os.environ.get('CC') or 'cc'!r}); use --no-compile")
    lib = out / library
    build.compile_shared(list(sources), lib, cwd=out, cc=compiler, cflags=cflags)
    manifest["library"] = {"file": lib.name, "sha256": build.sha256(lib.read_bytes())}
    manifest["compiler"] = {
        "command": Path(compiler).name,
        "version": build.compiler_version(compiler),
        "flags": list(cflags),
    }


# ---------------------------------------------------------------- runtime
_int_t = ctypes.c_longlong  # casadi_int (long long int by default)


class CompiledFunction:
    """A generated C function called through ``ctypes`` on fixed buffers.

    Calling ``f(*inputs)`` copies each input into its buffer, makes one
    foreign call and returns the outputs by name (:attr:`named`, NumPy
    arrays of the output shapes).  The arrays are the function's own
    buffers, overwritten by the next call: copy them to keep them.

    Parameters
    ----------
    lib : ctypes.CDLL
        The loaded library.
    signature : dict
        The function's entry of the manifest.

    Attributes
    ----------
    inputs : list of numpy.ndarray
        The input buffers, in the function's argument order (:attr:`input_names`).
    named_inputs : dict[str, numpy.ndarray]
        The same buffers by argument name.
    named : dict[str, numpy.ndarray]
        The output buffers by output name.
    """

    compiled = True

    def __init__(self, lib: ctypes.CDLL, signature: dict) -> None:
        self.name: str = signature["name"]
        try:
            self._fn = getattr(lib, self.name)
            work = getattr(lib, f"{self.name}_work")
        except AttributeError:
            raise CodegenError(f"library has no function {self.name!r}") from None
        sizes = [_int_t(0) for _ in range(4)]
        work.argtypes = [ctypes.POINTER(_int_t)] * 4
        work(*(ctypes.byref(s) for s in sizes))
        sz_arg, sz_res, sz_iw, sz_w = (int(s.value) for s in sizes)
        self.input_names = [i["name"] for i in signature["inputs"]]
        self.output_names = [o["name"] for o in signature["outputs"]]
        self.inputs = [np.zeros(int(np.prod(i["shape"]))) for i in signature["inputs"]]
        outputs = [np.zeros(tuple(o["shape"]), order="F") for o in signature["outputs"]]
        self.named_inputs = dict(zip(self.input_names, self.inputs, strict=True))
        self.named = dict(zip(self.output_names, outputs, strict=True))
        self._iw = np.zeros(max(sz_iw, 1), dtype=np.int64)
        self._w = np.zeros(max(sz_w, 1))
        self._arg = (ctypes.c_void_p * max(sz_arg, len(self.inputs)))()
        self._res = (ctypes.c_void_p * max(sz_res, len(outputs)))()
        for k, buf in enumerate(self.inputs):
            self._arg[k] = buf.ctypes.data
        for k, buf in enumerate(outputs):
            self._res[k] = buf.ctypes.data
        self._fn.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_int]
        self._fn.restype = ctypes.c_int
        self._call_args = (
            ctypes.addressof(self._arg),
            ctypes.addressof(self._res),
            self._iw.ctypes.data,
            self._w.ctypes.data,
            0,
        )

    def __call__(self, *inputs: object) -> dict[str, np.ndarray]:
        bufs = self.inputs
        if len(inputs) != len(bufs):
            raise CodegenError(f"{self.name} takes {len(bufs)} inputs {self.input_names}, got {len(inputs)}")
        for k in range(len(bufs)):
            bufs[k][:] = inputs[k]
        if self._fn(*self._call_args) != 0:
            raise CodegenError(f"{self.name} returned an error")
        return self.named

    def call_raw(self) -> dict[str, np.ndarray]:
        """Call on the current contents of :attr:`inputs` (no copies, no checks)."""
        self._fn(*self._call_args)
        return self.named


class CasadiFunction:
    """In-process ``casadi.Function`` with the interface of :class:`CompiledFunction`.

    Each call returns new arrays (:attr:`named` holds those of the last call).
    """

    compiled = False

    def __init__(self, fn: ca.Function) -> None:
        self._fn = fn
        self.name = fn.name()
        self.input_names = [fn.name_in(i) for i in range(fn.n_in())]
        self.output_names = [fn.name_out(i) for i in range(fn.n_out())]
        self.inputs = [np.zeros(fn.numel_in(i)) for i in range(fn.n_in())]
        self.named_inputs = dict(zip(self.input_names, self.inputs, strict=True))
        self.named = {name: np.zeros((fn.size1_out(i), fn.size2_out(i))) for i, name in enumerate(self.output_names)}

    def _named(self, values: Sequence[ca.DM]) -> dict[str, np.ndarray]:
        self.named = {name: np.array(x) for name, x in zip(self.output_names, values, strict=True)}
        return self.named

    def __call__(self, *inputs: object) -> dict[str, np.ndarray]:
        if len(inputs) != len(self.inputs):
            raise CodegenError(f"{self.name} takes {len(self.inputs)} inputs {self.input_names}, got {len(inputs)}")
        return self._named(self._fn(*inputs))

    def call_raw(self) -> dict[str, np.ndarray]:
        """Call on the current contents of :attr:`inputs`."""
        return self._named(self._fn(*self.inputs))


@dataclass
class TermLibrary:
    """Generated functions by name, compiled or in-process.

    Attributes
    ----------
    functions : dict[str, CompiledFunction | CasadiFunction]
        By function name (``model_terms``, ``sliding_terms``, ``qp_sliding`` ...).
    compiled : bool
        True when the functions are the compiled C library.
    directory : Path or None
        Where the library lives.
    """

    functions: dict
    compiled: bool
    directory: Path | None = None

    def __getitem__(self, name: str):
        try:
            return self.functions[name]
        except KeyError:
            raise CodegenError(f"no term function {name!r}; have {sorted(self.functions)}") from None

    def __contains__(self, name: str) -> bool:
        return name in self.functions


def _read_manifest(directory: Path) -> dict:
    path = directory / MANIFEST
    if not path.is_file():
        raise CodegenError(f"no {MANIFEST} in {directory}; run 'biped-slide codegen --out {directory}'")
    try:
        manifest = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise CodegenError(f"corrupt {path}: {exc}") from None
    if manifest.get("format") != MANIFEST_FORMAT:
        raise CodegenError(f"{path} has format {manifest.get('format')!r}, expected {MANIFEST_FORMAT}")
    return manifest


def check_library(
    directory: str | Path,
    functions: Sequence[ca.Function],
    sources: dict[str, bytes] | None = None,
    *,
    require_library: bool = True,
) -> list[str]:
    """Problems that make the library in ``directory`` untrustworthy (empty if none).

    Compares the sources the current ``functions`` generate with the
    manifest's source hashes (stale sources), the files on disk with the
    manifest (edited sources), and the library's bytes with its recorded hash
    (corrupt or replaced library).

    Parameters
    ----------
    directory : str or Path
        Directory written by :func:`generate`.
    functions : sequence of casadi.Function
        What the directory must hold.
    sources : dict, optional
        What :func:`generate_sources` already returned for ``functions``.
    require_library : bool
        When True (loading), the manifest must record a library and the
        file must match its hash.  When False (``biped-slide codegen
        --check``, a folder kept in version control), the library is a build
        output: a manifest without one (``--no-compile``) passes, and so does
        a recorded library whose file is absent; a library that is present
        must still match its hash.
    """
    directory = Path(directory)
    try:
        manifest = _read_manifest(directory)
    except CodegenError as exc:
        return [str(exc)]
    problems = []
    if sources is None:
        sources = generate_sources(functions)
    expected = {name: build.sha256(data) for name, data in sources.items()}
    if manifest.get("sources") != expected:
        problems.append("sources differ from what the current model and equations generate (stale)")
    for name, digest in (manifest.get("sources") or {}).items():
        path = directory / name
        if not path.is_file() or build.sha256(path.read_bytes()) != digest:
            problems.append(f"{name} does not match its hash in the manifest")
    lib = manifest.get("library")
    if not lib:
        if require_library:
            problems.append("no compiled library recorded in the manifest")
    else:
        path = directory / lib["file"]
        if not path.is_file():
            if require_library:
                problems.append(f"library {lib['file']} is missing")
        elif build.sha256(path.read_bytes()) != lib["sha256"]:
            problems.append(f"library {lib['file']} does not match its hash in the manifest (corrupt)")
    return problems


def load_library(
    directory: str | Path,
    functions: Sequence[ca.Function],
    *,
    rebuild: bool = True,
    cc: str | None = None,
    cflags: Sequence[str] = DEFAULT_CFLAGS,
    urdf_sha256: str = "",
    sources: dict[str, bytes] | None = None,
) -> TermLibrary:
    """Load the compiled library in ``directory``, checking it first.

    Parameters
    ----------
    directory : str or Path
        Directory written by :func:`generate`.
    functions : sequence of casadi.Function
        What the library must contain (its sources are regenerated to check
        the hashes).
    rebuild : bool
        Rebuild a stale, edited, corrupt or missing library; when False such a
        library is refused with a :class:`CodegenError` that says why.
    cc, cflags, urdf_sha256
        Passed to :func:`generate` on a rebuild.
    sources : dict, optional
        :func:`generate_sources` of ``functions``, if the caller has it.
    """
    directory = Path(directory)
    problems = check_library(directory, functions, sources)
    if problems:
        if not rebuild:
            raise CodegenError(f"refusing compiled terms in {directory}: " + "; ".join(problems))
        generate(directory, functions, urdf_sha256=urdf_sha256, cc=cc, cflags=cflags)
        problems = check_library(directory, functions, sources)
        if problems:  # pragma: no cover - a fresh build is consistent
            raise CodegenError(f"rebuilt library in {directory} is still inconsistent: " + "; ".join(problems))
    manifest = _read_manifest(directory)
    lib = build.load_library(directory / manifest["library"]["file"])
    funcs = {sig["name"]: CompiledFunction(lib, sig) for sig in manifest["functions"]}
    return TermLibrary(funcs, compiled=True, directory=directory)


def default_cache_dir() -> Path:
    """Cache for runtime builds: ``$BIPED_SLIDE_CACHE`` or ``~/.cache/biped_slide``."""
    return build.default_cache_dir()


def load_functions(
    functions: Sequence[ca.Function],
    *,
    cache_dir: str | Path | None = None,
    cc: str | None = None,
    prefer_compiled: bool = True,
    urdf_sha256: str = "",
    label: str = "terms",
) -> TermLibrary:
    """``functions`` compiled into one library when possible, in-process CasADi otherwise.

    The library is built on first use into ``cache_dir`` (default
    :func:`default_cache_dir`) under a folder named by the sources' hash, so
    different robots, equations and constraint sets never share a build.
    Without a C compiler a ``RuntimeWarning`` is issued and the in-process
    CasADi functions are returned (same values, about 20 times slower a call).
    """
    if prefer_compiled and build.find_compiler(cc) is None:
        warnings.warn(
            f"no C compiler found: using in-process CasADi for the controller {label} (slower)",
            RuntimeWarning,
            stacklevel=2,
        )
        prefer_compiled = False
    if not prefer_compiled:
        return TermLibrary({fn.name(): CasadiFunction(fn) for fn in functions}, compiled=False)
    sources = generate_sources(functions)
    digest = build.cache_key(list(sources.values()))
    directory = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    return load_library(directory / digest, functions, rebuild=True, cc=cc, urdf_sha256=urdf_sha256, sources=sources)


def load_terms(
    model: BipedModel,
    equations: Sequence[ConvergenceEquation] | None = None,
    *,
    extra_functions: Sequence[ca.Function] = (),
    cache_dir: str | Path | None = None,
    cc: str | None = None,
    prefer_compiled: bool = True,
) -> TermLibrary:
    """The model's and the equations' terms (:func:`term_functions`), plus ``extra_functions``, in one library.

    See :func:`load_functions` for the cache and the fallback without a C compiler.
    """
    functions = [*term_functions(model, equations), *extra_functions]
    return load_functions(
        functions,
        cache_dir=cache_dir,
        cc=cc,
        prefer_compiled=prefer_compiled,
        urdf_sha256=build.sha256(model.urdf_path.read_bytes()),
    )
