"""The interactive 3D replay of flights: a Drake Meshcat recording saved as one HTML file.

Each configuration's aircraft (a box in its :mod:`report.figures.palette` colour, in its flown
wind-axes attitude) flies its logged path in mission time; the spheres (the hidden one
red), the flown paths and the planned segments are drawn with it. Everything is placed
under a frame that turns NED (z down) into Meshcat's z-up world. ``Meshcat.StaticHtml``
inlines the viewer's JavaScript and the recording, so the file opens offline in any
browser (the tests load it in headless Chromium).

An HTML overlay is injected into that page, top left: the mission time ``t = ... s``
of the frame shown (out of the whole mission's duration), a legend (each
configuration's colour, the known and hidden spheres, start/goal, the solid flown paths
and the faint planned segments) and a "follow aircraft" checkbox (on by default) that
keeps the orbit camera's target on the first configuration's aircraft. These live in
the browser, not in the recording: Meshcat records only scene transforms and
properties, and a camera pose or target set from Python does not reach the static
page, so a small script reads the viewer's animation time and moves its
``OrbitControls`` target on every frame.
"""
from __future__ import annotations

import html
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.colors import to_hex, to_rgb
from pydrake.common.eigen_geometry import Quaternion
from pydrake.geometry import Box, Meshcat, Rgba, Sphere
from pydrake.math import RigidTransform, RotationMatrix

from idto_study.formulations.problem import Problem
from idto_study.report.atomic import write_file
from idto_study.report.figures import palette

FPS = 25
#: Size [Meshcat units] the start-to-goal distance is drawn at.
SCENE_SIZE = 4.0
_HIDDEN = to_rgb(palette.HIDDEN_SPHERE)
#: Colours of the known spheres and of the start/goal markers (scene and legend alike).
_KNOWN = (0.5, 0.5, 0.5)
_ENDS = (0.1, 0.6, 0.1)
#: Opacity of the planned segments (scene and legend alike).
_PLANNED_ALPHA = 0.35

#: Runs after the viewer's own script: ``viewer`` is its global MeshCat.Viewer.
_SCRIPT = """
(() => {
  const FOLLOW = %(follow)s, DURATION = %(duration)s;
  const readout = document.getElementById("replay-time");
  const follow = document.getElementById("replay-follow");
  const THREE = MeshCat.THREE;
  const p = new THREE.Vector3(), d = new THREE.Vector3();
  function tick() {
    requestAnimationFrame(tick);
    const a = viewer.animator;
    // The animator's time (what its "time" scrubber shows) is the clips' time in seconds
    // (the keyframes are frame numbers, scaled by 1/fps on load), and Drake records
    // frames from mission time 0, so it is the mission time; the actions' own time is
    // the fallback.
    const t = typeof a.time === "number" ? a.time : Math.max(0, ...a.actions.map(x => x.time));
    readout.textContent = `t = ${t.toFixed(2)} s / ${DURATION.toFixed(2)} s`;
    if (FOLLOW === null || !follow.checked) return;
    // find() gets or creates a node, as the viewer's own commands do, so calling it
    // before the recording has loaded is harmless.
    const body = viewer.scene_tree.find(["world", "flights", FOLLOW, "aircraft"]).object;
    const cam = viewer.camera, controls = viewer.controls;
    // OrbitControls work in the camera's parent frame (/Cameras/default/rotated), so the
    // aircraft's world position is taken into it; the camera moves with the target, so
    // the reader's chosen view direction and distance are kept. This runs after the
    // page's own frame (registered later), so the next render shows it: one frame late.
    body.getWorldPosition(p);
    cam.parent.worldToLocal(p);
    d.subVectors(p, controls.target);
    if (d.lengthSq() === 0) return;  // paused: nothing to redraw
    cam.position.add(d);
    controls.target.copy(p);
    controls.update();
    viewer.set_dirty();
  }
  requestAnimationFrame(tick);
})();
"""


def write_replay(flights: dict[str, dict[str, Any]], problem: Problem, path: Path, *,
                 spheres: tuple[Sequence[dict], Sequence[dict]] = ((), ()),
                 force: bool = False) -> Path:
    """Write the replay of ``flights`` (configuration -> flight record with ``history``)
    to ``path`` as an output file (:func:`report.atomic.write_file`: never over a file
    the tool did not write unless ``force``; a failed write is one line)."""
    page = replay_page(flights, problem, spheres=spheres)
    return write_file(path, lambda tmp: tmp.write_text(page, encoding="utf-8"), force=force)


def replay_page(flights: dict[str, dict[str, Any]], problem: Problem, *,
                spheres: tuple[Sequence[dict], Sequence[dict]] = ((), ())) -> str:
    """The replay of ``flights`` as one static HTML page."""
    meshcat = Meshcat()
    meshcat.Delete()
    # NED -> Meshcat's z-up world, scaled and centred so that the default camera sees the
    # whole mission (a camera pose set here does not reach the static page).
    mid = 0.5 * (np.asarray(problem.scenario.start) + np.asarray(problem.scenario.end))
    span = float(np.linalg.norm(np.subtract(problem.scenario.end, problem.scenario.start)))
    scale = SCENE_SIZE / span
    flip = RotationMatrix.MakeXRotation(np.pi)
    meshcat.SetTransform("/world", RigidTransform(flip, -(flip @ mid) * scale))
    meshcat.SetProperty("/world", "scale", [scale] * 3)
    known, hidden = spheres
    for k, s in enumerate(known):
        meshcat.SetObject(f"/world/spheres/known{k}", Sphere(s["radius"]), Rgba(*_KNOWN, 0.35))
        meshcat.SetTransform(f"/world/spheres/known{k}", RigidTransform(s["centre"]))
    for k, s in enumerate(hidden):
        meshcat.SetObject(f"/world/spheres/hidden{k}", Sphere(s["radius"]), Rgba(*_HIDDEN, 0.35))
        meshcat.SetTransform(f"/world/spheres/hidden{k}", RigidTransform(s["centre"]))
    for p, name in ((problem.scenario.start, "start"), (problem.scenario.end, "goal")):
        meshcat.SetObject(f"/world/{name}", Sphere(2.0), Rgba(*_ENDS, 0.8))
        meshcat.SetTransform(f"/world/{name}", RigidTransform(p))
    meshcat.StartRecording(frames_per_second=FPS, set_visualizations_while_recording=False)
    for c, rec in flights.items():
        rgb = palette.rgb(c)  # the configuration's colour in every figure
        h = rec["history"]
        r = np.asarray(h["r"], float)
        meshcat.SetLine(f"/world/flights/{c}/flown", r.T, 2.0, Rgba(*rgb, 1.0))
        for k, plan in enumerate(rec.get("plans", [])):
            nodes = np.asarray(plan["nodes"]["r"], float)
            meshcat.SetLine(f"/world/flights/{c}/planned/{k}", nodes.T, 1.0, Rgba(*rgb, _PLANNED_ALPHA))
        body = f"/world/flights/{c}/aircraft"
        meshcat.SetObject(body, Box(12.0, 18.0, 1.6), Rgba(*rgb, 1.0))
        t, q = np.asarray(h["t"], float), np.asarray(h["quaternion"], float)
        step = max(1, int(round(1.0 / (FPS * (t[1] - t[0]))))) if len(t) > 1 else 1
        for j in range(0, len(t), step):
            pose = RigidTransform(Quaternion(q[j] / np.linalg.norm(q[j])), r[j])
            meshcat.SetTransform(body, pose, float(t[j]))
    meshcat.StopRecording()
    meshcat.PublishRecording()
    duration = max((float(rec["history"]["t"][-1]) for rec in flights.values()
                    if len(rec["history"]["t"])), default=0.0)
    page = meshcat.StaticHtml()
    end = page.rfind("</body>")
    if end < 0:
        raise ValueError("Meshcat.StaticHtml() returned a page without </body>")
    overlay = _overlay(list(flights), duration, bool(known), bool(hidden))
    return page[:end] + overlay + page[end:]


def _overlay(configurations: list[str], duration: float, known: bool, hidden: bool) -> str:
    """The legend, time readout and follow checkbox, with the script that drives them."""
    def swatch(colour: str, label: str, *, line: bool = False, alpha: float = 1.0) -> str:
        shape = "height:3px;margin:6px 0" if line else "height:12px;border-radius:6px"
        return (f'<div><span style="display:inline-block;width:18px;{shape};'
                f'background:{colour};opacity:{alpha};margin-right:6px"></span>'
                f"{html.escape(label)}</div>")

    items = [swatch(palette.colour(c), c) for c in configurations]
    if known:
        items.append(swatch(to_hex(_KNOWN), "known sphere"))
    if hidden:
        items.append(swatch(to_hex(_HIDDEN), "hidden sphere"))
    items += [swatch(to_hex(_ENDS), "start / goal"),
              swatch("#333333", "flown path", line=True),
              swatch("#333333", "planned segments", line=True, alpha=_PLANNED_ALPHA)]
    # JSON is a JS literal; "</" is escaped so that no name can close the <script>.
    follow = json.dumps(configurations[0] if configurations else None).replace("</", "<\\/")
    script = _SCRIPT % {"follow": follow, "duration": json.dumps(duration)}
    checkbox = ('<label><input type="checkbox" id="replay-follow" checked> follow aircraft'
                f" ({html.escape(configurations[0])})</label>" if configurations else "")
    return ('<div id="replay-overlay" style="position:absolute;top:8px;left:8px;z-index:10;'
            "padding:6px 10px;background:rgba(255,255,255,0.85);border-radius:4px;"
            'font:13px sans-serif;color:#222">'
            '<div id="replay-time" style="font-weight:bold;font-variant-numeric:tabular-nums">'
            f"t = &ndash; / {duration:.2f} s</div>{checkbox}"
            f'<div id="replay-legend" style="margin-top:4px">{"".join(items)}</div></div>'
            f"\n<script>{script}</script>\n")
