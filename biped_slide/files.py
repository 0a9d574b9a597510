"""Output folders: created, checked writable, or refused with a one-line reason."""

from __future__ import annotations

import os
from pathlib import Path

from biped_slide.errors import OutputError


def prepare_output_dir(path: str | Path) -> Path:
    """Create ``path`` (and its parents) if needed and check it is a writable directory.

    Raises
    ------
    OutputError
        Naming the folder and the reason (it cannot be created, is a file, or is not writable).
    """
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise OutputError(f"output path {out} is not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create output directory {out}: {exc.strerror or exc}") from None
    if not out.is_dir():
        raise OutputError(f"output path {out} is not a directory")
    if not os.access(out, os.W_OK | os.X_OK):
        raise OutputError(f"output directory {out} is not writable")
    return out


def write_bytes_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename (no half-written file).

    The temporary name holds the process id, so that processes writing the
    same file at once (a shared build cache) each rename a whole file.
    """
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, path)
    except OSError as exc:
        raise OutputError(f"cannot write {path}: {exc.strerror or exc}") from None
