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
``MjData`` are passed by address (``_address``).  The C struct's layout is
checked against the ``ctypes`` mirror on loading.
"""

from __future__ import annotations

import ctypes
import math
from functools import cache
from pathlib import Path

import mujoco
import numpy as np

from biped_slide import build
from biped_slide.errors import CodegenError
from biped_slide.sim.native import HEADER, LoopIO
from biped_slide.sim.terrain import FrictionAlong, Terrain

SOURCE = Path(__file__).with_name("mujoco_step.c")
STEM = "bs_mujoco_step"
#: Room for the foot's contacts and the other geoms touching the ground, per step.
CAPACITY = 64

_P, _D, _I = ctypes.c_void_p, ctypes.c_double, ctypes.c_int


class _World(ctypes.Structure):
    """ctypes mirror of ``bs_mj_world`` (``mujoco_step.c``)."""

    _fields_ = [
        ("foot", _I), ("ngeom", _I), ("npair", _I), ("nq", _I), ("nu", _I), ("nkinks", _I), ("passes", _I),
        ("elliptic", _I), ("implicit", _I), ("identity", _I), ("kinematics", _I), ("capacity", _I),
        ("excess", _D), ("stick", _D), ("margin", _D), ("near_kink", _D), ("contact_margin", _D),
        ("off_margin", _D),
        ("is_ground", _P), ("qpos_adr", _P), ("dof_adr", _P), ("actuators", _P), ("kinks", _P),
        ("nvert", _I), ("nabove", _I), ("vert_x", _P), ("vert_z", _P), ("slope", _P), ("above", _P),
        ("friction_kind", _I), ("nfric", _I), ("mean", _D), ("amplitude", _D), ("wavelength", _D), ("phase", _D),
        ("fric_x", _P), ("fric_s", _P), ("fric_h", _P),
        ("mu_set_valid", _I), ("noff", _I), ("nrows", _I), ("nothers", _I), ("foot_contact", _I), ("below", _I),
        ("mu", _D), ("mu_set", _D), ("foot_x", _D),
        ("off", _P), ("row_adr", _P), ("row_ground", _P), ("slid", _P), ("slid_decel", _P),
        ("others", _P), ("q", _P), ("v", _P), ("force", _D * 2),
    ]  # fmt: skip


class Loop(ctypes.Structure):
    """ctypes mirror of ``bs_mj_loop`` (``mujoco_step.c``): the closed loop of :meth:`CompiledMuJoCoStep.run`."""

    _fields_ = [
        ("io", LoopIO), ("force", _D * 2), ("airborne", _D), ("dt", _D), ("max_airborne", _D), ("mu", _D),
        ("ticks", ctypes.c_long), ("torso", _I),
    ]  # fmt: skip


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
    path = build.cached_library(
        STEM, SOURCE, cflags=cflags, include_dirs=[include, SOURCE.parent], libraries=("m", f":{mj.name}"),
        headers=[SOURCE.with_name("terrain_friction.h"), HEADER],
    )  # fmt: skip
    lib = build.load_library(path)
    lib.bs_mj_world_size.restype = ctypes.c_size_t
    if lib.bs_mj_world_size() != ctypes.sizeof(_World):
        raise CodegenError(
            f"{path}: bs_mj_world has {lib.bs_mj_world_size()} bytes, its mirror {ctypes.sizeof(_World)}"
        )
    for name in ("bs_mj_advance", "bs_mj_prepare", "bs_mj_step"):
        getattr(lib, name).restype = ctypes.c_int
    lib.bs_mj_advance.argtypes = [_P, _P, _P, _P]
    lib.bs_mj_prepare.argtypes = [_P, _P, _P, _D]
    lib.bs_mj_step.argtypes = [_P, _P, _P, _P, _D]
    lib.bs_mj_friction_at.argtypes = [_P, _D]
    lib.bs_mj_friction_at.restype = _D
    lib.bs_mj_loop_size.restype = ctypes.c_size_t
    if lib.bs_mj_loop_size() != ctypes.sizeof(Loop):
        raise CodegenError(f"{path}: bs_mj_loop has {lib.bs_mj_loop_size()} bytes, its mirror {ctypes.sizeof(Loop)}")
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
