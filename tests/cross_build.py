"""Cross builds of the C tick (codegen/controller): aarch64 Linux under qemu, and a Cortex-M7 with a double FPU.

Used by tests/test_embedded.py and runnable as ``python -m tests.cross_build`` (it prints what the tests measure):

* :func:`build_aarch64` cross-compiles the example with the shipped Makefile
  (``make CC=aarch64-linux-gnu-gcc CFLAGS=...``, linked ``-static``) and
  :func:`replay_aarch64` runs it under ``qemu-aarch64`` on the recorded input
  of tests/tick_example.py, whose :func:`~tests.tick_example.compare` judges it;
* :func:`build_cortex_m7` compiles the library sources (not main.c) for
  ``-mcpu=cortex-m7 -mfpu=fpv5-d16 -mfloat-abi=hard`` with ``-Werror
  -fstack-usage`` (and ``-fcallgraph-info=su``: each function's frame and
  its calls), and links them with a tiny main that puts the state in a static
  buffer (``bs_tick_init``) and calls ``bs_tick_step``, with newlib's
  ``--specs=nosys.specs`` and ``--gc-sections``;
* :func:`code_size` reads ``arm-none-eabi-size``, :func:`undefined_symbols`
  ``arm-none-eabi-nm``, and :func:`stack_report` the call graph: the frames
  of the functions ``bs_tick_step`` reaches and its worst chain (the largest
  sum of frames along a path of calls).

The toolchains are Debian's ``gcc-aarch64-linux-gnu``, ``qemu-user`` and
``gcc-arm-none-eabi`` (.ci/run installs them).  :func:`require` skips a test
without them, or fails it when ``BIPED_SLIDE_REQUIRE_CROSS=1`` (CI).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tests import tick_example

#: The committed C tick (biped-slide codegen --controller --no-compile --out codegen/controller).
FOLDER = tick_example.FOLDER
EXAMPLE = "bs_tick_example"
AARCH64_CC = "aarch64-linux-gnu-gcc"
QEMU_AARCH64 = "qemu-aarch64"
ARM_CC = "arm-none-eabi-gcc"
ARM_SIZE = "arm-none-eabi-size"
ARM_NM = "arm-none-eabi-nm"
#: What .ci/run installs (Debian package names).
PACKAGES = "gcc-aarch64-linux-gnu qemu-user gcc-arm-none-eabi"
#: The Cortex-M7 target with its double-precision FPU, and the warnings every source must pass.
M7_FLAGS: tuple[str, ...] = ("-mcpu=cortex-m7", "-mfpu=fpv5-d16", "-mfloat-abi=hard", "-mthumb", "-O2", "-std=c11",
                             "-Wall", "-Wextra", "-pedantic", "-Werror")  # fmt: skip
#: Two aarch64 builds of the example: the Makefile's own flags (GNU C, where GCC contracts a*b+c into one fused
#: multiply-add on aarch64) and ISO C11 with every warning an error (no contraction).
AARCH64_CFLAGS: dict[str, str] = {
    "gnu": "-O2 -static",
    "iso": "-O2 -static -std=c11 -Wall -Wextra -pedantic -Werror",
}
#: Functions the step may call outside the library: <string.h>'s copies and <math.h>'s functions.
STEP_EXTERNALS = frozenset(
    {"memcpy", "memmove", "memset"}
    | {"sqrt", "hypot", "sin", "cos", "tan", "asin", "acos", "atan", "atan2", "exp", "expm1", "log", "log1p", "pow",
       "fabs", "floor", "ceil", "fmod", "fmin", "fmax", "copysign", "tanh", "sinh", "cosh", "cbrt", "round", "trunc"}
)  # fmt: skip
#: Functions that allocate: only bs_tick_create and bs_tick_destroy may call them.
ALLOCATION = frozenset({"malloc", "calloc", "realloc", "free", "_malloc_r", "_calloc_r", "_free_r", "_sbrk"})
#: Functions that do I/O or stop the program (newlib's crt0 calls ``exit`` after main, so it is not among them).
IO = frozenset({"printf", "fprintf", "sprintf", "snprintf", "puts", "putchar", "fputs", "fwrite", "fopen", "fclose",
                "fread", "fgets", "perror", "abort", "_printf_r", "_vfprintf_r", "_write"})  # fmt: skip
#: The tiny main of the Cortex-M7 link: the state in a static buffer, no allocation, no I/O.
M7_MAIN = """\
#include "bs_tick.h"

static double state[4096]; /* 32 KiB, checked against bs_tick_size() */

int main(void)
{
    static const double q[BS_NQ], v[BS_NQ], force[2];
    double tau[BS_NACT];
    bs_tick *s;
    if (bs_tick_size() > sizeof state) return 1;
    s = bs_tick_init(state, &bs_tick_default_params);
    return s ? bs_tick_step(s, q, v, force, 0.0, tau, 0) : 1;
}
"""


def library_sources(folder: Path = FOLDER) -> list[str]:
    """The library's sources, as the shipped Makefile lists them (``SOURCES = ...``)."""
    text = (folder / "Makefile").read_text()
    match = re.search(r"^SOURCES = (.+)$", text, re.MULTILINE)
    if match is None:
        raise RuntimeError(f"no SOURCES line in {folder / 'Makefile'}")
    return match[1].split()


def missing(tools: Iterable[str]) -> list[str]:
    """The tools of ``tools`` that are not on PATH."""
    return [t for t in tools if shutil.which(t) is None]


def require(*tools: str) -> None:
    """Skip the calling test when a tool is absent, or fail it when ``BIPED_SLIDE_REQUIRE_CROSS=1`` (CI)."""
    import pytest

    absent = missing(tools)
    if not absent:
        return
    hint = f"{', '.join(absent)} not found (apt-get install -y {PACKAGES})"
    if os.environ.get("BIPED_SLIDE_REQUIRE_CROSS") == "1":
        pytest.fail(f"BIPED_SLIDE_REQUIRE_CROSS=1 but {hint}")
    pytest.skip(f"{hint}; with BIPED_SLIDE_REQUIRE_CROSS=1 this fails")


def _run(cmd: Sequence[str], cwd: Path) -> subprocess.CompletedProcess:
    proc = subprocess.run(list(cmd), cwd=cwd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed in {cwd}:\n{proc.stdout}{proc.stderr}".strip())
    return proc


# ---------------------------------------------------------------- aarch64
def build_aarch64(work: Path, cflags: str = AARCH64_CFLAGS["gnu"], folder: Path = FOLDER) -> Path:
    """Copy ``folder`` into ``work`` and cross-compile its example with its Makefile; the example's path."""
    tick_example.complete_folder(work, folder)
    _run(["make", f"CC={AARCH64_CC}", f"CFLAGS={cflags}"], work)
    return work / EXAMPLE


def replay_aarch64(example: Path, work: Path) -> tuple[np.ndarray, dict]:
    """Run the aarch64 example under qemu on the recorded input (as :func:`tests.tick_example.replay` runs the
    native one); (its output rows, its timing line, in emulated time)."""
    mode, mu = (tick_example.DATA / "tick_log_start.txt").read_text().split()
    out = work / "torques.csv"
    proc = _run([QEMU_AARCH64, str(example), str(tick_example.DATA / "tick_log_input.csv"), str(out), mode, mu, "1"],
                work)  # fmt: skip
    return np.loadtxt(out, delimiter=",", skiprows=1, ndmin=2), json.loads(proc.stdout)


# ---------------------------------------------------------------- Cortex-M7
@dataclass
class M7Build:
    """The Cortex-M7 build of the library.

    Attributes
    ----------
    work : Path
        Where it was built.
    objects : list of Path
        One object per library source.
    image : Path
        The linked image (the tiny main, the objects, newlib's libm and crt).
    """

    work: Path
    objects: list[Path]
    image: Path


def build_cortex_m7(work: Path, folder: Path = FOLDER) -> M7Build:
    """Compile the library sources of ``folder`` for the Cortex-M7 (:data:`M7_FLAGS`, ``-fstack-usage``) and link
    them with :data:`M7_MAIN`.

    Each source is compiled on its own with ``-fstack-usage -fcallgraph-info=su`` (``.su`` and ``.ci`` files beside
    the object) and ``-ffunction-sections -fdata-sections``, so that the link (``--specs=nosys.specs
    -Wl,--gc-sections``) keeps only what the main reaches: ``bs_tick_init`` and ``bs_tick_step``.
    """
    tick_example.complete_folder(work, folder)
    (work / "m7_main.c").write_text(M7_MAIN)
    per_source = [*M7_FLAGS, "-fstack-usage", "-fcallgraph-info=su", "-ffunction-sections", "-fdata-sections"]
    sources = [*library_sources(folder), "bs_tick_params.c"]  # the library and the configured parameters
    procs = [subprocess.Popen([ARM_CC, *per_source, "-c", src, "-o", Path(src).with_suffix(".o").name], cwd=work,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
             for src in [*sources, "m7_main.c"]]  # fmt: skip
    printed = [(p.args[-3], p.communicate()[0].strip(), p.returncode) for p in procs]
    failures = [f"{src}: {text}" for src, text, rc in printed if rc != 0 or text]  # a note counts too
    if failures:
        raise RuntimeError(f"{ARM_CC} failed or printed:\n" + "\n".join(failures))
    objects = [work / Path(src).with_suffix(".o").name for src in sources]
    image = work / "bs_tick_m7.elf"
    _run([ARM_CC, *M7_FLAGS, "--specs=nosys.specs", "-Wl,--gc-sections", "-o", image.name, "m7_main.o",
          *(o.name for o in objects), "-lm"], work)  # fmt: skip
    return M7Build(work, objects, image)


def code_size(paths: Sequence[Path]) -> dict[str, int]:
    """``arm-none-eabi-size`` of ``paths`` added up: ``{"text": ..., "data": ..., "bss": ...}`` (bytes)."""
    out = _run([ARM_SIZE, *(str(p) for p in paths)], Path.cwd()).stdout.splitlines()
    total = {"text": 0, "data": 0, "bss": 0}
    for line in out[1:]:
        text, data, bss = (int(x) for x in line.split()[:3])
        total["text"] += text
        total["data"] += data
        total["bss"] += bss
    return total


def undefined_symbols(objects: Sequence[Path]) -> list[str]:
    """Symbols the objects use and none of them defines (``arm-none-eabi-nm``), sorted."""
    used: set[str] = set()
    defined: set[str] = set()
    for obj in objects:
        for line in _run([ARM_NM, str(obj)], Path.cwd()).stdout.splitlines():
            parts = line.split()
            if len(parts) == 2 and parts[0] == "U":
                used.add(parts[1])
            elif len(parts) == 3 and parts[1] in "TtDdBbRrCW":
                defined.add(parts[2])
    return sorted(used - defined)


def defined_symbols(image: Path) -> set[str]:
    """Every symbol of a linked image (``arm-none-eabi-nm``)."""
    return {line.split()[-1] for line in _run([ARM_NM, str(image)], Path.cwd()).stdout.splitlines() if line.strip()}


# ---------------------------------------------------------------- the stack
@dataclass
class CallGraph:
    """Functions' frames and calls, from GCC's ``-fcallgraph-info=su`` files.

    Attributes
    ----------
    frames : dict[str, int]
        Bytes of each function's own frame (``.su``'s number), for the
        functions compiled here.
    qualifiers : dict[str, str]
        ``static``, or ``dynamic``/``bounded`` for a frame that depends on the
        call (a variable-length array, ``alloca``).
    calls : dict[str, set[str]]
        The functions each function calls (external ones included).
    """

    frames: dict[str, int]
    qualifiers: dict[str, str]
    calls: dict[str, set[str]]

    @property
    def external(self) -> set[str]:
        """Called functions that were not compiled here (no frame known)."""
        return {c for cs in self.calls.values() for c in cs} - set(self.frames)

    def reachable(self, entry: str) -> set[str]:
        """Every function ``entry`` may call, directly or not (``entry`` included)."""
        seen, todo = set(), [entry]
        while todo:
            f = todo.pop()
            if f not in seen:
                seen.add(f)
                todo += sorted(self.calls.get(f, ()))
        return seen

    def worst_chain(self, entry: str) -> tuple[int, list[str]]:
        """(the largest sum of frames along a chain of calls from ``entry``, that chain); external functions count
        0 bytes.  Raises ``RuntimeError`` on recursion (the sum would have no bound)."""
        memo: dict[str, tuple[int, list[str]]] = {}
        active: list[str] = []

        def visit(f: str) -> tuple[int, list[str]]:
            if f in memo:
                return memo[f]
            if f in active:
                raise RuntimeError("recursion: " + " -> ".join([*active[active.index(f) :], f]))
            active.append(f)
            best = max((visit(c) for c in sorted(self.calls.get(f, ()))), default=(0, []), key=lambda r: r[0])
            active.pop()
            memo[f] = (self.frames.get(f, 0) + best[0], [f, *best[1]])
            return memo[f]

        return visit(entry)


_NODE = re.compile(r'^node: \{ title: "(?P<title>[^"]+)" label: "(?P<label>[^"]*)"')
_EDGE = re.compile(r'^edge: \{ sourcename: "(?P<src>[^"]+)" targetname: "(?P<dst>[^"]+)"')
_FRAME = re.compile(r"(\d+) bytes \(([^)]+)\)")


def read_call_graph(ci_files: Iterable[Path]) -> CallGraph:
    """The call graph of GCC's ``.ci`` files (``-fcallgraph-info=su``), merged by function name."""
    frames: dict[str, int] = {}
    qualifiers: dict[str, str] = {}
    calls: dict[str, set[str]] = {}
    for path in ci_files:
        for line in path.read_text().splitlines():
            if m := _NODE.match(line):
                if f := _FRAME.search(m["label"]):
                    frames[m["title"]] = int(f[1])
                    qualifiers[m["title"]] = f[2]
            elif m := _EDGE.match(line):
                calls.setdefault(m["src"], set()).add(m["dst"])
    return CallGraph(frames, qualifiers, calls)


_FUNCTION = re.compile(r"^[0-9a-f]+ <(?P<name>[^>]+)>:$")
_PUSH = re.compile(r"\t(?:push|stmdb\s+sp!,|vpush)\s*(?:\.w)?\s*\{(?P<regs>[^}]*)\}")
_SUB_SP = re.compile(r"\tsub(?:\.w)?\s+sp, (?:sp, )?#(?P<n>\d+)")
_CALL = re.compile(r"\t(?P<op>bl|b|b\.w|b\.n)\s+[0-9a-f]+ <(?P<name>[^>+]+)>")


def _register_bytes(regs: str) -> int:
    total = 0
    for item in regs.split(","):
        item = item.strip()
        width = 8 if item.startswith("d") else 4
        if "-" in item:
            lo, hi = (int(re.sub(r"\D", "", r)) for r in item.split("-"))
            total += width * (hi - lo + 1)
        elif item:
            total += width
    return total


def read_disassembly(image: Path, prologue: int = 16) -> CallGraph:
    """Frames and calls of every function of a linked Thumb image, read from ``arm-none-eabi-objdump -d``.

    For the functions compiled elsewhere (newlib's libm): the frame is what
    the first ``prologue`` instructions push (``push``/``stmdb sp!``/``vpush``)
    and subtract from ``sp``; the calls are ``bl`` and the tail calls
    ``b``/``b.w`` to the start of another function, counted as nested (an
    upper bound).  An estimate, not GCC's own numbers.
    """
    objdump = ARM_CC.removesuffix("gcc") + "objdump"
    frames: dict[str, int] = {}
    calls: dict[str, set[str]] = {}
    name, count = None, 0
    for line in _run([objdump, "-d", str(image)], Path.cwd()).stdout.splitlines():
        if m := _FUNCTION.match(line):
            name, count = m["name"], 0
            frames[name] = 0
            calls[name] = set()
            continue
        if name is None or not line.startswith(" "):
            continue
        count += 1
        if count <= prologue:
            if m := _PUSH.search(line):
                frames[name] += _register_bytes(m["regs"])
            elif m := _SUB_SP.search(line):
                frames[name] += int(m["n"])
        if (m := _CALL.search(line)) and m["name"] != name:
            calls[name].add(m["name"])
    return CallGraph(frames, {f: "static" for f in frames}, calls)


def stack_report(build: M7Build, entry: str = "bs_tick_step", largest: int = 8) -> dict:
    """The stack of ``entry`` on the Cortex-M7: its own frame, its worst chain, the largest frames it may reach,
    the external functions it calls.

    ``worst_chain_bytes`` sums GCC's frames of the library's functions (the
    external ones, newlib's, count 0); ``worst_chain_with_libm_bytes`` adds
    the frames of the external functions and of what they call, estimated
    from the linked image (:func:`read_disassembly`).
    """
    graph = read_call_graph(o.with_suffix(".ci") for o in build.objects)
    if entry not in graph.frames:
        raise RuntimeError(f"{entry} not in the call graph of {build.work}")
    reach = graph.reachable(entry)
    total, chain = graph.worst_chain(entry)
    frames = sorted(((graph.frames[f], f) for f in reach if f in graph.frames), reverse=True)
    linked = read_disassembly(build.image)
    merged = CallGraph({**linked.frames, **graph.frames}, {}, {**linked.calls, **graph.calls})
    total_libm, chain_libm = merged.worst_chain(entry)
    return {
        "entry": entry,
        "own": graph.frames[entry],
        "worst_chain_bytes": total,
        "worst_chain": [f"{f} ({graph.frames.get(f, '?')})" for f in chain],
        "worst_chain_with_libm_bytes": total_libm,
        "worst_chain_with_libm": [f"{f} ({merged.frames.get(f, '?')})" for f in chain_libm],
        "largest_frames": {f: n for n, f in frames[:largest]},
        "non_static_frames": sorted(f for f in reach if graph.qualifiers.get(f, "static") != "static"),
        "external_calls": sorted(reach & graph.external),
        "allocation_callers": {f: sorted(cs & ALLOCATION) for f, cs in sorted(graph.calls.items()) if cs & ALLOCATION},
    }


def main() -> int:
    """Print what the cross builds give: the aarch64 replay's deviations, the Cortex-M7's size and stack."""
    status = 0
    with tempfile.TemporaryDirectory() as tmp:
        if missing([AARCH64_CC, QEMU_AARCH64]):
            print(f"aarch64: skipped ({', '.join(missing([AARCH64_CC, QEMU_AARCH64]))} not found)")
        for name, cflags in AARCH64_CFLAGS.items():
            if missing([AARCH64_CC, QEMU_AARCH64]):
                break
            work = Path(tmp) / f"aarch64-{name}"
            work.mkdir()
            rows, _ = replay_aarch64(build_aarch64(work, cflags), work)
            diff, modes = tick_example.compare(rows)
            ok = diff <= tick_example.TOLERANCE and modes == 0
            status |= 0 if ok else 1
            print(f"aarch64 ({cflags}) under qemu: {rows.shape[0]} ticks, largest torque difference from the "
                  f"recorded log {diff:.3g} N m, {modes} mode differences: {'ok' if ok else 'FAILED'}")  # fmt: skip
        if missing([ARM_CC, ARM_SIZE, ARM_NM]):
            print(f"Cortex-M7: skipped ({', '.join(missing([ARM_CC, ARM_SIZE, ARM_NM]))} not found)")
            return status
        work = Path(tmp) / "m7"
        work.mkdir()
        build = build_cortex_m7(work)
        print(f"Cortex-M7 objects ({' '.join(M7_FLAGS)}): {code_size(build.objects)}")
        print(f"Cortex-M7 image (main + bs_tick_init + bs_tick_step, newlib, gc-sections): {code_size([build.image])}")
        print(f"undefined symbols of the objects: {' '.join(undefined_symbols(build.objects))}")
        print(json.dumps(stack_report(build), indent=2))
    return status


if __name__ == "__main__":
    sys.exit(main())
