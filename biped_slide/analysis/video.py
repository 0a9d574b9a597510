"""An animation of a run as a GIF: the links in colour over the ground, with time, mode and friction.

Each frame draws :class:`~biped_slide.analysis.frames.ReplayFrames` (the
same geometry the HTML replay shows) with Pillow, no screen and no GPU:
the ground profile with a band coloured by the friction coefficient under
it and distance marks every ``SCENE["tick_m"]``, the links as thick
segments in their role's colour (torso, thigh, calf, others), the joints,
the foot sphere, the contact point (filled while the foot touches, a ring
in flight) and the centre of mass; an overlay of the time, the controller's
mode and mu under the foot beside the estimate mu*; the value of mu in a
label under the foot; and a legend.  The camera follows the contact point
and keeps the ground under it at a fixed height of the image.

Frames are quantised onto one fixed palette that holds every colour of the
scene exactly, so the output is deterministic and each link's colour appears
in the GIF as in :data:`~biped_slide.analysis.frames.ROLE_COLOURS`.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from functools import lru_cache
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from biped_slide.analysis.frames import OTHER_COLOURS, ROLE_COLOURS, SCENE, ReplayError, ReplayFrames, mu_colour_index

#: Frames per second of the GIF (a GIF's frame delay is counted in 10 ms).
GIF_FPS = 25.0
#: Smallest image the GIF is written at, pixels (width, height).
MIN_SIZE = (640, 360)

RGB = tuple[int, int, int]


def hex_rgb(colour: str) -> RGB:
    """``#rrggbb`` as an (r, g, b) tuple of 0-255 integers."""
    return (int(colour[1:3], 16), int(colour[3:5], 16), int(colour[5:7], 16))


@lru_cache(maxsize=8)
def _font(size: int, bold: bool = False) -> ImageFont.FreeTypeFont | ImageFont.ImageFont:
    """DejaVu Sans as shipped with matplotlib (it has the Greek letters), else Pillow's own font."""
    import matplotlib

    name = "DejaVuSans-Bold.ttf" if bold else "DejaVuSans.ttf"
    path = Path(matplotlib.get_data_path()) / "fonts" / "ttf" / name
    try:
        return ImageFont.truetype(str(path), size)
    except OSError:  # pragma: no cover - matplotlib always ships it
        return ImageFont.load_default(size)


def _palette_image(frames: ReplayFrames) -> Image.Image:
    """A "P" image whose palette holds the scene's colours and the text's anti-aliasing shades."""
    exact = [SCENE[k] for k in ("background", "panel", "text", "earth", "ground_line", "outline", "joint", "foot")]
    exact += [SCENE[k] for k in ("contact", "com")]
    exact += list(SCENE["mu_colours"]) + list(SCENE["mode_colours"].values())
    exact += list(ROLE_COLOURS.values()) + list(OTHER_COLOURS) + [link.colour for link in frames.links]
    colours: list[RGB] = []
    for c in exact:
        rgb = hex_rgb(c)
        if rgb not in colours:
            colours.append(rgb)
    text = np.array(hex_rgb(SCENE["text"]), dtype=float)
    for back in ("panel", "background", "earth"):
        b = np.array(hex_rgb(SCENE[back]), dtype=float)
        for k in range(1, 12):
            rgb = tuple(round(v) for v in text + (b - text) * k / 12)
            if rgb not in colours:
                colours.append(rgb)
    if len(colours) > 256:  # pragma: no cover - a robot with some 170 links
        raise ReplayError(f"the scene needs {len(colours)} colours, a GIF holds 256")
    flat = [v for rgb in colours for v in rgb]
    flat += flat[:3] * (256 - len(colours))
    pal = Image.new("P", (1, 1))
    pal.putpalette(flat)
    return pal


class _Camera:
    """World (m, paper plane) to pixels for one frame: follows the contact point."""

    def __init__(self, frames: ReplayFrames, k: int, size: tuple[int, int]) -> None:
        self.w, self.h = size
        self.scale = self.h / SCENE["view_height_m"]
        self.cx = float(frames.contact[k, 0])
        self.cy = float(np.interp(self.cx, frames.ground[:, 0], frames.ground[:, 1]))
        self.x_lo = self.cx - 0.5 * self.w / self.scale
        self.x_hi = self.cx + 0.5 * self.w / self.scale

    def px(self, x: float, y: float) -> tuple[float, float]:
        return (0.5 * self.w + (x - self.cx) * self.scale, SCENE["ground_at"] * self.h - (y - self.cy) * self.scale)


def _text_box(draw: ImageDraw.ImageDraw, xy: tuple[float, float], lines: list[tuple[str, str]], size: int) -> None:
    """Lines of (text, colour) on a panel with its top-left corner at xy."""
    font = _font(size)
    pad, gap = size // 2, size // 4
    widths = [draw.textlength(t, font=font) for t, _ in lines]
    height = len(lines) * (size + gap) - gap
    x, y = xy
    draw.rectangle([x, y, x + max(widths) + 2 * pad, y + height + 2 * pad], fill=SCENE["panel"], outline=SCENE["text"])
    for i, (t, colour) in enumerate(lines):
        draw.text((x + pad, y + pad + i * (size + gap)), t, fill=colour, font=font)


def _mu_text(mu: float) -> str:
    return "n/a" if not math.isfinite(mu) else f"{mu:.3f}"


def draw_frame(frames: ReplayFrames, k: int, size: tuple[int, int] = MIN_SIZE) -> Image.Image:
    """Frame ``k`` of ``frames`` as an RGB image of ``size`` (width, height) pixels."""
    w, h = size
    cam = _Camera(frames, k, size)
    img = Image.new("RGB", size, SCENE["background"])
    draw = ImageDraw.Draw(img)
    u = h / 360.0  # the layout's unit: one pixel at 360 px high
    s = cam.scale

    # ground: earth under the profile, the friction band, the profile line
    g = frames.ground
    inside = (g[:, 0] > cam.x_lo) & (g[:, 0] < cam.x_hi)
    xs = np.concatenate([[cam.x_lo], g[inside, 0], [cam.x_hi]])
    f = frames.friction
    fx = f[(f[:, 0] > cam.x_lo) & (f[:, 0] < cam.x_hi), 0]
    xs_band = np.unique(np.concatenate([xs, fx]))

    def height(x: np.ndarray | float) -> np.ndarray:
        return np.interp(x, g[:, 0], g[:, 1])

    profile = [cam.px(x, y) for x, y in zip(xs, height(xs), strict=True)]
    draw.polygon([*profile, (w, h), (0, h)], fill=SCENE["earth"])
    band = SCENE["band_m"]
    for xa, xb in itertools.pairwise(xs_band):
        mu = float(np.interp(0.5 * (xa + xb), f[:, 0], f[:, 1]))
        ya, yb = float(height(xa)), float(height(xb))
        quad = [cam.px(xa, ya), cam.px(xb, yb), cam.px(xb, yb - band), cam.px(xa, ya - band)]
        draw.polygon(quad, fill=SCENE["mu_colours"][mu_colour_index(mu)])
    draw.line(profile, fill=SCENE["ground_line"], width=max(2, round(2 * u)))
    tick = SCENE["tick_m"]
    label_font = _font(round(10 * u))
    for i in range(math.ceil(cam.x_lo / tick), math.floor(cam.x_hi / tick) + 1):
        x = i * tick
        px, py = cam.px(x, float(height(x)) - band)
        draw.line([(px, py), (px, py + 6 * u)], fill=SCENE["ground_line"], width=max(1, round(u)))
        if i % 2 == 0:
            draw.text((px, py + 7 * u), f"{x:g} m", fill=SCENE["text"], font=label_font, anchor="mt")

    # the robot: links (outlined), joints, foot sphere, contact point, CoM
    segments = frames.segments[k]
    outline = max(1, round(1.5 * u))
    for (a, b), li in zip(segments, frames.segment_link, strict=True):
        link = frames.links[li]
        width = max(3.0, link.width * s)
        pa, pb = cam.px(*a), cam.px(*b)
        for colour, r in ((SCENE["outline"], 0.5 * width + outline), (link.colour, 0.5 * width)):
            draw.line([pa, pb], fill=colour, width=round(2 * r))
            for p in (pa, pb):
                draw.ellipse([p[0] - r, p[1] - r, p[0] + r, p[1] + r], fill=colour)
    r_joint = 2.5 * u
    for a, _ in segments:
        p = cam.px(*a)
        draw.ellipse([p[0] - r_joint, p[1] - r_joint, p[0] + r_joint, p[1] + r_joint], fill=SCENE["joint"],
                     outline=SCENE["outline"])  # fmt: skip
    fc = cam.px(*frames.foot[k])
    r_foot = max(3.0 * u, frames.foot_radius * s)
    draw.ellipse([fc[0] - r_foot, fc[1] - r_foot, fc[0] + r_foot, fc[1] + r_foot], fill=SCENE["foot"])
    cp = cam.px(*frames.contact[k])
    r_c = 3.0 * u
    box = [cp[0] - r_c, cp[1] - r_c, cp[0] + r_c, cp[1] + r_c]
    if frames.in_contact[k]:
        draw.ellipse(box, fill=SCENE["contact"])
    else:
        draw.ellipse(box, outline=SCENE["contact"], width=max(1, round(u)))
    cm = cam.px(*frames.com[k])
    r_m = 4.5 * u
    draw.ellipse([cm[0] - r_m, cm[1] - r_m, cm[0] + r_m, cm[1] + r_m], fill=SCENE["joint"], outline=SCENE["com"],
                 width=max(1, round(u)))  # fmt: skip
    draw.pieslice([cm[0] - r_m, cm[1] - r_m, cm[0] + r_m, cm[1] + r_m], 0, 90, fill=SCENE["com"])
    draw.pieslice([cm[0] - r_m, cm[1] - r_m, cm[0] + r_m, cm[1] + r_m], 180, 270, fill=SCENE["com"])

    # mu under the foot: a label below the band, pointing at the contact point
    mu = float(frames.mu[k])
    ground_px = cam.px(cam.cx, cam.cy - band)
    size_mu = round(12 * u)
    font = _font(size_mu, bold=True)
    text = f"μ = {_mu_text(mu)}"
    tw = draw.textlength(text, font=font)
    top = ground_px[1] + 24 * u
    draw.line([(cp[0], ground_px[1] + 2 * u), (cp[0], top)], fill=SCENE["text"], width=max(1, round(u)))
    gy = ground_px[1]
    draw.polygon([(cp[0], gy + 1 * u), (cp[0] - 4 * u, gy + 8 * u), (cp[0] + 4 * u, gy + 8 * u)], fill=SCENE["text"])
    pad = 4 * u
    label = [cp[0] - tw / 2 - pad, top, cp[0] + tw / 2 + pad, top + size_mu + 2 * pad]
    draw.rectangle(label, fill=SCENE["mu_colours"][mu_colour_index(mu)] if math.isfinite(mu) else SCENE["panel"],
                   outline=SCENE["text"], width=max(1, round(u)))  # fmt: skip
    draw.text((cp[0], top + pad), text, fill=SCENE["text"], font=font, anchor="mt")

    # overlay: time, mode, friction
    mode = frames.mode[k]
    mode_text = f"mode: {mode}" + ("" if frames.in_contact[k] else " (flight)")
    lines = [
        (f"t = {frames.t[k]:6.3f} s", SCENE["text"]),
        (mode_text, SCENE["mode_colours"].get(mode, SCENE["text"])),
        (f"μ under foot {_mu_text(mu)}   μ* {_mu_text(float(frames.mu_est[k]))}", SCENE["text"]),
    ]
    _text_box(draw, (8 * u, 8 * u), lines, round(13 * u))

    # legend: the links, then the friction scale
    size_leg = round(11 * u)
    font = _font(size_leg)
    names = [link.name for link in frames.links]
    width_leg = max(draw.textlength(n, font=font) for n in [*names, "μ 0.00 - 0.00"]) + 30 * u
    x0 = w - width_leg - 8 * u
    y = 8 * u
    rows = len(names) + 2
    bottom = y + rows * (size_leg + 4 * u) + 6 * u
    draw.rectangle([x0, y, w - 8 * u, bottom], fill=SCENE["panel"], outline=SCENE["text"])
    y += 5 * u
    for link in frames.links:
        draw.rectangle([x0 + 6 * u, y + 2 * u, x0 + 20 * u, y + size_leg - 1 * u], fill=link.colour,
                       outline=SCENE["outline"])  # fmt: skip
        draw.text((x0 + 25 * u, y), link.name, fill=SCENE["text"], font=font)
        y += size_leg + 4 * u
    lo, hi = SCENE["mu_scale"]
    draw.text((x0 + 6 * u, y), f"μ {lo:.2f} - {hi:.2f}", fill=SCENE["text"], font=font)
    y += size_leg + 3 * u
    ramp = SCENE["mu_colours"]
    step = (width_leg - 12 * u) / len(ramp)
    for i, colour in enumerate(ramp):
        draw.rectangle([x0 + 6 * u + i * step, y, x0 + 6 * u + (i + 1) * step, y + 6 * u], fill=colour)

    if frames.title:
        draw.text((8 * u, h - 8 * u), frames.title, fill=SCENE["text"], font=_font(round(10 * u)), anchor="lb")
    return img


def write_video(
    frames: ReplayFrames,
    path: Path,
    size: tuple[int, int] = MIN_SIZE,
    progress: Callable[[int, int], None] | None = None,
) -> Path:
    """Write ``frames`` as an animated GIF at ``frames.fps`` (loops forever); return ``path``.

    Parameters
    ----------
    frames : ReplayFrames
        The run's geometry (:func:`biped_slide.analysis.frames.replay_frames`).
    path : Path
        Output file.
    size : (int, int)
        Width and height in pixels, at least :data:`MIN_SIZE`.
    progress : callable, optional
        Called as ``progress(frame, n_frames)``.
    """
    w, h = size
    if w < MIN_SIZE[0] or h < MIN_SIZE[1]:
        raise ReplayError(f"GIF size must be at least {MIN_SIZE[0]}x{MIN_SIZE[1]} pixels, got {w}x{h}")
    if len(frames) == 0:
        raise ReplayError("no frames to write")
    pal = _palette_image(frames)
    images = []
    for k in range(len(frames)):
        images.append(draw_frame(frames, k, size).quantize(palette=pal, dither=Image.Dither.NONE))
        if progress is not None:
            progress(k + 1, len(frames))
    path.parent.mkdir(parents=True, exist_ok=True)
    images[0].save(path, save_all=True, append_images=images[1:], duration=round(1000 / frames.fps), loop=0)
    return path
