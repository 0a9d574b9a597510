"""Building and loading compiled C: compiler discovery, flags, the cache, hashing and ``ctypes`` loading.

Every piece of compiled code in biped_slide goes through here: the
generated term library (:mod:`biped_slide.codegen`), the compiled QP
assembly and the KKT polish of the controller.  A build is keyed by the
SHA-256 of its sources and flags, so different robots, equations or
constraint sets never share a library, and a library is built once per
cache.  The output is written to a temporary name and renamed into place,
so that two processes building the same library at once both end with a
whole file.
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
from collections.abc import Sequence
from pathlib import Path

from biped_slide.errors import CodegenError

#: Default compiler flags of a shared library (position independent, optimised).
DEFAULT_CFLAGS: tuple[str, ...] = ("-O2", "-fPIC", "-shared")


def sha256(data: bytes) -> str:
    """Hex SHA-256 of ``data``."""
    return hashlib.sha256(data).hexdigest()


def find_compiler(cc: str | None = None) -> str | None:
    """The C compiler to use: ``cc``, else ``$CC``, else ``cc``; its path, or None if absent."""
    candidate = cc or os.environ.get("CC") or "cc"
    return shutil.which(candidate)


def compiler_version(compiler: str) -> str:
    """First line of ``compiler --version``."""
    try:
        out = subprocess.run([compiler, "--version"], capture_output=True, text=True, timeout=30, check=False)
    except OSError as exc:
        raise CodegenError(f"cannot run C compiler {compiler!r}: {exc}") from None
    text = out.stdout or out.stderr
    return text.splitlines()[0].strip() if text else "unknown"


def shared_library_name(stem: str) -> str:
    """File name of a shared library on this platform (``libSTEM.so`` or ``libSTEM.dylib``)."""
    return f"lib{stem}.dylib" if os.uname().sysname == "Darwin" else f"lib{stem}.so"


def default_cache_dir() -> Path:
    """Cache for runtime builds: ``$BIPED_SLIDE_CACHE`` or ``~/.cache/biped_slide``."""
    env = os.environ.get("BIPED_SLIDE_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "biped_slide"


def cache_key(parts: Sequence[bytes], flags: Sequence[str] = ()) -> str:
    """A short key (16 hex digits) naming a build of these sources and flags."""
    return sha256(b"".join(parts) + " ".join(flags).encode())[:16]


def compile_shared(
    sources: Sequence[str | Path],
    output: Path,
    *,
    cwd: Path | None = None,
    cc: str | None = None,
    cflags: Sequence[str] = DEFAULT_CFLAGS,
    include_dirs: Sequence[str | Path] = (),
    libraries: Sequence[str] = ("m",),
) -> list[str]:
    """Compile ``sources`` into the shared library ``output``; return the command that ran.

    The library is written to a temporary file beside ``output`` and renamed
    into place.  Relative source paths are taken in ``cwd``.

    Raises
    ------
    CodegenError
        If no compiler is found or the build fails (the message holds the
        command and the compiler's first line of error).
    """
    compiler = find_compiler(cc)
    if compiler is None:
        raise CodegenError(f"no C compiler found (tried {cc or os.environ.get('CC') or 'cc'!r})")
    output = Path(output)
    tmp = output.with_name(f"{output.name}.{os.getpid()}.tmp")
    where = Path(cwd) if cwd is not None else output.parent
    cmd = [
        compiler,
        *cflags,
        *(f"-I{d}" for d in include_dirs),
        "-o",
        str(tmp if cwd is None else os.path.relpath(tmp, where)),
        *(str(s) for s in sources),
        *(f"-l{lib}" for lib in libraries),
    ]
    proc = subprocess.run(cmd, cwd=where, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        tmp.unlink(missing_ok=True)
        first = (proc.stderr.strip().splitlines() or ["(no output)"])[0]
        raise CodegenError(f"C compiler failed ({' '.join(cmd)}): {first}")
    os.replace(tmp, output)
    return cmd


def cached_library(
    stem: str,
    source: Path,
    *,
    cache_dir: str | Path | None = None,
    cc: str | None = None,
    cflags: Sequence[str] = DEFAULT_CFLAGS,
    include_dirs: Sequence[str | Path] = (),
    libraries: Sequence[str] = ("m",),
    headers: Sequence[Path] = (),
) -> Path:
    """The library built from one C file, compiled once per source hash into the cache.

    ``headers`` are the files it includes from ``include_dirs`` (their
    contents are part of the hash).  Returns the path of
    ``<cache>/<stem>-<key>/lib<stem>.so``, building it first if it is not there.
    """
    sources = [source.read_bytes(), *(Path(h).read_bytes() for h in headers)]
    key = cache_key(sources, [*cflags, *map(str, include_dirs), *libraries])
    directory = (Path(cache_dir) if cache_dir is not None else default_cache_dir()) / f"{stem}-{key}"
    lib = directory / shared_library_name(stem)
    if lib.is_file():
        return lib
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CodegenError(f"cannot create build cache {directory}: {exc.strerror or exc}") from None
    compile_shared([source.resolve()], lib, cc=cc, cflags=cflags, include_dirs=include_dirs, libraries=libraries)
    return lib


def load_library(path: Path) -> ctypes.CDLL:
    """Load a shared library with ``ctypes``; a :class:`CodegenError` names it if that fails."""
    try:
        return ctypes.CDLL(str(Path(path).resolve()))
    except OSError as exc:
        raise CodegenError(f"cannot load {path}: {exc}") from None
