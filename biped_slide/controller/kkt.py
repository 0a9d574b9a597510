"""The compiled KKT polish and stack check of the QP (``kkt.c``), loaded through ``ctypes``.

``kkt.c`` is a small hand-written C file (the only one in biped_slide that
CasADi does not generate).  It does, without allocating, what
``WholeBodyQP._polish_numpy`` and ``WholeBodyQP._finite_numpy`` do with
NumPy: the active-set KKT solve that makes the QP's answer bit-for-bit
reproducible, with its acceptance tests, and the finiteness check of the
stacks.  About 1 us a call, against about 30 us for the NumPy version
(dozens of small array operations).

It is compiled on first use into the term cache
(:func:`biped_slide.codegen.default_cache_dir`), in a folder named by the
source's hash; :func:`library` returns None (and the QP uses the NumPy
version) when there is no C compiler or the build fails.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import subprocess
import warnings
from functools import cache
from pathlib import Path

from biped_slide.codegen import default_cache_dir, find_compiler

SOURCE = Path(__file__).with_name("kkt.c")
CFLAGS: tuple[str, ...] = ("-O2", "-fPIC", "-shared")


def build(cache_dir: str | Path | None = None, cc: str | None = None) -> Path:
    """Compile ``kkt.c`` into ``cache_dir`` (once per source hash); return the library path.

    Raises
    ------
    RuntimeError
        If there is no C compiler or the build fails.
    """
    source = SOURCE.read_bytes()
    digest = hashlib.sha256(source + " ".join(CFLAGS).encode()).hexdigest()[:16]
    directory = (Path(cache_dir) if cache_dir is not None else default_cache_dir()) / f"kkt-{digest}"
    lib = directory / "libbs_kkt.so"
    if lib.is_file():
        return lib
    compiler = find_compiler(cc)
    if compiler is None:
        raise RuntimeError("no C compiler found")
    directory.mkdir(parents=True, exist_ok=True)
    tmp = directory / f"libbs_kkt.so.{os.getpid()}.tmp"  # another process may build at the same time
    proc = subprocess.run(
        [compiler, *CFLAGS, "-o", str(tmp), str(SOURCE), "-lm"], capture_output=True, text=True, check=False
    )
    if proc.returncode != 0:
        tmp.unlink(missing_ok=True)
        raise RuntimeError(f"C compiler failed on {SOURCE.name}: {(proc.stderr.strip().splitlines() or [''])[0]}")
    os.replace(tmp, lib)
    return lib


@cache
def library() -> ctypes.CDLL | None:
    """The loaded helper library, built if needed; None (with a warning) when it cannot be built."""
    try:
        lib = ctypes.CDLL(str(build()))
    except (OSError, RuntimeError) as exc:
        warnings.warn(f"compiled KKT polish unavailable ({exc}); using the NumPy version", RuntimeWarning, stacklevel=2)
        return None
    for fn in (lib.bs_kkt_polish, lib.bs_kkt_hot):
        fn.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_double]
        fn.restype = ctypes.c_int
    lib.bs_stacks_ok.argtypes = [ctypes.c_void_p, ctypes.c_void_p]
    lib.bs_stacks_ok.restype = ctypes.c_int
    return lib
