"""The replays of a run: the drawn geometry (analysis/frames.py), the GIF, the HTML page, the page in Chromium.

The geometry is checked against numbers found another way: the model's own
contact point and foot centre, a hand-written planar forward kinematics of
the Table 1 robot, and the lengths read from the URDF's XML.  A second URDF,
with an arm and other lengths, checks that nothing assumes three links.
"""

from __future__ import annotations

import json
import math
import os
import re
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from biped_slide.analysis.frames import (
    ROLE_COLOURS,
    SCENE,
    ReplayError,
    chain_links,
    frame_ticks,
    friction_samples,
    link_segments,
    mu_colour_index,
    replay_frames,
)
from biped_slide.analysis.replay_html import render_html, replay_data, write_html
from biped_slide.analysis.video import MIN_SIZE, draw_frame, hex_rgb, write_video
from biped_slide.cli import main
from biped_slide.conventions import UP
from biped_slide.model import BipedModel, default_urdf_path
from biped_slide.sim.terrain import Friction, Terrain
from tests.chromium import Browser, chromium_path

ARM_URDF = """<?xml version="1.0"?>
<robot name="arm_biped">
  <link name="world"/>
  <link name="base_x_link"><inertial><mass value="0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
  </inertial></link>
  <joint name="base_x" type="prismatic"><parent link="world"/><child link="base_x_link"/>
    <axis xyz="1 0 0"/><limit lower="-1000" upper="1000" effort="0" velocity="1000"/></joint>
  <link name="base_z_link"><inertial><mass value="0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
  </inertial></link>
  <joint name="base_z" type="prismatic"><parent link="base_x_link"/><child link="base_z_link"/>
    <axis xyz="0 0 1"/><limit lower="-1000" upper="1000" effort="0" velocity="1000"/></joint>
  <link name="torso"><inertial><origin xyz="0 0 0.25"/><mass value="12"/>
    <inertia ixx="0.4" ixy="0" ixz="0" iyy="0.4" iyz="0" izz="0.4"/></inertial></link>
  <joint name="theta" type="revolute"><parent link="base_z_link"/><child link="torso"/>
    <axis xyz="0 -1 0"/><limit lower="-100" upper="100" effort="0" velocity="1000"/></joint>
  <link name="arm"><inertial><origin xyz="0 0 -0.15"/><mass value="2"/>
    <inertia ixx="0.02" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"/></inertial>
    <visual><origin xyz="0 0 -0.15"/><geometry><cylinder radius="0.02" length="0.30"/></geometry></visual></link>
  <joint name="shoulder" type="revolute"><parent link="torso"/><child link="arm"/><origin xyz="0 0 0.45"/>
    <axis xyz="0 -1 0"/><limit lower="-100" upper="100" effort="100" velocity="1000"/></joint>
  <link name="thigh"><inertial><origin xyz="0 0 -0.2"/><mass value="6"/>
    <inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>
  <joint name="hip" type="revolute"><parent link="torso"/><child link="thigh"/>
    <axis xyz="0 -1 0"/><limit lower="-100" upper="100" effort="1000" velocity="1000"/></joint>
  <link name="calf"><inertial><origin xyz="0 0 -0.22"/><mass value="4"/>
    <inertia ixx="0.09" ixy="0" ixz="0" iyy="0.09" iyz="0" izz="0.09"/></inertial></link>
  <joint name="knee" type="revolute"><parent link="thigh"/><child link="calf"/><origin xyz="0 0 -0.40"/>
    <axis xyz="0 -1 0"/><limit lower="-100" upper="100" effort="1000" velocity="1000"/></joint>
  <link name="foot"><inertial><mass value="0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
    <collision><geometry><sphere radius="0.03"/></geometry></collision></link>
  <joint name="foot_joint" type="fixed"><parent link="calf"/><child link="foot"/><origin xyz="0 0 -0.45"/></joint>
</robot>
"""


def _urdf_lengths(path: Path) -> dict[str, float]:
    """Link lengths read from the URDF's XML: the offset of the joint a link carries, the torso's box height."""
    root = ET.parse(path).getroot()
    lengths = {}
    for joint in root.iter("joint"):
        origin = joint.find("origin")
        if origin is not None and any(float(v) for v in origin.get("xyz").split()):
            offset = [float(v) for v in origin.get("xyz").split()]
            lengths[joint.find("parent").get("link")] = float(np.linalg.norm(offset))
    torso = next(link for link in root.iter("link") if link.get("name") == "torso")
    lengths["torso"] = float(torso.find("./visual/geometry/box").get("size").split()[2])
    return lengths


def _turn(v: np.ndarray, a: float) -> np.ndarray:
    """v rotated counter-clockwise by a."""
    c, s = math.cos(a), math.sin(a)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])


def _trajectory(model: BipedModel, terrain: Terrain, seconds: float, dt: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """A made-up motion (no simulation): sliding forward at 1 m/s with the joints swinging, the foot on the ground."""
    t = np.arange(round(seconds / dt)) * dt
    q = np.zeros((len(t), model.nq))
    q[:, 0] = 1.0 * t
    q[:, 2] = 0.25 * np.sin(2 * np.pi * t)
    q[:, 3] = 0.6 + 0.2 * np.sin(3 * t)
    q[:, 4] = -1.4 + 0.1 * np.cos(5 * t)
    for k in range(len(t)):
        c = model.contact_point(q[k])
        q[k, 1] = terrain.height(c[0]) - c[1]
    return q, t


@pytest.fixture(scope="module")
def hill() -> Terrain:
    return Terrain.trapezoid(0.3, 2.0, 2.0, 2.0, 30.0, 10.0)


@pytest.fixture(scope="module")
def sine() -> Friction:
    return Friction(0.15, 0.1, 2.0)


@pytest.fixture(scope="module")
def frames(model: BipedModel, hill: Terrain, sine: Friction):
    q, t = _trajectory(model, hill, 0.8)
    mode = np.where(t < 0.5, "sliding", "standing")
    return replay_frames(model, hill, sine, q, t, mode, 25.0, title="made-up motion")


# ------------------------------------------------------------------ geometry
def test_segments_end_at_the_next_joint_and_the_foot(model: BipedModel) -> None:
    links = chain_links(model)
    assert [(link.name, link.role) for link in links] == [("torso", "torso"), ("thigh", "thigh"), ("calf", "calf")]
    length = _urdf_lengths(default_urdf_path())
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = np.concatenate([rng.uniform(-2, 2, 2), rng.uniform(-1.5, 1.5, 3)])
        torso, thigh, calf = link_segments(model, links, q)
        hip = q[:2]
        th, a1, a2 = q[2], q[2] + q[3], q[2] + q[3] + q[4]
        knee = hip + _turn(np.array([0.0, -length["thigh"]]), a1)
        foot = knee + _turn(np.array([0.0, -length["calf"]]), a2)
        np.testing.assert_allclose(torso, [hip, hip + _turn(np.array([0.0, length["torso"]]), th)], atol=1e-12)
        np.testing.assert_allclose(thigh, [hip, knee], atol=1e-12)
        np.testing.assert_allclose(calf, [knee, foot], atol=1e-12)
        np.testing.assert_allclose(calf[1], model.foot_centre(q), atol=1e-12)
        np.testing.assert_allclose(calf[1] - model.foot_radius * UP[[0, 2]], model.contact_point(q), atol=1e-12)
        lengths = np.linalg.norm(np.array([torso, thigh, calf])[:, 1] - np.array([torso, thigh, calf])[:, 0], axis=1)
        np.testing.assert_allclose(lengths, [length["torso"], length["thigh"], length["calf"]], atol=1e-12)


def test_widths_are_the_visual_boxes_across_the_links(model: BipedModel) -> None:
    root = ET.parse(default_urdf_path()).getroot()
    boxes = {link.get("name"): link.find("./visual/geometry/box") for link in root.iter("link")}
    for link in chain_links(model):
        assert link.width == pytest.approx(float(boxes[link.name].get("size").split()[0]))  # the x side, in the plane
        assert link.colour == ROLE_COLOURS[link.role]


def test_another_chain_with_an_arm(tmp_path: Path) -> None:
    path = tmp_path / "arm_biped.urdf"
    path.write_text(ARM_URDF)
    model = BipedModel(path)
    assert model.foot_radius == 0.03
    links = chain_links(model)
    by_name = {link.name: i for i, link in enumerate(links)}
    assert sorted(by_name) == ["arm", "calf", "thigh", "torso"]
    roles = {"torso": "torso", "arm": "other", "thigh": "thigh", "calf": "calf"}
    assert {link.name: link.role for link in links} == roles
    assert len({link.colour for link in links}) == 4
    # the torso reaches the shoulder (no visual beyond it); the arm, its cylinder's far end; the legs, knee and foot
    want = {"torso": 0.45, "arm": 0.30, "thigh": 0.40, "calf": 0.45}
    assert {link.name: link.lengths.tolist() for link in links} == {k: [v] for k, v in want.items()}
    assert links[by_name["arm"]].width == pytest.approx(0.04)  # the cylinder's diameter
    assert links[by_name["torso"]].width == pytest.approx(0.03)  # no visual: the default
    torso, arm, thigh, calf = (by_name[k] for k in ("torso", "arm", "thigh", "calf"))
    rng = np.random.default_rng(4)
    for _ in range(10):
        q = rng.uniform(-1.5, 1.5, model.nq)
        seg = link_segments(model, links, q)
        assert seg.shape == (4, 2, 2)
        np.testing.assert_allclose(seg[calf, 1], model.foot_centre(q), atol=1e-12)
        np.testing.assert_allclose(seg[calf, 0], seg[thigh, 1], atol=1e-12)
        np.testing.assert_allclose(seg[arm, 0], seg[torso, 1], atol=1e-12)  # the arm hangs from the torso's end
        np.testing.assert_allclose(seg[[torso, thigh], 0], [q[:2], q[:2]], atol=1e-12)  # both start at the hip
        lengths = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1)
        np.testing.assert_allclose(lengths, [want[link.name] for link in links], atol=1e-12)


def test_frame_ticks_pick_the_nearest_rows() -> None:
    t = np.arange(300) * 1e-3
    np.testing.assert_array_equal(frame_ticks(t, 25.0), np.arange(0, 300, 40))
    ticks = frame_ticks(t + 1e-3, 60.0)
    assert len(ticks) == 18  # 0.299 s at 60 frames per second: k = 0 .. 17
    np.testing.assert_array_less(np.abs(t[ticks] - np.arange(18) / 60.0), 0.5e-3 + 1e-12)
    for bad in (0.0, -1.0, math.nan):
        with pytest.raises(ReplayError, match="frames per second"):
            frame_ticks(t, bad)
    with pytest.raises(ReplayError, match="increasing"):
        frame_ticks(t[::-1], 25.0)


def test_frames_carry_the_run(frames, model: BipedModel, hill: Terrain, sine: Friction) -> None:
    assert len(frames) == 20  # 0.8 s at 25 frames per second
    np.testing.assert_allclose(frames.t, np.arange(20) / 25.0, atol=1e-12)
    assert frames.mode[:13] == ("sliding",) * 13 and frames.mode[13:] == ("standing",) * 7
    mu_x = sine.on(hill)
    np.testing.assert_allclose(frames.mu, [mu_x(x) for x in frames.contact[:, 0]], atol=1e-12)
    assert np.all(frames.in_contact)  # the made-up foot stays on the ground
    assert np.all(np.isnan(frames.mu_est))
    # the ground stretch lies on the profile and keeps its kinks; it covers the run with the margin
    np.testing.assert_allclose(frames.ground[:, 1], [hill.height(x) for x in frames.ground[:, 0]], atol=1e-12)
    inside = [x for x in hill.kinks_x if frames.ground[0, 0] < x < frames.ground[-1, 0]]
    assert len(inside) == 2 and set(inside) <= set(frames.ground[:, 0])
    assert frames.ground[0, 0] < frames.segments[..., 0].min() - 2.9
    assert frames.ground[-1, 0] > frames.segments[..., 0].max() + 2.9
    for x, mu in frames.friction:
        assert mu == pytest.approx(sine(hill.arc_length(x)))
    assert len(friction_samples(Friction(0.3), hill, 0.0, 5.0)) == 2


def test_inputs_of_other_lengths_are_refused(model: BipedModel, hill: Terrain, sine: Friction) -> None:
    q, t = _trajectory(model, hill, 0.1)
    with pytest.raises(ReplayError, match=r"q must have shape \(100, 5\)"):
        replay_frames(model, hill, sine, q[:50], t, ["sliding"] * 100, 25.0)
    with pytest.raises(ReplayError, match="mode has 99 rows"):
        replay_frames(model, hill, sine, q, t, ["sliding"] * 99, 25.0)


# ------------------------------------------------------------------ GIF
def _pixel(frames, k: int, xy: np.ndarray, size: tuple[int, int]) -> tuple[int, int]:
    """Where a world point lands in frame k, computed from SCENE's framing (the camera follows the contact point)."""
    w, h = size
    scale = h / SCENE["view_height_m"]
    cx = frames.contact[k, 0]
    cy = np.interp(cx, frames.ground[:, 0], frames.ground[:, 1])
    return round(w / 2 + (xy[0] - cx) * scale), round(SCENE["ground_at"] * h - (xy[1] - cy) * scale)


def test_gif_size_frames_and_colours(frames, tmp_path: Path) -> None:
    path = write_video(frames, tmp_path / "video.gif")
    with Image.open(path) as gif:
        assert gif.size == MIN_SIZE
        assert gif.n_frames == len(frames)
        assert gif.info["duration"] == 40
        images = []
        for k in range(gif.n_frames):
            gif.seek(k)
            images.append(np.asarray(gif.convert("RGB")))
    for k in (0, len(frames) - 1):
        img = images[k]
        colours = {tuple(c) for c in img.reshape(-1, 3)}
        for i, li in enumerate(frames.segment_link):
            link = frames.links[li]
            assert hex_rgb(link.colour) in colours, link.name
            x, y = _pixel(frames, k, frames.segments[k, i].mean(axis=0), MIN_SIZE)
            assert tuple(img[y, x]) == hex_rgb(link.colour), (link.name, k)  # the link is where the model puts it
        assert hex_rgb(SCENE["ground_line"]) in colours
        x, y = _pixel(frames, k, frames.contact[k], MIN_SIZE)
        assert tuple(img[y, x]) == hex_rgb(SCENE["contact"])
        # the friction band under the contact point has the colour of mu there
        x, y = _pixel(frames, k, frames.contact[k] - [0.0, 0.5 * SCENE["band_m"]], MIN_SIZE)
        assert tuple(img[y, x]) == hex_rgb(SCENE["mu_colours"][mu_colour_index(frames.mu[k])])
    # the overlay changes with the time; the friction band scrolls under the followed foot
    assert np.any(images[0][:60, :200] != images[1][:60, :200])
    top = round(SCENE["ground_at"] * MIN_SIZE[1]) + 3
    rows = slice(top, top + 6)
    assert np.any(images[0][rows, :250] != images[-1][rows, :250])


def test_gif_is_deterministic_and_sized(frames, tmp_path: Path) -> None:
    a = write_video(frames, tmp_path / "a.gif")
    b = write_video(frames, tmp_path / "b.gif")
    assert a.read_bytes() == b.read_bytes()
    big = write_video(frames, tmp_path / "big.gif", size=(1280, 720))
    with Image.open(big) as gif:
        assert gif.size == (1280, 720)
    with pytest.raises(ReplayError, match="at least 640x360"):
        write_video(frames, tmp_path / "small.gif", size=(480, 270))


def test_flight_shows_a_ring_at_the_contact_point(model: BipedModel, hill: Terrain, sine: Friction) -> None:
    q, t = _trajectory(model, hill, 0.2)
    q[:, 1] += 0.1  # 10 cm above the ground
    frames = replay_frames(model, hill, sine, q, t, ["sliding"] * len(t), 25.0)
    assert not np.any(frames.in_contact)
    img = np.asarray(draw_frame(frames, 0))
    x, y = _pixel(frames, 0, frames.contact[0], MIN_SIZE)
    assert tuple(img[y, x]) != hex_rgb(SCENE["contact"])  # the ring's centre is empty
    assert hex_rgb(SCENE["contact"]) in {tuple(c) for c in img[y - 5 : y + 6, x - 5 : x + 6].reshape(-1, 3)}


# ------------------------------------------------------------------ HTML
def _embedded(page: str) -> dict:
    m = re.search(r'<script type="application/json" id="replay-data">(.*?)</script>', page, re.S)
    assert m is not None
    return json.loads(m.group(1))


def test_html_holds_the_data_and_a_slider(frames) -> None:
    page = render_html(frames)
    assert '<input id="slider" type="range"' in page and 'id="play"' in page and "<canvas" in page
    data = _embedded(page)
    assert data == json.loads(json.dumps(replay_data(frames)))
    n, nseg = len(frames), len(frames.segment_link)
    np.testing.assert_allclose(np.reshape(data["segments"], (n, nseg, 2, 2)), frames.segments, atol=5e-4 + 1e-12)
    np.testing.assert_allclose(data["t"], frames.t, atol=5e-4)
    assert [data["modes"][i] for i in data["mode"]] == list(frames.mode)
    assert [link["colour"] for link in data["links"]] == [link.colour for link in frames.links]
    assert data["mu_est"] == [None] * n  # NaN as JSON null
    # self-contained: nothing to fetch
    assert not re.search(r"https?://", page)
    assert not re.search(r"<(link|img|iframe)\b|\bsrc\s*=|@import|url\(", page)


def test_html_title_cannot_break_the_page(model: BipedModel, hill: Terrain, sine: Friction, tmp_path: Path) -> None:
    q, t = _trajectory(model, hill, 0.1)
    title = "</script><b>x</b> __DATA__"
    frames = replay_frames(model, hill, sine, q, t, ["sliding"] * len(t), 60.0, title=title)
    page = write_html(frames, tmp_path / "r.html")
    text = page.read_text()
    assert "</script><b>" not in text
    assert _embedded(text)["title"] == title
    assert text.count("</script>") == 2


def test_html_size_of_ten_seconds(model: BipedModel, hill: Terrain, sine: Friction, tmp_path: Path) -> None:
    q, t = _trajectory(model, hill, 10.0)
    frames = replay_frames(model, hill, sine, q, t, ["sliding"] * len(t), 60.0)
    assert len(frames) == 600
    size = write_html(frames, tmp_path / "replay.html").stat().st_size
    assert size < 150_000, size


# ------------------------------------------------------------------ the CLI, and the page in a browser
@pytest.fixture(scope="module")
def run_folder(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("replay") / "run"
    argv = ["simulate", "sine-friction", "--engine", "reference", "--out", str(out), "--duration", "0.5"]
    assert main([*argv, "--html", "--video"]) == 0
    return out


@pytest.mark.slow
def test_simulate_writes_the_page_and_the_gif(run_folder: Path) -> None:
    with Image.open(run_folder / "video.gif") as gif:
        assert gif.size == MIN_SIZE and gif.n_frames == 13  # 0.5 s at 25 frames per second
    data = _embedded((run_folder / "replay.html").read_text())
    assert len(data["t"]) == 30  # 0.5 s at 60 frames per second
    assert data["title"] == "sine-friction (reference)"
    assert data["modes"] == ["sliding"]
    log = np.load(run_folder / "log.npz")
    k = np.searchsorted(log["t_s"], data["t"][-1])
    assert data["contact"][-2] == pytest.approx(log["foot_x_m"][k], abs=5e-4)
    assert data["mu"][-1] == pytest.approx(log["mu_true"][k], abs=5e-4)


def _browser() -> str:
    path = chromium_path()
    if path is None:
        if os.environ.get("BIPED_SLIDE_REQUIRE_BROWSER") == "1":
            pytest.fail("BIPED_SLIDE_REQUIRE_BROWSER=1 but no chromium (apt-get install -y chromium)")
        pytest.skip("no chromium here (apt-get install -y chromium; with BIPED_SLIDE_REQUIRE_BROWSER=1 this fails)")
    return path


def test_a_missing_browser_skips_unless_required(monkeypatch) -> None:
    monkeypatch.setattr("tests.test_replay.chromium_path", lambda: None)
    monkeypatch.delenv("BIPED_SLIDE_REQUIRE_BROWSER", raising=False)
    with pytest.raises(pytest.skip.Exception, match="no chromium"):
        _browser()
    monkeypatch.setenv("BIPED_SLIDE_REQUIRE_BROWSER", "1")
    with pytest.raises(pytest.fail.Exception, match="BIPED_SLIDE_REQUIRE_BROWSER=1"):
        _browser()


@pytest.mark.slow
def test_page_in_headless_chromium(run_folder: Path, tmp_path: Path) -> None:
    """The page loads with no console error and requests nothing else; the robot is drawn where the model puts it."""
    executable = _browser()
    page = run_folder / "replay.html"
    data = _embedded(page.read_text())
    start = time.perf_counter()
    with Browser(executable, width=1300, height=900) as browser:
        browser.open(page.as_uri())
        assert browser.evaluate("document.body.getAttribute('data-ready')") == "1"
        rect = browser.evaluate(  # the canvas's drawing area, inside its border
            "(() => { const c = document.getElementById('view'), r = c.getBoundingClientRect(); "
            "return [r.left + c.clientLeft, r.top + c.clientTop, c.clientWidth, c.clientHeight]; })()"
        )
        first = np.asarray(Image.open(browser.screenshot(tmp_path / "first.png")).convert("RGB"))
        assert browser.evaluate("document.getElementById('readout').textContent") == "t = 0.000 s, sliding"
        # the slider moves the replay to its last frame
        last = len(data["t"]) - 1
        browser.evaluate(
            f"(() => {{ const s = document.getElementById('slider'); s.value = '{last}'; "
            "s.dispatchEvent(new Event('input')); })()"
        )
        assert browser.evaluate("window.replay.frame()") == last
        readout = browser.evaluate("document.getElementById('readout').textContent")
        assert readout == f"t = {data['t'][last]:.3f} s, sliding"
        end = np.asarray(Image.open(browser.screenshot(tmp_path / "last.png")).convert("RGB"))
        # play from the end starts again from the first frame and moves on
        browser.evaluate("window.replay.play()")
        moved = browser.evaluate(
            "new Promise(done => { const t0 = performance.now(); (function wait() { "
            "if (window.replay.frame() > 0 || performance.now() - t0 > 5000) { done(window.replay.frame()); } "
            "else { setTimeout(wait, 20); } })(); })"
        )
        assert 0 < moved < last
        errors, requests = browser.errors(), browser.requests()
    elapsed = time.perf_counter() - start
    assert errors == [], errors
    assert requests == [page.as_uri()], requests  # self-contained: the page itself and nothing else
    left, top, width, height = rect
    assert height == round(width * 9 / 16)
    nseg = len(data["segment_link"])
    for img, k in ((first, 0), (end, last)):
        cx = data["contact"][2 * k]
        cy = float(np.interp(cx, data["ground"][0::2], data["ground"][1::2]))
        scale = height / SCENE["view_height_m"]
        for i, li in enumerate(data["segment_link"]):
            a = np.array(data["segments"][4 * (k * nseg + i) : 4 * (k * nseg + i) + 2])
            b = np.array(data["segments"][4 * (k * nseg + i) + 2 : 4 * (k * nseg + i) + 4])
            mid = 0.5 * (a + b)
            x = round(left + width / 2 + (mid[0] - cx) * scale)
            y = round(top + SCENE["ground_at"] * height - (mid[1] - cy) * scale)
            want = np.array(hex_rgb(data["links"][li]["colour"]))
            assert np.abs(img[y, x].astype(int) - want).max() <= 3, (data["links"][li]["name"], k, img[y, x])
    assert np.any(first != end)
    print(f"browser test: {elapsed:.2f} s")
