"""The drawn geometry of a run, frame by frame: what the GIF and the HTML replay both show.

The robot is planar, so each frame is a set of 2-D segments in the paper's
plane (x forward, y up; :mod:`biped_slide.conventions`).  The segments come
from the model's kinematic tree, not from a fixed robot:

* a *link* is the body carried by one joint after the prismatic base (the
  torso, thigh and calf of Table 1; an arm link or a longer leg of another
  URDF alike), with the massless links fixed to it (the foot) merged in, as
  Pinocchio merges them;
* its segments run from its joint's origin to the origin of each child joint
  and of each link fixed to it (the knee for the thigh, the foot frame for the
  calf): forward kinematics (Pinocchio's ``oMi``) at the logged q places them;
* a link whose ``<visual>`` box, cylinder or sphere reaches beyond all those
  points, along the direction of the visual's centre, gets one more segment
  to the visual's far end: the torso, whose only child joint (the hip) is its
  own origin, is drawn to the top of its 0.40 m box centred 0.20 m above the
  hip; a link with neither, to twice its centre of mass (a uniform rod's far
  end);
* a link's drawn thickness is its visual's extent across the segment in the
  plane (0.03 m without a visual).

The foot is the sphere of radius ``foot_radius`` centred on ``foot_frame``;
the contact point is its lowest point (:meth:`BipedModel.contact_point`).
The ground is :attr:`Terrain.vertices` over the stretch the run covers, and
the friction along it is sampled from the scenario's :class:`Friction`.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from biped_slide.conventions import N_BASE, NORMAL, PLANE
from biped_slide.errors import BipedSlideError
from biped_slide.model import BipedModel
from biped_slide.scenario import ScenarioRun
from biped_slide.sim.terrain import Friction, Terrain

#: Colour of each link role (hex RGB); links of no known role take OTHER_COLOURS in turn.
ROLE_COLOURS: dict[str, str] = {"torso": "#2f6db5", "thigh": "#e8730c", "calf": "#2b9a48"}
OTHER_COLOURS: tuple[str, ...] = ("#9b3fb5", "#c8283d", "#0f8a9a", "#b08a00", "#5c5c8a")
#: Words in a link's name that give it a role (lower case, first match wins).
ROLE_WORDS: dict[str, tuple[str, ...]] = {
    "torso": ("torso", "trunk", "pelvis", "body"),
    "thigh": ("thigh", "femur", "upper_leg"),
    "calf": ("calf", "shank", "shin", "tibia", "lower_leg"),
}
#: Drawn thickness of a link without a visual, m.
DEFAULT_WIDTH = 0.03
#: Length below which a segment counts as a point, m.
_TINY = 1e-9
#: How far a visual must reach beyond a link's joints to add a segment of its own, m.
_REACH = 1e-3


def _ramp(stops: Sequence[str], n: int) -> tuple[str, ...]:
    """n colours evenly along the piecewise-linear ramp through the hex colours ``stops``."""
    rgb = np.array([[int(c[i : i + 2], 16) for i in (1, 3, 5)] for c in stops], dtype=float)
    at = np.linspace(0.0, 1.0, len(stops))
    rows = np.round([[np.interp(k / (n - 1), at, rgb[:, c]) for c in range(3)] for k in range(n)]).astype(int)
    return tuple(f"#{r:02x}{g:02x}{b:02x}" for r, g, b in rows)


#: How both replays frame and colour the scene (the HTML page receives these numbers as they are).
SCENE: dict = {
    "view_height_m": 1.6,  # height of the world the image shows, m
    "ground_at": 0.76,  # where the ground under the foot sits, as a fraction of the image height from the top
    "band_m": 0.05,  # thickness of the friction band under the ground line, m
    "tick_m": 0.5,  # distance marks along the ground every tick_m (labelled every 2 tick_m), m
    "background": "#f3f5f8",
    "panel": "#ffffff",
    "text": "#1d232b",
    "earth": "#cfcbc4",
    "ground_line": "#4b3b26",
    "outline": "#1d232b",
    "joint": "#ffffff",
    "foot": "#3c3c3c",
    "contact": "#d62828",
    "com": "#111111",
    "mu_scale": (0.0, 0.4),  # friction coefficients coloured from the first ramp colour to the last
    "mu_colours": _ramp(("#a6d8f7", "#f2d36b", "#b3461f"), 16),  # icy blue, yellow, rough red-brown
    "mode_colours": {"sliding": "#2f6db5", "stopping": "#b06a00", "standing": "#2b9a48"},
}


def mu_colour_index(mu: float) -> int:
    """Index into ``SCENE["mu_colours"]`` of friction coefficient ``mu`` (clipped to ``SCENE["mu_scale"]``)."""
    lo, hi = SCENE["mu_scale"]
    n = len(SCENE["mu_colours"])
    return int(np.clip(math.floor((mu - lo) / (hi - lo) * n), 0, n - 1))


class ReplayError(BipedSlideError):
    """Inputs of a replay that do not fit together (lengths, rates, an empty log)."""


@dataclass(frozen=True)
class Link:
    """One drawn link of the chain.

    Attributes
    ----------
    name : str
        The URDF link carried by the joint.
    joint : int
        Pinocchio index of that joint.
    role : str
        ``torso``, ``thigh``, ``calf`` or ``other`` (from the link's name, :data:`ROLE_WORDS`).
    colour : str
        Hex RGB colour ``#rrggbb``.
    width : float
        Drawn thickness, m.
    ends : numpy.ndarray
        (k, 3) far ends of its k segments in the joint frame, m; each segment starts at the joint origin.
    """

    name: str
    joint: int
    role: str
    colour: str
    width: float
    ends: np.ndarray

    @property
    def lengths(self) -> np.ndarray:
        """Length of each segment, m."""
        return np.linalg.norm(self.ends, axis=1)


def _role(name: str) -> str:
    low = name.lower()
    for role, words in ROLE_WORDS.items():
        if any(w in low for w in words):
            return role
    return "other"


def _floats(text: str | None, default: Sequence[float]) -> np.ndarray:
    return np.array([float(x) for x in text.split()]) if text else np.array(default, dtype=float)


@dataclass(frozen=True)
class _Shape:
    """A visual primitive in its joint's frame: centre, rotation, and its support (half-extent) function."""

    centre: np.ndarray
    rotation: np.ndarray
    kind: str
    size: np.ndarray  # box: half sides; cylinder: (radius, half length); sphere: (radius,)

    def support(self, u: np.ndarray) -> float:
        """max over the shape of (p - centre) . u for a unit direction u (joint frame)."""
        w = self.rotation.T @ u
        if self.kind == "box":
            return float(np.abs(w) @ self.size)
        if self.kind == "cylinder":
            r, h = self.size
            return float(h * abs(w[2]) + r * math.sqrt(max(0.0, 1.0 - w[2] ** 2)))
        return float(self.size[0])


def _visual_shapes(model: BipedModel) -> dict[int, list[_Shape]]:
    """Box, cylinder and sphere visuals of each joint's links (merged fixed links included, the foot, drawn as
    its sphere, left out), in the joint's frame."""
    root = ET.parse(model.urdf_path).getroot()
    visuals = {link.get("name"): link.findall("visual") for link in root.iter("link")}
    shapes: dict[int, list[_Shape]] = {}
    for frame in model.model.frames:
        if frame.type != pin.FrameType.BODY or frame.parentJoint <= N_BASE or frame.name == model.foot_frame:
            continue
        for visual in visuals.get(frame.name, []):
            origin = visual.find("origin")
            xyz = _floats(origin.get("xyz") if origin is not None else None, (0, 0, 0))
            rpy = _floats(origin.get("rpy") if origin is not None else None, (0, 0, 0))
            R = np.array(frame.placement.rotation) @ pin.rpy.rpyToMatrix(*rpy)
            centre = np.array(frame.placement.rotation) @ xyz + np.array(frame.placement.translation)
            geometry = visual.find("geometry")
            if geometry is None:
                continue
            if (box := geometry.find("box")) is not None:
                shape = _Shape(centre, R, "box", _floats(box.get("size"), (0, 0, 0)) / 2.0)
            elif (cyl := geometry.find("cylinder")) is not None:
                size = np.array([float(cyl.get("radius", 0.0)), float(cyl.get("length", 0.0)) / 2.0])
                shape = _Shape(centre, R, "cylinder", size)
            elif (sph := geometry.find("sphere")) is not None:
                shape = _Shape(centre, R, "sphere", np.array([float(sph.get("radius", 0.0))]))
            else:  # a mesh: its extent is unknown without loading it
                continue
            shapes.setdefault(int(frame.parentJoint), []).append(shape)
    return shapes


def chain_links(model: BipedModel) -> list[Link]:
    """The drawn links of ``model``, in joint order (see the module's notes for the rules).

    Parameters
    ----------
    model : BipedModel
        Any planar chain :class:`BipedModel` accepts.

    Returns
    -------
    list of Link
        One per joint after the prismatic base.
    """
    pm = model.model
    shapes = _visual_shapes(model)
    pin.forwardKinematics(pm, model.data, pin.neutral(pm))
    links: list[Link] = []
    n_other = 0
    for j in range(N_BASE + 1, pm.njoints):
        body = [f for f in pm.frames if f.type == pin.FrameType.BODY and f.parentJoint == j]
        primary = next((f for f in body if pm.frames[f.parentFrame].type == pin.FrameType.JOINT), None)
        name = primary.name if primary is not None else pm.names[j]
        ends = [np.array(pm.jointPlacements[c].translation) for c in range(j + 1, pm.njoints) if pm.parents[c] == j]
        ends += [np.array(f.placement.translation) for f in body if f is not primary]
        ends = [e for e in ends if np.linalg.norm(e) > _TINY]
        mine = shapes.get(j, [])
        for shape in mine:  # a visual reaching beyond every joint of the link (the torso's top) adds its far end
            distance = float(np.linalg.norm(shape.centre))
            if distance <= _TINY:
                continue
            u = shape.centre / distance
            tip = shape.centre + shape.support(u) * u
            if float(tip @ u) > max((float(e @ u) for e in ends), default=0.0) + _REACH:
                ends.append(tip)
        if not ends:  # no joint beyond the origin and no visual: a uniform rod's far end, twice the CoM
            lever = np.array(pm.inertias[j].lever)
            if np.linalg.norm(lever) > _TINY:
                ends.append(2.0 * lever)
        # thickness: the first visual's extent across the first segment, in the plane
        width = DEFAULT_WIDTH
        if mine and ends:
            normal = np.array(model.data.oMi[j].rotation).T @ NORMAL  # the plane's normal in the joint frame
            across = np.cross(normal, ends[0])
            width = 2.0 * mine[0].support(across / np.linalg.norm(across))
        role = _role(name)
        if role == "other":
            colour = OTHER_COLOURS[n_other % len(OTHER_COLOURS)]
            n_other += 1
        else:
            colour = ROLE_COLOURS[role]
        links.append(Link(name, j, role, colour, float(width), np.array(ends, dtype=float).reshape(-1, 3)))
    return links


def link_segments(model: BipedModel, links: Sequence[Link], q: np.ndarray) -> np.ndarray:
    """World segments of ``links`` at configuration ``q``: (n_segments, 2, 2), [segment, start/end, (x, y)], m.

    Segments are in link order, each link's in the order of :attr:`Link.ends`.
    """
    q = model.check_q(q)
    pin.forwardKinematics(model.model, model.data, q)
    out = []
    for link in links:
        M = model.data.oMi[link.joint]
        R, p = np.array(M.rotation), np.array(M.translation)
        start = PLANE @ p
        for end in link.ends:
            out.append((start, PLANE @ (R @ end + p)))
    return np.array(out, dtype=float).reshape(-1, 2, 2)


@dataclass(frozen=True)
class ReplayFrames:
    """A run's drawn geometry at the frame times of a replay.

    Attributes
    ----------
    links : tuple of Link
        The drawn links.
    segment_link : numpy.ndarray
        (n_segments,) index into ``links`` of each segment.
    tick : numpy.ndarray
        (n,) row of the log each frame shows.
    t : numpy.ndarray
        (n,) its time, s.
    mode : tuple of str
        (n,) the controller's mode.
    segments : numpy.ndarray
        (n, n_segments, 2, 2) link segments, m.
    foot : numpy.ndarray
        (n, 2) foot sphere centre, m.
    contact : numpy.ndarray
        (n, 2) contact point (the sphere's lowest point), m.
    com : numpy.ndarray
        (n, 2) whole-body centre of mass, m.
    in_contact : numpy.ndarray
        (n,) the engine sensed a normal force.
    mu : numpy.ndarray
        (n,) the ground's friction coefficient under the foot.
    mu_est : numpy.ndarray
        (n,) the controller's estimate mu* (NaN where not logged).
    foot_radius : float
        m.
    ground : numpy.ndarray
        (m, 2) ground profile vertices covering the run's stretch, m.
    friction : numpy.ndarray
        (k, 2) samples (x, mu) of the friction along that stretch.
    fps : float
        Frames per second of the replay.
    title : str
    """

    links: tuple[Link, ...]
    segment_link: np.ndarray
    tick: np.ndarray
    t: np.ndarray
    mode: tuple[str, ...]
    segments: np.ndarray
    foot: np.ndarray
    contact: np.ndarray
    com: np.ndarray
    in_contact: np.ndarray
    mu: np.ndarray
    mu_est: np.ndarray
    foot_radius: float
    ground: np.ndarray
    friction: np.ndarray
    fps: float
    title: str = ""

    def __len__(self) -> int:
        return len(self.t)


def frame_ticks(t: np.ndarray, fps: float) -> np.ndarray:
    """Rows of a log with times ``t`` nearest to the frame times t[0] + k / fps, k = 0, 1, ... (one per frame)."""
    t = np.asarray(t, dtype=float)
    if not (math.isfinite(fps) and fps > 0.0):
        raise ReplayError(f"frames per second must be a positive number, got {fps!r}")
    if t.ndim != 1 or len(t) == 0 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0.0):
        raise ReplayError(f"log times must be a non-empty increasing sequence, got {len(t)} values")
    n = math.floor((t[-1] - t[0]) * fps + 1e-9) + 1
    if len(t) == 1:
        return np.zeros(1, dtype=int)
    target = t[0] + np.arange(n) / fps
    k = np.clip(np.searchsorted(t, target), 1, len(t) - 1)
    k = np.where(np.abs(t[k - 1] - target) <= np.abs(t[k] - target), k - 1, k)
    return np.unique(k)


def ground_stretch(terrain: Terrain, x_lo: float, x_hi: float) -> np.ndarray:
    """Ground profile vertices from x_lo to x_hi: the ends on the profile, the kinks in between, m."""
    v = terrain.vertices
    inner = v[(v[:, 0] > x_lo) & (v[:, 0] < x_hi)]
    return np.vstack([[x_lo, terrain.height(x_lo)], inner, [x_hi, terrain.height(x_hi)]])


def friction_samples(friction: Friction, terrain: Terrain, x_lo: float, x_hi: float, step: float = 0.05) -> np.ndarray:
    """(k, 2) samples (x, mu(x)) of the friction along the ground; two when it is constant."""
    mu_x = friction.on(terrain)
    if friction.amplitude == 0.0:
        xs = np.array([x_lo, x_hi])
    else:
        xs = np.linspace(x_lo, x_hi, max(2, math.ceil((x_hi - x_lo) / step) + 1))
    return np.column_stack([xs, [mu_x(float(x)) for x in xs]])


def replay_frames(
    model: BipedModel,
    terrain: Terrain,
    friction: Friction,
    q: np.ndarray,
    t: np.ndarray,
    mode: Sequence[str],
    fps: float,
    mu: np.ndarray | None = None,
    mu_est: np.ndarray | None = None,
    in_contact: np.ndarray | None = None,
    margin: float = 3.0,
    title: str = "",
) -> ReplayFrames:
    """The drawn geometry of a logged run at ``fps`` frames per second of its simulated time.

    Parameters
    ----------
    model : BipedModel
        The robot that ran.
    terrain : Terrain
        Its ground.
    friction : Friction
        The ground's friction along s.
    q : numpy.ndarray
        (n, nq) logged configurations.
    t : numpy.ndarray
        (n,) their times, s.
    mode : sequence of str
        (n,) controller modes.
    fps : float
        Frames per second; each frame shows the log row nearest its time.
    mu : numpy.ndarray, optional
        (n,) friction under the foot as the engine applied it (the log's ``mu_true``);
        computed from ``friction`` at the contact point when omitted.
    mu_est : numpy.ndarray, optional
        (n,) the controller's mu* (the log's ``mu_est``).
    in_contact : numpy.ndarray, optional
        (n,) contact flags; when omitted, the contact point within 1 mm of the ground.
    margin : float
        Ground drawn beyond the run's stretch on either side, m.
    title : str
        A label for the replay.
    """
    q = np.asarray(q, dtype=float)
    t = np.asarray(t, dtype=float)
    n = len(t)
    if q.ndim != 2 or q.shape != (n, model.nq):
        raise ReplayError(f"q must have shape ({n}, {model.nq}) to match {n} log times, got {q.shape}")
    for label, arr in (("mode", mode), ("mu", mu), ("mu_est", mu_est), ("in_contact", in_contact)):
        if arr is not None and len(arr) != n:
            raise ReplayError(f"{label} has {len(arr)} rows, the log has {n}")
    ticks = frame_ticks(t, fps)
    links = tuple(chain_links(model))
    segment_link = np.array([i for i, link in enumerate(links) for _ in link.ends], dtype=int)
    segments = np.array([link_segments(model, links, q[k]) for k in ticks]).reshape(len(ticks), -1, 2, 2)
    contact = np.array([model.contact_point(q[k]) for k in ticks])
    foot = np.array([model.foot_centre(q[k]) for k in ticks])
    com = np.array([model.com(q[k]) for k in ticks])
    mu_x = friction.on(terrain)
    mu_f = np.asarray(mu, dtype=float)[ticks] if mu is not None else np.array([mu_x(float(x)) for x in contact[:, 0]])
    est = np.asarray(mu_est, dtype=float)[ticks] if mu_est is not None else np.full(len(ticks), np.nan)
    if in_contact is not None:
        touch = np.asarray(in_contact, dtype=bool)[ticks]
    else:
        touch = np.array([terrain.closest(c).distance <= model.foot_radius + 1e-3 for c in foot])
    xs = np.concatenate([segments[..., 0].ravel(), foot[:, 0]])
    x_lo, x_hi = float(np.min(xs)) - margin, float(np.max(xs)) + margin
    return ReplayFrames(
        links=links,
        segment_link=segment_link,
        tick=ticks,
        t=t[ticks],
        mode=tuple(str(mode[k]) for k in ticks),
        segments=segments,
        foot=foot,
        contact=contact,
        com=com,
        in_contact=touch,
        mu=mu_f,
        mu_est=est,
        foot_radius=model.foot_radius,
        ground=ground_stretch(terrain, x_lo, x_hi),
        friction=friction_samples(friction, terrain, x_lo, x_hi),
        fps=float(fps),
        title=title,
    )


def run_frames(run: ScenarioRun, columns: dict[str, np.ndarray], fps: float, title: str = "") -> ReplayFrames:
    """:func:`replay_frames` of a finished run and its log columns (``t_s``, ``mode``, ``mu_true``, ``mu_est``,
    ``in_contact``; :func:`biped_slide.analysis.log.log_columns`)."""
    return replay_frames(
        run.model,
        run.terrain,
        run.friction,
        np.asarray(run.log.q, dtype=float).reshape(len(columns["t_s"]), run.model.nq),
        columns["t_s"],
        columns["mode"],
        fps,
        mu=columns.get("mu_true"),
        mu_est=columns.get("mu_est"),
        in_contact=columns.get("in_contact"),
        title=title,
    )
