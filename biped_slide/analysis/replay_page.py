"""The replay page's HTML, style and script; :func:`biped_slide.analysis.replay_html.render_html` fills it in.

``__TITLE__`` is replaced by the escaped title and ``__DATA__`` by the JSON of
:func:`~biped_slide.analysis.replay_html.replay_data`.  The script draws a
frame as :func:`biped_slide.analysis.video.draw_frame` draws the GIF's (same
scene numbers, ``SCENE``, from the data), and exposes ``window.replay``
(``frame()``, ``setFrame(k)``, ``play()``, ``pause()``, ``toPixel(k, x, y)``)
for scripting; ``<body data-ready="1">`` marks the first frame drawn.
"""

PAGE = r"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<meta name="generator" content="biped_slide">
<title>__TITLE__</title>
<style>
  body { margin: 0; padding: 12px; font-family: "DejaVu Sans", Verdana, sans-serif;
         background: #e9ecf0; color: #1d232b; }
  h1 { font-size: 16px; font-weight: normal; margin: 0 0 8px 0; }
  #wrap { max-width: 1280px; }
  #view { display: block; width: 100%; height: 720px; background: #f3f5f8; border: 1px solid #9aa3ad; }
  #controls { display: flex; align-items: center; gap: 10px; margin-top: 8px; font-size: 14px; }
  #slider { flex: 1; }
  #readout { font-family: "DejaVu Sans Mono", monospace; min-width: 18ch; text-align: right; }
  button { min-width: 5.5em; font-size: 14px; }
  #help { font-size: 12px; color: #5a636d; margin-top: 6px; }
</style>
</head>
<body>
<div id="wrap">
  <h1 id="title">__TITLE__</h1>
  <canvas id="view" width="1280" height="720" aria-label="the robot and the ground, animated"></canvas>
  <div id="controls">
    <button id="play" type="button">Play</button>
    <input id="slider" type="range" min="0" max="0" step="1" value="0" aria-label="time">
    <span id="readout">t = 0.000 s</span>
    <label>speed
      <select id="speed">
        <option value="0.1">0.1x</option>
        <option value="0.25">0.25x</option>
        <option value="0.5">0.5x</option>
        <option value="1" selected>1x</option>
        <option value="2">2x</option>
      </select>
    </label>
    <label><input id="loop" type="checkbox"> loop</label>
  </div>
  <div id="help">Space: play or pause; left and right arrows: one frame back or forward.
    The camera follows the contact point.</div>
</div>
<script type="application/json" id="replay-data">__DATA__</script>
<script>
(function () {
  "use strict";
  var D = JSON.parse(document.getElementById("replay-data").textContent);
  var S = D.scene;
  var canvas = document.getElementById("view");
  var ctx = canvas.getContext("2d");
  var slider = document.getElementById("slider");
  var playButton = document.getElementById("play");
  var readout = document.getElementById("readout");
  var speed = document.getElementById("speed");
  var loop = document.getElementById("loop");
  var n = D.t.length;
  var nseg = D.segment_link.length;
  var frame = 0;
  var playing = false;
  var simTime = D.t[0];
  var lastStamp = null;
  var W = 1280;
  var H = 720;

  slider.max = String(n - 1);

  function interp(x, xs, ys) {  // piecewise linear, held constant beyond the ends (numpy.interp)
    var m = xs.length;
    if (x <= xs[0]) { return ys[0]; }
    if (x >= xs[m - 1]) { return ys[m - 1]; }
    var lo = 0;
    var hi = m - 1;
    while (hi - lo > 1) {
      var mid = (lo + hi) >> 1;
      if (xs[mid] <= x) { lo = mid; } else { hi = mid; }
    }
    return ys[lo] + (ys[hi] - ys[lo]) * (x - xs[lo]) / (xs[hi] - xs[lo]);
  }

  var gx = [], gy = [], fx = [], fmu = [];
  for (var i = 0; i < D.ground.length; i += 2) { gx.push(D.ground[i]); gy.push(D.ground[i + 1]); }
  for (i = 0; i < D.friction.length; i += 2) { fx.push(D.friction[i]); fmu.push(D.friction[i + 1]); }
  function height(x) { return interp(x, gx, gy); }
  function muAt(x) { return interp(x, fx, fmu); }

  function muColour(mu) {
    var lo = S.mu_scale[0];
    var hi = S.mu_scale[1];
    var m = S.mu_colours.length;
    var k = Math.floor((mu - lo) / (hi - lo) * m);
    return S.mu_colours[Math.min(m - 1, Math.max(0, k))];
  }

  function muText(mu) { return (mu === null || !isFinite(mu)) ? "n/a" : mu.toFixed(3); }

  function camera(k) {
    var scale = H / S.view_height_m;
    var cx = D.contact[2 * k];
    var cy = height(cx);
    return {
      scale: scale, cx: cx, cy: cy,
      xLo: cx - 0.5 * W / scale, xHi: cx + 0.5 * W / scale,
      px: function (x, y) { return [0.5 * W + (x - cx) * scale, S.ground_at * H - (y - cy) * scale]; }
    };
  }

  function font(size, bold) { return (bold ? "bold " : "") + size + "px 'DejaVu Sans', Verdana, sans-serif"; }

  function circle(p, r, fill, stroke, width) {
    ctx.beginPath();
    ctx.arc(p[0], p[1], r, 0, 2 * Math.PI);
    if (fill) { ctx.fillStyle = fill; ctx.fill(); }
    if (stroke) { ctx.strokeStyle = stroke; ctx.lineWidth = width || 1; ctx.stroke(); }
  }

  function panel(x, y, lines, size) {
    ctx.font = font(size);
    var pad = size / 2;
    var gap = size / 4;
    var width = 0;
    lines.forEach(function (l) { width = Math.max(width, ctx.measureText(l[0]).width); });
    var height = lines.length * (size + gap) - gap;
    ctx.fillStyle = S.panel;
    ctx.fillRect(x, y, width + 2 * pad, height + 2 * pad);
    ctx.strokeStyle = S.text;
    ctx.lineWidth = 1;
    ctx.strokeRect(x + 0.5, y + 0.5, width + 2 * pad, height + 2 * pad);
    ctx.textBaseline = "top";
    ctx.textAlign = "left";
    lines.forEach(function (l, i) { ctx.fillStyle = l[1]; ctx.fillText(l[0], x + pad, y + pad + i * (size + gap)); });
  }

  function profile(xs, cam) {  // the ground line through xs as the current path
    xs.forEach(function (x, j) {
      var p = cam.px(x, height(x));
      if (j === 0) { ctx.moveTo(p[0], p[1]); } else { ctx.lineTo(p[0], p[1]); }
    });
  }

  function draw() {
    var k = frame;
    var u = H / 360;
    var cam = camera(k);
    var s = cam.scale;
    ctx.fillStyle = S.background;
    ctx.fillRect(0, 0, W, H);

    // ground: earth, friction band, profile line, distance marks
    var xs = [cam.xLo];
    for (var i = 0; i < gx.length; i++) { if (gx[i] > cam.xLo && gx[i] < cam.xHi) { xs.push(gx[i]); } }
    xs.push(cam.xHi);
    var band = S.band_m;
    ctx.beginPath();
    profile(xs, cam);
    ctx.lineTo(W, H);
    ctx.lineTo(0, H);
    ctx.closePath();
    ctx.fillStyle = S.earth;
    ctx.fill();
    var bx = xs.slice();
    for (i = 0; i < fx.length; i++) { if (fx[i] > cam.xLo && fx[i] < cam.xHi) { bx.push(fx[i]); } }
    bx.sort(function (a, b) { return a - b; });
    for (i = 0; i + 1 < bx.length; i++) {
      var xa = bx[i], xb = bx[i + 1];
      if (xb <= xa) { continue; }
      var ya = height(xa), yb = height(xb);
      var q = [cam.px(xa, ya), cam.px(xb, yb), cam.px(xb, yb - band), cam.px(xa, ya - band)];
      ctx.beginPath();
      ctx.moveTo(q[0][0], q[0][1]);
      for (var j = 1; j < 4; j++) { ctx.lineTo(q[j][0], q[j][1]); }
      ctx.closePath();
      ctx.fillStyle = muColour(muAt(0.5 * (xa + xb)));
      ctx.fill();
      ctx.strokeStyle = ctx.fillStyle;  // closes the hairline gaps between pieces
      ctx.lineWidth = 1;
      ctx.stroke();
    }
    ctx.beginPath();
    profile(xs, cam);
    ctx.strokeStyle = S.ground_line;
    ctx.lineWidth = Math.max(2, 2 * u);
    ctx.stroke();
    ctx.font = font(Math.round(10 * u));
    ctx.textAlign = "center";
    ctx.textBaseline = "top";
    for (i = Math.ceil(cam.xLo / S.tick_m); i <= Math.floor(cam.xHi / S.tick_m); i++) {
      var x = i * S.tick_m;
      var p = cam.px(x, height(x) - band);
      ctx.beginPath();
      ctx.moveTo(p[0], p[1]);
      ctx.lineTo(p[0], p[1] + 6 * u);
      ctx.strokeStyle = S.ground_line;
      ctx.lineWidth = Math.max(1, u);
      ctx.stroke();
      if (i % 2 === 0) { ctx.fillStyle = S.text; ctx.fillText(+x.toFixed(6) + " m", p[0], p[1] + 7 * u); }
    }

    // the robot
    var base = 4 * nseg * k;
    var outline = Math.max(1, 1.5 * u);
    ctx.lineCap = "round";
    for (i = 0; i < nseg; i++) {
      var link = D.links[D.segment_link[i]];
      var a = cam.px(D.segments[base + 4 * i], D.segments[base + 4 * i + 1]);
      var b = cam.px(D.segments[base + 4 * i + 2], D.segments[base + 4 * i + 3]);
      var width = Math.max(3, link.width * s);
      [[S.outline, width + 2 * outline], [link.colour, width]].forEach(function (st) {
        ctx.beginPath();
        ctx.moveTo(a[0], a[1]);
        ctx.lineTo(b[0], b[1]);
        ctx.strokeStyle = st[0];
        ctx.lineWidth = st[1];
        ctx.stroke();
      });
    }
    for (i = 0; i < nseg; i++) {
      circle(cam.px(D.segments[base + 4 * i], D.segments[base + 4 * i + 1]), 2.5 * u, S.joint, S.outline, 1);
    }
    circle(cam.px(D.foot[2 * k], D.foot[2 * k + 1]), Math.max(3 * u, D.foot_radius * s), S.foot);
    var cp = cam.px(D.contact[2 * k], D.contact[2 * k + 1]);
    if (D.in_contact[k]) { circle(cp, 3 * u, S.contact); } else { circle(cp, 3 * u, null, S.contact, Math.max(1, u)); }
    var cm = cam.px(D.com[2 * k], D.com[2 * k + 1]);
    circle(cm, 4.5 * u, S.joint, S.com, Math.max(1, u));
    [[0, 0.5 * Math.PI], [Math.PI, 1.5 * Math.PI]].forEach(function (arc) {
      ctx.beginPath();
      ctx.moveTo(cm[0], cm[1]);
      ctx.arc(cm[0], cm[1], 4.5 * u, arc[0], arc[1]);
      ctx.closePath();
      ctx.fillStyle = S.com;
      ctx.fill();
    });

    // mu under the foot
    var mu = D.mu[k];
    var gyPx = cam.px(cam.cx, cam.cy - band)[1];
    var top = gyPx + 24 * u;
    ctx.beginPath();
    ctx.moveTo(cp[0], gyPx + 2 * u);
    ctx.lineTo(cp[0], top);
    ctx.strokeStyle = S.text;
    ctx.lineWidth = Math.max(1, u);
    ctx.stroke();
    ctx.beginPath();
    ctx.moveTo(cp[0], gyPx + u);
    ctx.lineTo(cp[0] - 4 * u, gyPx + 8 * u);
    ctx.lineTo(cp[0] + 4 * u, gyPx + 8 * u);
    ctx.closePath();
    ctx.fillStyle = S.text;
    ctx.fill();
    var sizeMu = Math.round(12 * u);
    ctx.font = font(sizeMu, true);
    var text = "\u03bc = " + muText(mu);
    var tw = ctx.measureText(text).width;
    var pad = 4 * u;
    ctx.fillStyle = (mu === null) ? S.panel : muColour(mu);
    ctx.fillRect(cp[0] - tw / 2 - pad, top, tw + 2 * pad, sizeMu + 2 * pad);
    ctx.strokeStyle = S.text;
    ctx.strokeRect(cp[0] - tw / 2 - pad, top, tw + 2 * pad, sizeMu + 2 * pad);
    ctx.fillStyle = S.text;
    ctx.textAlign = "center";
    ctx.textBaseline = "top";
    ctx.fillText(text, cp[0], top + pad);

    // overlay: time, mode, friction
    var mode = D.modes[D.mode[k]];
    panel(8 * u, 8 * u, [
      ["t = " + D.t[k].toFixed(3) + " s", S.text],
      ["mode: " + mode + (D.in_contact[k] ? "" : " (flight)"), S.mode_colours[mode] || S.text],
      ["\u03bc under foot " + muText(mu) + "   \u03bc* " + muText(D.mu_est[k]), S.text]
    ], Math.round(13 * u));

    // legend
    var sizeLeg = Math.round(11 * u);
    ctx.font = font(sizeLeg);
    var legendWidth = 0;
    D.links.forEach(function (l) { legendWidth = Math.max(legendWidth, ctx.measureText(l.name).width); });
    legendWidth = Math.max(legendWidth, ctx.measureText("\u03bc 0.00 - 0.00").width) + 30 * u;
    var x0 = W - legendWidth - 8 * u;
    var y = 8 * u;
    var rows = D.links.length + 2;
    ctx.fillStyle = S.panel;
    ctx.fillRect(x0, y, legendWidth, rows * (sizeLeg + 4 * u) + 6 * u);
    ctx.strokeStyle = S.text;
    ctx.lineWidth = 1;
    ctx.strokeRect(x0, y, legendWidth, rows * (sizeLeg + 4 * u) + 6 * u);
    y += 5 * u;
    ctx.textAlign = "left";
    ctx.textBaseline = "top";
    D.links.forEach(function (l) {
      ctx.fillStyle = l.colour;
      ctx.fillRect(x0 + 6 * u, y + 2 * u, 14 * u, sizeLeg - 3 * u);
      ctx.strokeStyle = S.outline;
      ctx.strokeRect(x0 + 6 * u, y + 2 * u, 14 * u, sizeLeg - 3 * u);
      ctx.fillStyle = S.text;
      ctx.fillText(l.name, x0 + 25 * u, y);
      y += sizeLeg + 4 * u;
    });
    ctx.fillText("\u03bc " + S.mu_scale[0].toFixed(2) + " - " + S.mu_scale[1].toFixed(2), x0 + 6 * u, y);
    y += sizeLeg + 3 * u;
    var step = (legendWidth - 12 * u) / S.mu_colours.length;
    S.mu_colours.forEach(function (c, i) {
      ctx.fillStyle = c;
      ctx.fillRect(x0 + 6 * u + i * step, y, step + 0.5, 6 * u);
    });

    readout.textContent = "t = " + D.t[k].toFixed(3) + " s, " + mode;
  }

  function resize() {
    var dpr = window.devicePixelRatio || 1;
    W = Math.max(320, Math.round(canvas.clientWidth || 1280));
    H = Math.round(W * 9 / 16);
    canvas.style.height = H + "px";  // one canvas pixel per CSS pixel (times the device's ratio)
    canvas.width = Math.round(W * dpr);
    canvas.height = Math.round(H * dpr);
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    draw();
  }

  function setFrame(k) {
    frame = Math.max(0, Math.min(n - 1, Math.round(k)));
    simTime = D.t[frame];
    slider.value = String(frame);
    draw();
  }

  function frameAt(time) {  // the last frame at or before time
    var lo = 0, hi = n - 1;
    if (time >= D.t[hi]) { return hi; }
    while (hi - lo > 1) {
      var mid = (lo + hi) >> 1;
      if (D.t[mid] <= time) { lo = mid; } else { hi = mid; }
    }
    return lo;
  }

  function step(stamp) {
    if (!playing) { return; }
    if (lastStamp !== null) {
      simTime += (stamp - lastStamp) / 1000 * parseFloat(speed.value);
      if (simTime > D.t[n - 1]) {
        if (loop.checked) { simTime = D.t[0]; } else { simTime = D.t[n - 1]; pause(); }
      }
      frame = frameAt(simTime);
      slider.value = String(frame);
      draw();
    }
    lastStamp = stamp;
    if (playing) { window.requestAnimationFrame(step); }
  }

  function play() {
    if (playing) { return; }
    if (frame >= n - 1) { setFrame(0); }
    playing = true;
    lastStamp = null;
    playButton.textContent = "Pause";
    window.requestAnimationFrame(step);
  }

  function pause() {
    playing = false;
    playButton.textContent = "Play";
  }

  playButton.addEventListener("click", function () { if (playing) { pause(); } else { play(); } });
  slider.addEventListener("input", function () { pause(); setFrame(parseInt(slider.value, 10)); });
  document.addEventListener("keydown", function (e) {
    if (e.target === speed) { return; }
    if (e.key === " ") { e.preventDefault(); if (playing) { pause(); } else { play(); } }
    else if (e.key === "ArrowRight") { pause(); setFrame(frame + 1); }
    else if (e.key === "ArrowLeft") { pause(); setFrame(frame - 1); }
  });
  window.addEventListener("resize", resize);

  window.replay = {
    nFrames: n,
    frame: function () { return frame; },
    setFrame: setFrame,
    play: play,
    pause: pause,
    toPixel: function (k, x, y) { return camera(k).px(x, y); },
    size: function () { return [W, H]; }
  };
  resize();
  document.body.setAttribute("data-ready", "1");
})();
</script>
</body>
</html>
"""
