"""Objects by reference: ``module:attribute`` or ``file.py:attribute``, the way configs name a researcher's code.

A config names an equation, a constraint class or a factory by a string, so
that a researcher's own code runs in closed loop without any edit to
biped_slide:

* ``package.module:name`` imports ``package.module`` and takes ``name``
  (dotted names reach into the module: ``module:Class.factory``);
* ``path/to/file.py:name`` loads that file (relative to the current folder);
* ``module:name`` where ``module`` is not importable but ``module.py`` is in
  the current folder loads that file, so that ``--set
  standing.equation=mymodule:factory`` works from the folder that holds
  ``mymodule.py``.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import sys
from pathlib import Path
from types import ModuleType
from typing import Any

from biped_slide.errors import BipedSlideError


class UnresolvedReferenceError(BipedSlideError):
    """A reference that names nothing importable."""


def is_reference(text: str) -> bool:
    """True when ``text`` has the form ``module:attribute`` (not a shipped name)."""
    return ":" in text


def _load_file(path: Path, key: str) -> ModuleType:
    path = path.resolve()
    name = f"biped_slide_user_{path.stem}_{hashlib.sha256(str(path).encode()).hexdigest()[:12]}"
    module = sys.modules.get(name)
    if module is not None:
        return module
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise UnresolvedReferenceError(f"{key}: cannot load {str(path)!r} as a Python module")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except Exception as exc:
        del sys.modules[name]
        raise UnresolvedReferenceError(f"{key}: {path.name} raised {type(exc).__name__}: {exc}") from None
    return module


def _module(target: str, key: str) -> ModuleType:
    if target.endswith(".py") or "/" in target:
        path = Path(target)
        if not path.is_file():
            raise UnresolvedReferenceError(f"{key}: no file {target!r}")
        return _load_file(path, key)
    try:
        return importlib.import_module(target)
    except ModuleNotFoundError as exc:
        local = Path.cwd() / (target.replace(".", "/") + ".py")
        if exc.name == target.split(".")[0] and local.is_file():
            return _load_file(local, key)
        raise UnresolvedReferenceError(f"{key}: cannot import {target!r}: {exc}") from None
    except Exception as exc:
        raise UnresolvedReferenceError(f"{key}: importing {target!r} raised {type(exc).__name__}: {exc}") from None


def load_object(reference: str, key: str = "reference") -> Any:
    """The object a reference ``module:attribute`` names.

    Parameters
    ----------
    reference : str
        ``package.module:name``, ``path/to/file.py:name`` or ``module:name``
        with ``module.py`` in the current folder.
    key : str
        Where the reference comes from (a config key), for the error message.

    Raises
    ------
    BipedSlideError
        One line naming the key, the reference and why it names nothing.
    """
    target, sep, attribute = str(reference).rpartition(":")
    if not sep or not target or not attribute:
        raise UnresolvedReferenceError(
            f"{key}: {reference!r} is not a reference 'module:attribute' or 'file.py:attribute'"
        )
    obj: Any = _module(target, key)
    for part in attribute.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise UnresolvedReferenceError(f"{key}: {target!r} has no attribute {attribute!r}") from None
    return obj
