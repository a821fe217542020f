"""The interactive 3D replay of flights: a Drake Meshcat recording saved as one HTML file.

Each configuration's aircraft (a box in its :mod:`report.palette` colour, in its flown
wind-axes attitude) flies its logged path in mission time; the spheres (the hidden one
red), the flown paths and the planned segments are drawn with it. Everything is placed
under a frame that turns NED (z down) into Meshcat's z-up world. ``Meshcat.StaticHtml``
inlines the viewer's JavaScript and the recording, so the file opens offline in any
browser (the tests load it in headless Chromium).
"""
from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.colors import to_rgb
from pydrake.common.eigen_geometry import Quaternion
from pydrake.geometry import Box, Meshcat, Rgba, Sphere
from pydrake.math import RigidTransform, RotationMatrix

from formulations.problem import Problem
from report import palette

FPS = 25
#: Size [Meshcat units] the start-to-goal distance is drawn at.
SCENE_SIZE = 4.0
_HIDDEN = to_rgb(palette.HIDDEN_SPHERE)


def write_replay(flights: dict[str, dict[str, Any]], problem: Problem, path: Path, *,
                 spheres: tuple[Sequence[dict], Sequence[dict]] = ((), ())) -> Path:
    """Write the replay of ``flights`` (configuration -> flight record with ``history``)."""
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
        meshcat.SetObject(f"/world/spheres/known{k}", Sphere(s["radius"]), Rgba(0.5, 0.5, 0.5, 0.35))
        meshcat.SetTransform(f"/world/spheres/known{k}", RigidTransform(s["centre"]))
    for k, s in enumerate(hidden):
        meshcat.SetObject(f"/world/spheres/hidden{k}", Sphere(s["radius"]), Rgba(*_HIDDEN, 0.35))
        meshcat.SetTransform(f"/world/spheres/hidden{k}", RigidTransform(s["centre"]))
    for p, name in ((problem.scenario.start, "start"), (problem.scenario.end, "goal")):
        meshcat.SetObject(f"/world/{name}", Sphere(2.0), Rgba(0.1, 0.6, 0.1, 0.8))
        meshcat.SetTransform(f"/world/{name}", RigidTransform(p))
    meshcat.StartRecording(frames_per_second=FPS, set_visualizations_while_recording=False)
    for c, rec in flights.items():
        rgb = palette.rgb(c)  # the configuration's colour in every figure
        h = rec["history"]
        r = np.asarray(h["r"], float)
        meshcat.SetLine(f"/world/flights/{c}/flown", r.T, 2.0, Rgba(*rgb, 1.0))
        for k, plan in enumerate(rec.get("plans", [])):
            nodes = np.asarray(plan["nodes"]["r"], float)
            meshcat.SetLine(f"/world/flights/{c}/planned/{k}", nodes.T, 1.0, Rgba(*rgb, 0.35))
        body = f"/world/flights/{c}/aircraft"
        meshcat.SetObject(body, Box(12.0, 18.0, 1.6), Rgba(*rgb, 1.0))
        t, q = np.asarray(h["t"], float), np.asarray(h["quaternion"], float)
        step = max(1, int(round(1.0 / (FPS * (t[1] - t[0]))))) if len(t) > 1 else 1
        for j in range(0, len(t), step):
            pose = RigidTransform(Quaternion(q[j] / np.linalg.norm(q[j])), r[j])
            meshcat.SetTransform(body, pose, float(t[j]))
    meshcat.StopRecording()
    meshcat.PublishRecording()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(meshcat.StaticHtml())
    return path
