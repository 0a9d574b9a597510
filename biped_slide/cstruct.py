"""C structs shared by C and Python, each defined once: the ``ctypes`` class and the C declaration from one list.

A struct that C code and Python both read (the compiled engines' worlds and
loops, the buffers of a loop in C) is a :class:`CStruct`: its name and its
fields in order, each a name and a C type.  :meth:`CStruct.ctypes` builds the
``ctypes.Structure`` Python fills, :meth:`CStruct.declaration` the C
``typedef struct {...} name;``, and a :class:`CHeader` writes the
declarations of a build into a generated header that the C sources include
(:func:`write_headers`), so the two sides cannot drift apart.

A field's C type is one of

* a string: a scalar (``double``, ``int``, ``long``, ``long long``,
  ``size_t``, ...), a pointer (``double *``, ``const int *``, ``char *``,
  ``void *``; a ``void *`` in ``ctypes``), a function pointer written with an
  empty declarator (``int (*)(void *state, double x)``; a ``void *`` in
  ``ctypes``), or either with a fixed length (``double[2]``);
* a :class:`CStruct`, held by value;
* a :class:`CPointer` to a :class:`CStruct` (:meth:`CStruct.pointer`), a
  ``ctypes.POINTER`` of its class;
* a :class:`CTypedef`, a named C type (a function pointer's, say) the header
  declares before the structs that use it.

The layout the compiler gives a declaration is that of the ``ctypes`` class
on the platforms ``ctypes`` describes correctly; ``tests/test_cstruct.py``
compiles each struct and compares.  A header may also define, for the
library that includes it, a function per struct that writes its size and
its fields' offsets (:meth:`CHeader.text`'s layout functions), so that a
loaded library can be checked against ``ctypes`` (:func:`check_layout`).
"""

from __future__ import annotations

import ctypes
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

from biped_slide.build import cache_key, default_cache_dir
from biped_slide.errors import CodegenError
from biped_slide.files import write_bytes_atomic

#: The C scalar types a field may have, and their ``ctypes`` types.
SCALARS: dict[str, Any] = {
    "char": ctypes.c_char,
    "signed char": ctypes.c_byte,
    "unsigned char": ctypes.c_ubyte,
    "short": ctypes.c_short,
    "unsigned short": ctypes.c_ushort,
    "int": ctypes.c_int,
    "unsigned int": ctypes.c_uint,
    "long": ctypes.c_long,
    "unsigned long": ctypes.c_ulong,
    "long long": ctypes.c_longlong,
    "unsigned long long": ctypes.c_ulonglong,
    "float": ctypes.c_float,
    "double": ctypes.c_double,
    "size_t": ctypes.c_size_t,
    "int32_t": ctypes.c_int32,
    "int64_t": ctypes.c_int64,
    "uint32_t": ctypes.c_uint32,
    "uint64_t": ctypes.c_uint64,
}

_ARRAY = re.compile(r"^(?P<element>.*\S)\s*\[(?P<length>\d+)\]$")
_FUNCTION = re.compile(r"\(\s*\*\s*\)")
_IDENTIFIER = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


@dataclass(frozen=True)
class CTypedef:
    """A named C type: ``typedef <ctype> <name>;`` in the header, the ``ctypes`` type of ``ctype`` in Python.

    Attributes
    ----------
    name : str
        The C name.
    ctype : str
        The C type it names, as a field's string type (``long long``, ``int (*)(void *state)``).
    doc : str
        A comment above the typedef.
    """

    name: str
    ctype: str
    doc: str = ""

    def declaration(self) -> str:
        """The C ``typedef`` (with its comment)."""
        return _comment(self.doc) + f"typedef {_declarator(self.ctype, self.name)};\n"


@dataclass(frozen=True)
class CPointer:
    """A pointer to a :class:`CStruct` (``const`` or not): a ``ctypes.POINTER`` of its class."""

    target: CStruct
    const: bool = False


@dataclass(frozen=True, eq=False)
class CStruct:
    """A C struct defined once for C and Python: its C name and its fields in order.

    Parameters
    ----------
    name : str
        The C type name (``typedef struct {...} name;``); also the ``ctypes`` class's name.
    fields : sequence of tuple
        (name, C type) or (name, C type, comment), in the order of the struct (see the module's
        description for the C types).
    doc : str
        What the struct is: the C comment above it and the ``ctypes`` class's docstring.

    Raises
    ------
    ValueError
        For a name that is not a C identifier, a repeated field or a C type this module does not know.
    """

    name: str
    fields: tuple[Field, ...]
    doc: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "fields", tuple(tuple(f) for f in self.fields))
        names = [f[0] for f in self.fields]
        for name in [self.name, *names]:
            if not _IDENTIFIER.match(name):
                raise ValueError(f"{name!r} is not a C identifier (struct {self.name})")
        if len(set(names)) != len(names):
            raise ValueError(f"struct {self.name} repeats a field: {names}")
        for f in self.fields:
            _ctypes_of(f[1])  # raises for an unknown type

    @property
    def field_names(self) -> tuple[str, ...]:
        """The fields' names, in order."""
        return tuple(f[0] for f in self.fields)

    def pointer(self, const: bool = False) -> CPointer:
        """A field type: a pointer to this struct."""
        return CPointer(self, const)

    def ctypes(self) -> type[ctypes.Structure]:
        """The ``ctypes.Structure`` subclass of this struct (one class per struct, built on first use)."""
        return self._class

    @cached_property
    def _class(self) -> type[ctypes.Structure]:
        fields = [(f[0], _ctypes_of(f[1])) for f in self.fields]
        namespace = {"_fields_": fields, "__doc__": self.doc or None, "__module__": __name__}
        return type(self.name, (ctypes.Structure,), namespace)

    def declaration(self) -> str:
        """The C declaration ``typedef struct {...} name;``, each field with its comment."""
        lines = [_comment(self.doc) + "typedef struct {"]
        for f in self.fields:
            text = f"    {_declaration_of(f[1], f[0])};"
            if len(f) == 3 and f[2]:
                text += f"  /* {f[2]} */"
            lines.append(text)
        lines.append(f"}} {self.name};")
        return "\n".join(lines) + "\n"

    def layout(self) -> list[int]:
        """The size of the ``ctypes`` class, then each field's offset in it, in order."""
        cls = self.ctypes()
        return [ctypes.sizeof(cls), *(getattr(cls, name).offset for name in self.field_names)]

    def layout_function(self) -> str:
        """C of ``int <name>_layout(size_t *out, int room)``: :meth:`layout` as the compiler lays the struct out.

        It writes at most ``room`` values and returns how many there are.
        """
        values = ",\n".join(
            [f"        sizeof({self.name})", *(f"        offsetof({self.name}, {n})" for n in self.field_names)]
        )
        return (
            f"/* sizeof({self.name}), then the offset of each of its fields: at most room of them into out; their"
            f" number. */\nint {self.name}_layout(size_t *out, int room) {{\n"
            f"    const size_t layout[] = {{\n{values},\n    }};\n"
            "    int n = (int)(sizeof layout / sizeof layout[0]);\n"
            "    for (int k = 0; k < n && k < room; k++) out[k] = layout[k];\n"
            "    return n;\n}\n"
        )

    def uses(self) -> list[CStruct | CTypedef]:
        """The structs (by value or pointer) and typedefs its fields name, in the fields' order."""
        out: list[CStruct | CTypedef] = []
        for f in self.fields:
            t = f[1].target if isinstance(f[1], CPointer) else f[1]
            if isinstance(t, CStruct | CTypedef) and t not in out:
                out.append(t)
        return out


#: A field's C type (see the module's description).
CType = str | CStruct | CPointer | CTypedef
#: A field: (name, C type) or (name, C type, comment).
Field = tuple[str, CType] | tuple[str, CType, str]


@dataclass(frozen=True)
class CHeader:
    """A generated C header: defines, typedefs and struct declarations, and layout functions of its library.

    Attributes
    ----------
    name : str
        The file name (``bs_native_layout.h``).
    items : sequence of CTypedef or CStruct
        Declared in this order (a struct after the ones it holds or points to, unless an
        included header declares them).
    doc : str
        The header's opening comment (after a line saying it is generated and from where).
    source : str
        The Python module that defines it, for that line.
    includes : sequence of str
        Headers included first: ``<stddef.h>`` always; ``"name.h"`` or ``<name.h>`` as written.
    defines : mapping of str to int
        ``#define NAME value`` lines, before the types.
    layouts : sequence of CStruct
        Structs whose layout function (:meth:`CStruct.layout_function`) the header defines: include
        such a header in one C file of one library only.
    """

    name: str
    items: tuple[CTypedef | CStruct, ...]
    doc: str = ""
    source: str = ""
    includes: tuple[str, ...] = ()
    defines: Mapping[str, int] = field(default_factory=dict)
    layouts: tuple[CStruct, ...] = ()

    def text(self) -> str:
        """The header's C text."""
        guard = re.sub(r"[^A-Za-z0-9]", "_", self.name).upper()
        made = f"Generated by {self.source} (biped_slide.cstruct): do not edit."
        parts = [_comment(made + ("\n" + self.doc if self.doc else "")) + f"#ifndef {guard}\n#define {guard}\n"]
        parts.append("\n".join(f"#include {i}" for i in ("<stddef.h>", *self.includes)) + "\n")
        if self.defines:
            parts.append("\n".join(f"#define {k} {v}" for k, v in self.defines.items()) + "\n")
        parts += [item.declaration() for item in self.items]
        parts += [s.layout_function() for s in self.layouts]
        parts.append(f"#endif /* {guard} */\n")
        return "\n".join(parts)


def write_headers(headers: Sequence[CHeader], cache_dir: str | Path | None = None) -> Path:
    """The folder that holds these generated headers, written once per content; pass it as an include dir.

    The folder is ``<cache>/layout-<key>``, the key the hash of the headers'
    names and texts, so that different definitions never share one.
    """
    texts = {h.name: h.text().encode() for h in headers}
    key = cache_key([part for name, text in texts.items() for part in (name.encode(), text)])
    folder = (Path(cache_dir) if cache_dir is not None else default_cache_dir()) / f"layout-{key}"
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CodegenError(f"cannot create build cache {folder}: {exc.strerror or exc}") from None
    for name, text in texts.items():
        path = folder / name
        if not (path.is_file() and path.read_bytes() == text):
            write_bytes_atomic(path, text)
    return folder


def check_layout(lib: Any, struct: CStruct, where: object = "the library") -> None:
    """Check the library's ``<name>_layout`` (a header's layout function) against the ``ctypes`` class.

    Raises
    ------
    CodegenError
        When the compiled struct's size or a field's offset differs from that of :meth:`CStruct.ctypes`.
    """
    function = getattr(lib, f"{struct.name}_layout")
    function.argtypes = [ctypes.c_void_p, ctypes.c_int]
    function.restype = ctypes.c_int
    py_side = struct.layout()
    out = (ctypes.c_size_t * len(py_side))()
    n = function(out, len(out))
    c_side = list(out[: min(n, len(out))]) + (["..."] if n > len(out) else [])
    if c_side != py_side:
        raise CodegenError(f"{where}: the struct layout of {struct.name} {c_side} differs from ctypes' {py_side}")


def _comment(text: str) -> str:
    """``text`` as a C comment (one line, or lines behind `` * ``), or nothing for no text."""
    lines = [line.rstrip() for line in text.strip().splitlines()]
    if not lines:
        return ""
    if len(lines) == 1:
        return f"/* {lines[0]} */\n"
    return "/* " + "\n".join(lines[:1] + [f" * {line}" if line else " *" for line in lines[1:]]) + " */\n"


def _array(ctype: str) -> tuple[str, int] | None:
    m = _ARRAY.match(ctype.strip())
    return (m["element"], int(m["length"])) if m else None


def _ctypes_of(ctype: CType) -> Any:
    """The ``ctypes`` type of a field's C type."""
    if isinstance(ctype, CStruct):
        return ctype.ctypes()
    if isinstance(ctype, CPointer):
        return ctypes.POINTER(ctype.target.ctypes())
    if isinstance(ctype, CTypedef):
        return _ctypes_of(ctype.ctype)
    if not isinstance(ctype, str):
        raise ValueError(f"not a C type: {ctype!r}")
    array = _array(ctype)
    if array is not None:
        return _ctypes_of(array[0]) * array[1]
    text = " ".join(ctype.split())
    if _FUNCTION.search(text) or text.endswith("*"):
        return ctypes.c_void_p
    base = text.removeprefix("const ")
    if base not in SCALARS:
        raise ValueError(f"unknown C type {ctype!r} (a CTypedef names a type of its own)")
    return SCALARS[base]


def _declarator(ctype: str, name: str) -> str:
    """C declaring ``name`` of the string type ``ctype``."""
    array = _array(ctype)
    if array is not None:
        if _FUNCTION.search(array[0]):
            raise ValueError(f"an array of function pointers needs a CTypedef: {ctype!r}")
        return _declarator(array[0], f"{name}[{array[1]}]")
    text = " ".join(ctype.split())
    if _FUNCTION.search(text):
        return _FUNCTION.sub(f"(*{name})", text, count=1)
    return f"{text}{name}" if text.endswith("*") else f"{text} {name}"


def _declaration_of(ctype: CType, name: str) -> str:
    """C declaring the field ``name`` of type ``ctype``."""
    if isinstance(ctype, CStruct | CTypedef):
        return _declarator(ctype.name, name)
    if isinstance(ctype, CPointer):
        return f"{'const ' if ctype.const else ''}{ctype.target.name} *{name}"
    return _declarator(ctype, name)
