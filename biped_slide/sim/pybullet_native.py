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
another version of the C API than the one whose structs ``pybullet_api.h``
declares (:data:`API_VERSION`) or when a check fails, :func:`native_step` is
None and the Python loop runs.

The structs ``pybullet_step.c`` shares with Python are defined once here
(:data:`PB_API`, :data:`PB_WORLD`, :data:`PB_LOOP`; with
:mod:`biped_slide.cstruct`): the build writes their C declarations into the
generated header ``bs_pybullet_layout.h`` that ``pybullet_step.c`` includes,
and the library's layout of each is checked against ``ctypes`` on loading.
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
from biped_slide.cstruct import CHeader, CStruct, CTypedef, check_layout, write_headers
from biped_slide.errors import CodegenError
from biped_slide.model import N_BASE
from biped_slide.sim.native import FRICTION_ALONG, HEADER, LOOP_FAULTS, LOOP_IO
from biped_slide.sim.native import LAYOUT as NATIVE_LAYOUT
from biped_slide.sim.terrain import FrictionAlong

SOURCE = Path(__file__).with_name("pybullet_step.c")
STEM = "bs_pybullet_step"
#: The bindings' table of physics clients (pybullet.c's ``sPhysicsClients1``) and its size there.
CLIENT_TABLE = "sPhysicsClients1"
CLIENT_TABLE_SIZE = 1024
#: The C API's version (``pybullet.getAPIVersion()``, SharedMemoryPublic.h's ``SHARED_MEMORY_MAGIC_NUMBER``)
#: whose structs ``pybullet_api.h`` declares; another version keeps the Python loop.
API_VERSION = 202010061

_P, _I, _L = ctypes.c_void_p, ctypes.c_int, ctypes.c_long

#: The C API's opaque handle of a client, a command or a status.
HANDLE = CTypedef("handle", "void *", "b3PhysicsClientHandle, b3SharedMemoryCommandHandle, b3SharedMemoryStatusHandle")

#: ``bs_pb_api``: the C API's functions the loop calls, each a field (its comment PyBullet's name for it).
PB_API = CStruct(
    "bs_pb_api",
    [
        ("init_step", "handle (*)(handle client)", "b3InitStepSimulationCommand"),
        ("submit", "handle (*)(handle client, handle command)", "b3SubmitClientCommandAndWaitStatus"),
        ("status_type", "int (*)(handle status)", "b3GetStatusType"),
        ("joint_control", "handle (*)(handle client, int body, int mode)", "b3JointControlCommandInit2"),
        ("set_torque", "int (*)(handle command, int dof, double value)", "b3JointControlSetDesiredForceTorque"),
        ("actual_state", "handle (*)(handle client, int body)", "b3RequestActualStateCommandInit"),
        ("forward_kinematics", "int (*)(handle command, int compute)",
         "b3RequestActualStateCommandComputeForwardKinematics"),
        ("joint_state", "int (*)(handle client, handle status, int joint, bs_pb_joint_state *state)",
         "b3GetJointState"),
        ("link_state", "int (*)(handle client, handle status, int link, bs_pb_link_state *state)", "b3GetLinkState"),
        ("contact_request", "handle (*)(handle client)", "b3InitRequestContactPointInformation"),
        ("contact_filter_a", "void (*)(handle command, int body)", "b3SetContactFilterBodyA"),
        ("contact_information", "void (*)(handle client, bs_pb_contacts *info)", "b3GetContactPointInformation"),
        ("dynamics", "handle (*)(handle client)", "b3InitChangeDynamicsInfo"),
        ("lateral_friction", "int (*)(handle command, int body, int link, double mu)",
         "b3ChangeDynamicsInfoSetLateralFriction"),
    ],
    "The C API's functions the loop calls (their addresses taken from the pybullet module).",
)  # fmt: skip

#: The C API's functions in the order of ``bs_pb_api``.
API: tuple[str, ...] = tuple(f[2] for f in PB_API.fields)

#: ``bs_pb_world``: one PyBullet world of :class:`NativePyBulletStep`.
PB_WORLD = CStruct(
    "bs_pb_world",
    [
        ("api", PB_API), ("client", HANDLE),
        ("robot", "int"), ("foot_link", "int"), ("nq", "int"), ("n_act", "int"), ("n_grounds", "int"),
        ("torso", "int", "the torso angle's index in q"),
        ("state_done", "int", "the status of a completed state request"),
        ("contacts_done", "int", "the status of a completed contact request"),
        ("joints", "const int *", "nq: PyBullet's joint of each model coordinate"),
        ("dofs", "const int *", "n_act: the actuated joints' velocity (u) index"),
        ("grounds", "const int *", "n_grounds: the ground bodies"),
        ("friction_kind", "int", "0 constant (mu), 1 along the ground (friction)"),
        ("friction", FRICTION_ALONG),
        ("mu_set_valid", "int", "state, in and out: the friction set is known"), ("on_ground", "int"),
        ("others", "int", "another link touches the ground"),
        ("mu", "double"), ("mu_set", "double"), ("airborne", "double"),
        ("force", "double[2]", "[F_x, F_y] on the foot, the paper's plane"),
        ("q", "double *", "nq"), ("v", "double *", "nq"),
    ],
    "One world: the bindings' client, the robot's bodies and joints, the friction, and the state carried.",
)  # fmt: skip

#: ``bs_pb_loop``: the closed loop of :meth:`NativePyBulletStep.run`.
PB_LOOP = CStruct(
    "bs_pb_loop",
    [("io", LOOP_IO), ("dt", "double"), ("max_airborne", "double"),
     ("ticks", "long", "ticks run since the reset (in and out): t = ticks dt")],
    "The closed loop of bs_pb_run.",
)  # fmt: skip

#: The structs shared with ``pybullet_step.c``: the declarations it includes, and the layout it is checked on.
LAYOUT = CHeader(
    "bs_pybullet_layout.h",
    (HANDLE, PB_API, PB_WORLD, PB_LOOP),
    doc="The structs pybullet_step.c shares with Python, and their layout functions (for that file only).",
    source="biped_slide.sim.pybullet_native",
    includes=(f'"{NATIVE_LAYOUT.name}"', '"pybullet_api.h"'),
    layouts=(LOOP_FAULTS, LOOP_IO, FRICTION_ALONG, PB_API, PB_WORLD, PB_LOOP),
)

_Friction, _World = FRICTION_ALONG.ctypes(), PB_WORLD.ctypes()
#: The ``ctypes`` class of :data:`PB_LOOP`.
Loop = PB_LOOP.ctypes()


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
    layout = write_headers([NATIVE_LAYOUT, LAYOUT])
    path = build.cached_library(
        STEM,
        SOURCE,
        cflags=cflags,
        include_dirs=[SOURCE.parent, layout],
        headers=[SOURCE.with_name("terrain_friction.h"), SOURCE.with_name("pybullet_api.h"), HEADER,
                 layout / NATIVE_LAYOUT.name, layout / LAYOUT.name],
    )  # fmt: skip
    lib = build.load_library(path)
    for shared in LAYOUT.layouts:
        check_layout(lib, shared, path)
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
        api = PB_API.ctypes()(*(ctypes.cast(getattr(mod, name), ctypes.c_void_p).value for name in API))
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
