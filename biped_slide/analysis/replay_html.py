"""A run replayed in the browser: one self-contained HTML page, a canvas, a time slider.

:func:`write_html` embeds :class:`~biped_slide.analysis.frames.ReplayFrames`
(the geometry the GIF draws too) as JSON in the page of
:mod:`biped_slide.analysis.replay_page`, whose
inline script draws each frame on a 2-D canvas as :mod:`biped_slide.analysis.video`
draws the GIF's: the ground profile with its friction band and distance
marks, the links in colour, the foot, the contact point and the CoM, the
time, mode and mu overlay, and the legend.  Below the canvas: play/pause, a
slider over the frames, the time and mode, a speed choice and a loop switch.
The page loads nothing else (no script, style, font or image from anywhere),
so it opens from a file with no network.

A planar robot needs no 3-D scene: a canvas page is a few kilobytes of
script written here, where a three.js or MeshCat page would carry a bundled
library of several hundred kilobytes (and MeshCat's export also needs its
server running while the page is written).

Numbers are rounded to what a screen shows: positions to 1 mm, times to
1 ms, friction coefficients to 0.001.
"""

from __future__ import annotations

import html
import json
import math
import re
from pathlib import Path

import numpy as np

from biped_slide.analysis.frames import SCENE, ReplayError, ReplayFrames
from biped_slide.analysis.replay_page import PAGE

#: Frames per second of the page's data (its animation runs at the display's rate, showing the latest frame).
HTML_FPS = 60.0


def _rounded(values: np.ndarray, digits: int) -> list:
    """A flat list of floats rounded to ``digits`` decimals; NaN becomes None (JSON null)."""
    out = []
    for v in np.asarray(values, dtype=float).ravel():
        if math.isfinite(v):
            r = round(float(v), digits)
            out.append(int(r) if r == int(r) else r)
        else:
            out.append(None)
    return out


def replay_data(frames: ReplayFrames) -> dict:
    """The JSON-ready content of the page: the scene's style, the links, and every frame's numbers."""
    if len(frames) == 0:
        raise ReplayError("no frames to write")
    modes = sorted(set(frames.mode), key=frames.mode.index)
    return {
        "title": frames.title,
        "fps": frames.fps,
        "scene": {k: (list(v) if isinstance(v, tuple) else v) for k, v in SCENE.items()},
        "links": [
            {"name": link.name, "role": link.role, "colour": link.colour, "width": round(link.width, 4)}
            for link in frames.links
        ],
        "segment_link": [int(i) for i in frames.segment_link],
        "t": _rounded(frames.t, 3),
        "modes": modes,
        "mode": [modes.index(m) for m in frames.mode],
        "segments": _rounded(frames.segments, 3),
        "foot": _rounded(frames.foot, 3),
        "contact": _rounded(frames.contact, 3),
        "com": _rounded(frames.com, 3),
        "in_contact": [int(bool(c)) for c in frames.in_contact],
        "mu": _rounded(frames.mu, 3),
        "mu_est": _rounded(frames.mu_est, 3),
        "foot_radius": round(frames.foot_radius, 4),
        "ground": _rounded(frames.ground, 3),
        "friction": _rounded(frames.friction, 3),
    }


def render_html(frames: ReplayFrames) -> str:
    """The replay page of ``frames`` as one HTML string."""
    data = json.dumps(replay_data(frames), separators=(",", ":"), allow_nan=False)
    data = data.replace("</", "<\\/")  # nothing in the data can close its <script> element
    template = PAGE
    title = html.escape(frames.title or "biped_slide replay")
    fill = {"__TITLE__": title, "__DATA__": data}
    return re.sub("__TITLE__|__DATA__", lambda m: fill[m.group(0)], template)


def write_html(frames: ReplayFrames, path: Path) -> Path:
    """Write the replay page of ``frames`` to ``path``; return it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(render_html(frames), encoding="utf-8")
    return path
