"""The PyBullet world's closed loop in C: ``pybullet_step.c`` on the bindings' own physics client, bound by ``ctypes``.

:class:`~biped_slide.sim.pybullet_world.PyBulletWorld` reaches PyBullet
through its Python bindings, whose calls (the torques, the joint states,
the contact points) cost about as much again as the physics step.
``pybullet_step.c`` makes the same calls through PyBullet's C API, the
functions the bindings themselves call, and runs the controller's C tick
between them: the loop of the runner, in one foreign call for many ticks,
with the same bits (``tests/test_native_loop.py``).

The C API's functions are taken by address from the ``pybullet`` module the
bindings loaded (they are exported); the bindings' physics client is not:
its handle sits in the module's table of clients, a static array found
through the module's symbol table (:func:`elf_symbols`), and it is checked
against the bindings (the number of bodies, the robot's joint states) before
use.  Without a C compiler, without the symbol (a stripped module), for
another version of the C API than the one whose structs ``pybullet_step.c``
declares (:data:`API_VERSION`) or when a check fails, :func:`native_step` is
None and the Python loop runs.
"""

from __future__ import annotations

import ctypes
import math
import struct
from functools import cache
from pathlib import Path

import numpy as np
import pybullet as pb

from biped_slide import build
from biped_slide.errors import CodegenError
from biped_slide.model import N_BASE
from biped_slide.sim.native import HEADER, LoopIO
from biped_slide.sim.terrain import FrictionAlong

SOURCE = Path(__file__).with_name("pybullet_step.c")
STEM = "bs_pybullet_step"
#: The bindings' table of physics clients (pybullet.c's ``sPhysicsClients1``) and its size there.
CLIENT_TABLE = "sPhysicsClients1"
CLIENT_TABLE_SIZE = 1024
#: The C API's version (``pybullet.getAPIVersion()``, SharedMemoryPublic.h's ``SHARED_MEMORY_MAGIC_NUMBER``)
#: whose structs ``pybullet_step.c`` declares; another version keeps the Python loop.
API_VERSION = 202010061

_P, _D, _I, _L = ctypes.c_void_p, ctypes.c_double, ctypes.c_int, ctypes.c_long

#: The C API's functions in the order of ``bs_pb_api`` (``pybullet_step.c``).
API = (
    "b3InitStepSimulationCommand", "b3SubmitClientCommandAndWaitStatus", "b3GetStatusType",
    "b3JointControlCommandInit2", "b3JointControlSetDesiredForceTorque", "b3RequestActualStateCommandInit",
    "b3RequestActualStateCommandComputeForwardKinematics", "b3GetJointState", "b3GetLinkState",
    "b3InitRequestContactPointInformation", "b3SetContactFilterBodyA", "b3GetContactPointInformation",
    "b3InitChangeDynamicsInfo", "b3ChangeDynamicsInfoSetLateralFriction",
)  # fmt: skip


class _Friction(ctypes.Structure):
    """ctypes mirror of ``bs_friction_along`` (``terrain_friction.h``)."""

    _fields_ = [("n", _I), ("mean", _D), ("amplitude", _D), ("wavelength", _D), ("phase", _D),
                ("x", _P), ("s", _P), ("h", _P)]  # fmt: skip


class _World(ctypes.Structure):
    """ctypes mirror of ``bs_pb_world``."""

    _fields_ = [
        ("api", _P * len(API)), ("client", _P),
        ("robot", _I), ("foot_link", _I), ("nq", _I), ("n_act", _I), ("n_grounds", _I), ("torso", _I),
        ("state_done", _I), ("contacts_done", _I),
        ("joints", _P), ("dofs", _P), ("grounds", _P), ("friction_kind", _I), ("friction", _Friction),
        ("mu_set_valid", _I), ("on_ground", _I), ("others", _I),
        ("mu", _D), ("mu_set", _D), ("airborne", _D), ("force", _D * 2), ("q", _P), ("v", _P),
    ]  # fmt: skip


class Loop(ctypes.Structure):
    """ctypes mirror of ``bs_pb_loop``: the closed loop of :meth:`NativePyBulletStep.run`."""

    _fields_ = [("io", LoopIO), ("dt", _D), ("max_airborne", _D), ("ticks", _L)]


def elf_symbols(path: str | Path, names: set[str]) -> dict[str, int]:
    """The values (addresses relative to the load base) of the symbols ``names`` in an ELF64 file's symbol table.

    Only ``.symtab`` is read (local symbols included); a stripped file, or
    one that is not little-endian ELF64, gives an empty dict.
    """
    with open(path, "rb") as fh:
        head = fh.read(64)
        if head[:4] != b"\x7fELF" or head[4] != 2 or head[5] != 1:
            return {}
        shoff, = struct.unpack_from("<Q", head, 0x28)  # fmt: skip
        shentsize, shnum = struct.unpack_from("<HH", head, 0x3A)
        fh.seek(shoff)
        table = fh.read(shentsize * shnum)
        sections = [struct.unpack_from("<IIQQQQIIQQ", table, k * shentsize) for k in range(shnum)]
        symbol = np.dtype([("name", "<u4"), ("info", "u1"), ("other", "u1"), ("shndx", "<u2"),
                           ("value", "<u8"), ("size", "<u8")])  # fmt: skip
        found: dict[str, int] = {}
        for sh in sections:
            if sh[1] != 2:  # SHT_SYMTAB
                continue
            strtab = sections[sh[6]]
            fh.seek(strtab[4])
            strings = fh.read(strtab[5])
            fh.seek(sh[4])
            table = np.frombuffer(fh.read(sh[5] - sh[5] % symbol.itemsize), dtype=symbol)
            for name in names:
                key = name.encode() + b"\0"
                at = strings.find(key)
                while at >= 0:  # each place the name ends a string (a symbol's st_name may share a longer one's tail)
                    hits = np.flatnonzero(table["name"] == at)
                    if hits.size:
                        found[name] = int(table["value"][hits[0]])
                        break
                    at = strings.find(key, at + 1)
        return found


@cache
def _module() -> tuple[ctypes.CDLL, int] | None:
    """The bindings' module as a library (the one already loaded) and the address of its client table, or None."""
    path = Path(pb.__file__)
    symbols = elf_symbols(path, {CLIENT_TABLE, "b3GetNumBodies"})
    if set(symbols) != {CLIENT_TABLE, "b3GetNumBodies"}:
        return None
    lib = ctypes.CDLL(str(path))
    base = ctypes.cast(lib.b3GetNumBodies, ctypes.c_void_p).value - symbols["b3GetNumBodies"]
    lib.b3GetNumBodies.argtypes = [_P]
    lib.b3GetNumBodies.restype = _I
    for name in ("b3RequestActualStateCommandInit", "b3InitRequestContactPointInformation"):
        getattr(lib, name).restype = _P
    lib.b3RequestActualStateCommandInit.argtypes = [_P, _I]
    lib.b3InitRequestContactPointInformation.argtypes = [_P]
    lib.b3SetContactFilterBodyA.argtypes = [_P, _I]
    lib.b3SubmitClientCommandAndWaitStatus.argtypes = [_P, _P]
    lib.b3SubmitClientCommandAndWaitStatus.restype = _P
    lib.b3GetStatusType.argtypes = [_P]
    lib.b3GetStatusType.restype = _I
    return lib, base + symbols[CLIENT_TABLE]


@cache
def _library() -> ctypes.CDLL:
    """Build (once per source and flags) and load ``pybullet_step.c``."""
    cflags = (*build.DEFAULT_CFLAGS, "-ffp-contract=off")
    path = build.cached_library(
        STEM,
        SOURCE,
        cflags=cflags,
        include_dirs=[SOURCE.parent],
        headers=[SOURCE.with_name("terrain_friction.h"), HEADER],
    )
    lib = build.load_library(path)
    for name, mirror in (("bs_pb_world_size", _World), ("bs_pb_loop_size", Loop)):
        getattr(lib, name).restype = ctypes.c_size_t
        if getattr(lib, name)() != ctypes.sizeof(mirror):
            raise CodegenError(f"{path}: {name}() is {getattr(lib, name)()}, its mirror {ctypes.sizeof(mirror)}")
    lib.bs_pb_run.argtypes = [_P, _P, _L]
    lib.bs_pb_run.restype = _L
    lib.bs_pb_read.argtypes = [_P]
    lib.bs_pb_read.restype = _I
    return lib


def _ints(values) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(list(values), dtype=np.intc))


class NativePyBulletStep:
    """The C state of one PyBullet world's loop: its client, bodies, friction and carried state.

    Use :func:`native_step`, which returns None where this cannot run.

    Parameters
    ----------
    client, robot, foot_link : int
        The bindings' physics client, the robot's body and the foot's link.
    joints : sequence of int
        PyBullet's joint of each model coordinate.
    actuated : sequence of int
        The actuated joints (PyBullet's indices).
    grounds : sequence of int
        The ground bodies.
    torso : int
        The torso angle's index in q.
    mu : float or FrictionAlong
        The friction, constant or along the ground.
    """

    def __init__(self, client, robot, foot_link, joints, actuated, grounds, torso, mu) -> None:
        module = _module()
        if module is None:
            raise CodegenError(f"the pybullet module {pb.__file__} has no symbol table with its client table")
        self.lib = _library()
        mod, table = module
        handle = (ctypes.c_void_p * CLIENT_TABLE_SIZE).from_address(table)[client]
        if not handle or mod.b3GetNumBodies(handle) != pb.getNumBodies(physicsClientId=client):
            raise CodegenError(f"the client table of {pb.__file__} does not hold client {client} as the bindings do")
        api = (_P * len(API))(*(ctypes.cast(getattr(mod, name), ctypes.c_void_p).value for name in API))
        # the status codes of a completed state and contact request (a status is read before the next submit)
        state = mod.b3SubmitClientCommandAndWaitStatus(handle, mod.b3RequestActualStateCommandInit(handle, robot))
        state_done = mod.b3GetStatusType(state)
        command = mod.b3InitRequestContactPointInformation(handle)
        mod.b3SetContactFilterBodyA(command, robot)
        contacts_done = mod.b3GetStatusType(mod.b3SubmitClientCommandAndWaitStatus(handle, command))
        nq = len(joints)
        dofs = [pb.getJointInfo(robot, j, physicsClientId=client)[4] for j in actuated]
        self._keep = {"joints": _ints(joints), "dofs": _ints(dofs), "grounds": _ints(grounds),
                      "q": np.zeros(nq), "v": np.zeros(nq)}  # fmt: skip
        w = _World(
            api=api, client=handle, robot=robot, foot_link=foot_link, nq=nq, n_act=len(actuated),
            n_grounds=len(grounds), torso=torso, state_done=state_done, contacts_done=contacts_done,
        )  # fmt: skip
        if isinstance(mu, FrictionAlong):
            along, f = mu.terrain, mu.friction
            self._keep["fric_x"] = np.array(along._x, dtype=float)
            self._keep["fric_s"] = np.ascontiguousarray(along._s_vertex, dtype=float)
            self._keep["fric_h"] = np.array([math.hypot(1.0, k) for k in along._slope], dtype=float)
            w.friction_kind = 1
            w.friction = _Friction(
                n=len(along._x), mean=f.mean, amplitude=f.amplitude, wavelength=f.wavelength, phase=f.phase,
                x=self._keep["fric_x"].ctypes.data, s=self._keep["fric_s"].ctypes.data,
                h=self._keep["fric_h"].ctypes.data,
            )  # fmt: skip
        else:
            w.mu = float(mu)
        for name in ("joints", "dofs", "grounds", "q", "v"):
            setattr(w, name, self._keep[name].ctypes.data)
        self.world = w
        self._w = ctypes.byref(w)
        #: The state the loop reads and writes, in the model's coordinates.
        self.q, self.v = self._keep["q"], self._keep["v"]

    def read(self) -> None:
        """The joint states, the friction at the foot and the contacts now, as ``PyBulletWorld._read_state``."""
        self._check(self.lib.bs_pb_read(self._w))

    def run(self, loop: Loop, n: int) -> int:
        """``bs_pb_run``: at most ``n`` ticks of ``loop``'s C controller and this world's step; the ticks run."""
        done = int(self.lib.bs_pb_run(self._w, ctypes.byref(loop), n))
        if done < 0:
            self._check(done)
        return done

    @staticmethod
    def _check(status: int) -> None:
        """Raise for a status of ``pybullet_step.c``."""
        what = {
            -1: "was given a torque that is not finite",
            -3: "had a state request PyBullet did not complete",
            -4: "was not given a joint or link state",
            -5: "had a contact request PyBullet did not complete",
        }
        if status != 0:
            raise CodegenError(f"the PyBullet loop in C {what.get(status, f'returned the status {status}')}")


def native_step(world) -> NativePyBulletStep | None:
    """The loop in C for a :class:`~biped_slide.sim.pybullet_world.PyBulletWorld`, or None where it cannot run.

    It checks itself against the bindings: the joint states it reads must
    be the bindings' own, bit for bit.
    """
    if build.find_compiler() is None or pb.getAPIVersion() != API_VERSION:
        return None
    if not 0 <= world.client < CLIENT_TABLE_SIZE:
        return None
    mu = world._mu_const if world._mu_const is not None else world.mu_fn
    if not (isinstance(mu, float) or isinstance(mu, FrictionAlong)):
        return None
    try:
        native = NativePyBulletStep(
            world.client, world.robot, world.foot_link, world.joint_ids, world.actuated, world.grounds,
            N_BASE, mu,
        )  # fmt: skip
        native.read()
    except CodegenError:
        return None
    if not (np.array_equal(native.q, world._q) and np.array_equal(native.v, world._v)):
        return None
    return native
