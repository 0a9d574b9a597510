"""The MuJoCo world's compiled step: ``mujoco_step.c`` against the installed MuJoCo, bound by ``ctypes``.

:class:`~biped_slide.sim.mujoco_world.MuJoCoWorld` spends most of a step in
Python between MuJoCo's own stages: the friction reference's repeated
constraint solve, the sensed contact force, the one face at a kink and the
foot's constraint rows.  ``mujoco_step.c`` runs those stages and that glue
in one foreign call per step, a friction along the ground
(:class:`~biped_slide.sim.terrain.FrictionAlong`) evaluated in C too; any
other function of x is called in Python between two calls.  It mirrors the
Python methods operation for operation so that both backends give the same
bits (``tests/test_mujoco_compiled.py``).

It is compiled with the headers of the installed ``mujoco`` package and
linked to that package's ``libmujoco`` (the library the Python bindings
loaded, found through an rpath), into the build cache
(:mod:`biped_slide.build`) under a folder named by the hash of the source,
the flags and the MuJoCo library's file name; the bindings' ``MjModel`` and
``MjData`` are passed by address (``_address``).  The structs the two sides
share are defined once here (:data:`MJ_WORLD`, :data:`MJ_LOOP`; with
:mod:`biped_slide.cstruct`): the build writes their C declarations into the
generated header ``bs_mujoco_layout.h`` that ``mujoco_step.c`` includes, and
the library's layout of each is checked against ``ctypes`` on loading.
"""

from __future__ import annotations

import ctypes
import math
from functools import cache
from pathlib import Path

import mujoco
import numpy as np

from biped_slide import build
from biped_slide.cstruct import CHeader, CStruct, check_layout, write_headers
from biped_slide.errors import CodegenError
from biped_slide.sim.native import HEADER, LOOP_FAULTS, LOOP_IO
from biped_slide.sim.native import LAYOUT as NATIVE_LAYOUT
from biped_slide.sim.terrain import FrictionAlong, Terrain

SOURCE = Path(__file__).with_name("mujoco_step.c")
STEM = "bs_mujoco_step"
#: Room for the foot's contacts and the other geoms touching the ground, per step.
CAPACITY = 64

_P, _D = ctypes.c_void_p, ctypes.c_double

#: ``bs_mj_world``: one MuJoCo world's step (its settings, carried state and output buffers).
MJ_WORLD = CStruct(
    "bs_mj_world",
    [
        # set once
        ("foot", "int", "the foot's geom"),
        ("ngeom", "int"), ("npair", "int"), ("nq", "int"), ("nu", "int"), ("nkinks", "int"),
        ("passes", "int", "constraint solves per step at most"),
        ("elliptic", "int", "the friction reference is ours (elliptic cone, passes > 0)"),
        ("implicit", "int", "implicitfast, else Euler"),
        ("identity", "int", "qpos, qvel are q, v in order"),
        ("kinematics", "int", "the foot's position is needed before the collision (friction varies, or kinks)"),
        ("capacity", "int", "room in rows and others"),
        ("excess", "double"), ("stick", "double"), ("margin", "double"), ("near_kink", "double"),
        ("contact_margin", "double"), ("off_margin", "double"),
        ("is_ground", "const int *", "ngeom"),
        ("qpos_adr", "const int *", "nq"), ("dof_adr", "const int *", "nq"),
        ("actuators", "const int *", "nu"),
        ("kinks", "const double *", "nkinks x 6: x, z, bisector normal x, z, pair before, pair after"),
        ("nvert", "int", "the terrain's vertices (0: flat ground, z = 0)"),
        ("nabove", "int", "the joints kept above the ground"),
        ("vert_x", "const double *", "nvert (Terrain.height)"), ("vert_z", "const double *", "nvert"),
        ("slope", "const double *", "nvert - 1"),
        ("above", "const int *", "nabove joint ids"),
        ("friction_kind", "int", "1: the friction along the ground (Friction.on(terrain)), 0 constant"),
        ("nfric", "int"),
        ("mean", "double"), ("amplitude", "double"), ("wavelength", "double"), ("phase", "double"),
        ("fric_x", "const double *", "nfric vertices' x"), ("fric_s", "const double *", "their arc length"),
        ("fric_h", "const double *", "nfric - 1 pieces' hypot(1, slope)"),
        # state
        ("mu_set_valid", "int"), ("noff", "int"), ("nrows", "int"), ("nothers", "int"), ("foot_contact", "int"),
        ("below", "int", "after bs_mj_prepare: the first joint of `above` below the ground, else -1"),
        ("mu", "double"), ("mu_set", "double"), ("foot_x", "double"),
        ("off", "int *", "nkinks: the pairs switched off"),
        ("row_adr", "int *", "capacity: the foot's contacts' first constraint row"),
        ("row_ground", "int *", "capacity: their ground"),
        ("slid", "int *", "ngeom: the foot slid on that ground in the last step"),
        ("slid_decel", "double *", "ngeom: that slip's deceleration (the largest serves a ground not slid on)"),
        ("others", "int *", "capacity: robot geoms other than the foot touching the ground"),
        ("q", "double *", "nq"), ("v", "double *", "nq"),
        ("force", "double[2]", "[F_x, F_y] on the foot, the paper's plane"),
    ],
    "One MuJoCo world's step: set once, then the state carried from step to step (CompiledMuJoCoStep).\n"
    "The friction along the ground (friction_kind 1): mu = mean + amplitude sin(2 pi s / wavelength + phase),\n"
    "s the arc length at the foot's x (Terrain.arc_length).",
)  # fmt: skip

#: ``bs_mj_loop``: the closed loop of :meth:`CompiledMuJoCoStep.run`.
MJ_LOOP = CStruct(
    "bs_mj_loop",
    [
        ("io", LOOP_IO),
        ("force", "double[2]", "the force the next tick sees (in and out)"),
        ("airborne", "double", "s the foot has been off the ground (in and out)"),
        ("dt", "double"), ("max_airborne", "double"),
        ("mu", "double", "the friction when it is constant (friction_kind 0)"),
        ("ticks", "long", "ticks run since the reset (in and out): t = ticks dt"),
        ("torso", "int", "the torso angle's index in q"),
    ],
    "The closed loop of bs_mj_run.",
)  # fmt: skip

#: The structs shared with ``mujoco_step.c``: the declarations it includes, and the layout it is checked on.
LAYOUT = CHeader(
    "bs_mujoco_layout.h",
    (MJ_WORLD, MJ_LOOP),
    doc="The structs mujoco_step.c shares with Python, and their layout functions (for that file only).",
    source="biped_slide.sim.mujoco_compiled",
    includes=(f'"{NATIVE_LAYOUT.name}"',),
    layouts=(LOOP_FAULTS, LOOP_IO, MJ_WORLD, MJ_LOOP),
)

_World = MJ_WORLD.ctypes()
#: The ``ctypes`` class of :data:`MJ_LOOP`.
Loop = MJ_LOOP.ctypes()


def _mujoco_library() -> Path:
    """The ``libmujoco`` shared library of the installed ``mujoco`` package."""
    directory = Path(mujoco.__file__).parent
    found = sorted(p for p in directory.iterdir() if p.name.startswith("libmujoco") and ".so" in p.name)
    found += sorted(directory.glob("libmujoco*.dylib"))
    if not found:
        raise CodegenError(f"no libmujoco shared library in {directory} (the mujoco package)")
    return found[0]


@cache
def _library() -> ctypes.CDLL:
    """Build (once per source, flags and MuJoCo library) and load ``mujoco_step.c``."""
    mj = _mujoco_library()
    include = mj.parent / "include"
    if not (include / "mujoco" / "mujoco.h").is_file():
        raise CodegenError(f"the mujoco package has no C headers ({include / 'mujoco' / 'mujoco.h'} is missing)")
    cflags = (*build.DEFAULT_CFLAGS, "-ffp-contract=off", f"-L{mj.parent}", f"-Wl,-rpath,{mj.parent}")
    layout = write_headers([NATIVE_LAYOUT, LAYOUT])
    path = build.cached_library(
        STEM, SOURCE, cflags=cflags, include_dirs=[include, SOURCE.parent, layout], libraries=("m", f":{mj.name}"),
        headers=[SOURCE.with_name("terrain_friction.h"), HEADER, layout / NATIVE_LAYOUT.name, layout / LAYOUT.name],
    )  # fmt: skip
    lib = build.load_library(path)
    for shared in LAYOUT.layouts:
        check_layout(lib, shared, path)
    for name in ("bs_mj_advance", "bs_mj_prepare", "bs_mj_step"):
        getattr(lib, name).restype = ctypes.c_int
    lib.bs_mj_advance.argtypes = [_P, _P, _P, _P]
    lib.bs_mj_prepare.argtypes = [_P, _P, _P, _D]
    lib.bs_mj_step.argtypes = [_P, _P, _P, _P, _D]
    lib.bs_mj_friction_at.argtypes = [_P, _D]
    lib.bs_mj_friction_at.restype = _D
    lib.bs_mj_run.argtypes = [_P, _P, _P, _P, ctypes.c_long]
    lib.bs_mj_run.restype = ctypes.c_long
    return lib


def _ints(values) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(values, dtype=np.intc).reshape(-1))


class CompiledMuJoCoStep:
    """The C state of one MuJoCo world's step (its settings, carried state and output buffers).

    Parameters
    ----------
    mj_model, mj_data : mujoco.MjModel, mujoco.MjData
        The world's model and data (held by the caller for as long as this object is used).
    foot : int
        The foot's geom.
    ground_geoms : iterable of int
        The ground's geoms.
    qpos_adr, dof_adr, actuators : sequence of int
        The model's coordinates' addresses in qpos and qvel, and the actuated joints' actuators.
    kinks : list of tuple
        :func:`~biped_slide.sim.mujoco_world._kinks` of the terrain.
    terrain : Terrain
        The ground profile (its vertices and slopes: the height under a joint).
    above_ground : sequence of int
        The MuJoCo joints that must stay above the ground (:attr:`below` names the first one that is not).
    passes, elliptic, implicit, excess, stick, margin : see ``ContactSettings``.
    near_kink, contact_margin, off_margin : float
        The distances of ``MuJoCoWorld._one_face_at_kinks``, m.
    variable_mu : bool
        The friction varies along the ground (the foot's x is read after each step).
    friction : FrictionAlong, optional
        The friction along ``terrain`` evaluated in C (:meth:`step` then takes no friction);
        without it a varying friction is the caller's, between :meth:`advance` and :meth:`prepare`.

    Raises
    ------
    CodegenError
        Without a C compiler, MuJoCo's headers or library, or for a failed build.
    """

    def __init__(
        self,
        mj_model: mujoco.MjModel,
        mj_data: mujoco.MjData,
        *,
        foot: int,
        ground_geoms,
        qpos_adr,
        dof_adr,
        actuators,
        kinks: list[tuple[float, float, float, float, int, int]],
        terrain: Terrain,
        above_ground,
        passes: int,
        elliptic: bool,
        implicit: bool,
        excess: float,
        stick: float,
        margin: float,
        near_kink: float,
        contact_margin: float,
        off_margin: float,
        variable_mu: bool,
        friction: FrictionAlong | None = None,
    ) -> None:
        self.lib = _library()  # without a compiler and a cached build: CodegenError (build.compile_shared)
        m = mj_model
        nq = len(qpos_adr)
        ground = np.zeros(m.ngeom, dtype=np.intc)
        ground[list(ground_geoms)] = 1
        identity = bool(np.array_equal(qpos_adr, np.arange(nq)) and np.array_equal(dof_adr, np.arange(nq)))
        # arrays the struct points into, kept alive here
        self._keep = {
            "is_ground": ground,
            "qpos_adr": _ints(qpos_adr),
            "dof_adr": _ints(dof_adr),
            "actuators": _ints(actuators),
            "kinks": np.ascontiguousarray(np.array(kinks, dtype=float).reshape(-1)) if kinks else np.zeros(1),
            "off": np.zeros(max(len(kinks), 1), dtype=np.intc),
            "row_adr": np.zeros(CAPACITY, dtype=np.intc),
            "row_ground": np.zeros(CAPACITY, dtype=np.intc),
            "slid": np.zeros(m.ngeom, dtype=np.intc),
            "slid_decel": np.zeros(m.ngeom),
            "others": np.zeros(CAPACITY, dtype=np.intc),
            "q": np.zeros(nq),
            "v": np.zeros(nq),
            "vert_x": np.ascontiguousarray(terrain.vertices[:, 0], dtype=float),
            "vert_z": np.ascontiguousarray(terrain.vertices[:, 1], dtype=float),
            "slope": np.ascontiguousarray(terrain.slopes, dtype=float),
            "above": _ints(above_ground),
        }
        if friction is not None:
            along = friction.terrain
            self._keep["fric_x"] = np.array(along._x, dtype=float)
            self._keep["fric_s"] = np.ascontiguousarray(along._s_vertex, dtype=float)
            # hypot(1, slope) of each piece as Python computes it (C's hypot may differ in the last bit)
            self._keep["fric_h"] = np.array([math.hypot(1.0, k) for k in along._slope], dtype=float)
        w = _World(
            foot=foot, ngeom=m.ngeom, npair=m.npair, nq=nq, nu=len(actuators), nkinks=len(kinks), passes=passes,
            elliptic=int(elliptic), implicit=int(implicit), identity=int(identity),
            kinematics=int(variable_mu or bool(kinks)), capacity=CAPACITY, excess=excess, stick=stick,
            margin=margin, near_kink=near_kink, contact_margin=contact_margin, off_margin=off_margin,
            nvert=0 if terrain.is_flat else len(terrain.vertices), nabove=len(above_ground), below=-1,
        )  # fmt: skip
        if friction is not None:
            f = friction.friction
            w.friction_kind, w.nfric = 1, len(friction.terrain.vertices)
            w.mean, w.amplitude, w.wavelength, w.phase = f.mean, f.amplitude, f.wavelength, f.phase
        for name, array in self._keep.items():  # (fric_* only with a friction along the ground)
            setattr(w, name, array.ctypes.data)
        self.world = w
        #: The state after the last step, in the model's coordinates (buffers the C step overwrites).
        self.q, self.v = self._keep["q"], self._keep["v"]
        self._others = self._keep["others"]
        self.tau = np.zeros(len(actuators))
        self._m, self._d = ctypes.c_void_p(m._address), ctypes.c_void_p(mj_data._address)
        self._w = ctypes.c_void_p(ctypes.addressof(w))
        self._tau_p = ctypes.c_void_p(self.tau.ctypes.data)
        self._advance, self._prepare, self._step = self.lib.bs_mj_advance, self.lib.bs_mj_prepare, self.lib.bs_mj_step

    def reset(self) -> None:
        """Forget the last step's slip and contacts.

        The friction set and the pairs switched off stay known: they are the
        model's (its ``pair_friction`` and ``pair_margin``), which a reset of
        the state does not change, as in ``MuJoCoWorld.reset``'s Python methods.
        """
        w = self.world
        w.nrows = w.nothers = w.foot_contact = 0
        self._keep["slid"][:] = 0

    def _check(self, status: int) -> None:
        """Raise for a status of mujoco_step.c: -1 a torque that is not finite, -2 too many foot contacts."""
        if status == -1:
            raise CodegenError(f"the compiled MuJoCo step refused the torque {self.tau.tolist()}")
        if status != 0:
            raise CodegenError(f"the foot has more than {CAPACITY} contacts with the ground")

    def advance(self) -> None:
        """``bs_mj_advance`` with :attr:`tau`: the step up to the friction at the foot (see :meth:`foot_x`)."""
        self._check(self._advance(self._m, self._d, self._w, self._tau_p))

    def prepare(self, mu: float) -> None:
        """``bs_mj_prepare``: the friction at the foot set, ``mj_step1`` and the foot's rows."""
        self._check(self._prepare(self._m, self._d, self._w, mu))

    def step(self, mu: float) -> None:
        """``bs_mj_step`` with :attr:`tau`: a whole step (``mu`` the friction, unless it varies along the ground)."""
        self._check(self._step(self._m, self._d, self._w, self._tau_p, mu))

    def run(self, loop: Loop, n: int) -> int:
        """``bs_mj_run``: at most ``n`` ticks of ``loop``'s C controller and this step; the ticks run.

        Fewer than ``n`` when the robot fell (the last tick is the one after
        which ``MuJoCoWorld.fall_reason`` names the fall).

        Raises
        ------
        CodegenError
            For a status of :meth:`step` (the torques were not finite, or the foot had too many contacts).
        """
        done = int(self.lib.bs_mj_run(self._m, self._d, self._w, ctypes.byref(loop), n))
        if done < 0:
            self._check(done)
        return done

    def friction_at(self, x: float) -> float:
        """The friction along the ground at x, computed in C (with ``friction`` given)."""
        return self.lib.bs_mj_friction_at(self._w, x)

    @property
    def foot_x(self) -> float:
        """The foot's world x after :meth:`advance`, m (for the friction at the foot)."""
        return self.world.foot_x

    @property
    def force(self) -> tuple[float, float]:
        """[F_x, F_y] on the foot over the last step, the paper's plane, N."""
        f = self.world.force
        return f[0], f[1]

    @property
    def foot_contact(self) -> bool:
        return bool(self.world.foot_contact)

    @property
    def below(self) -> int:
        """The first of the above-ground joints below the ground at the current state, or -1."""
        return self.world.below

    @property
    def others(self) -> list[int]:
        """Robot geoms other than the foot touching the ground in the last step."""
        n = self.world.nothers
        return self._others[:n].tolist() if n else []
