"""The synthetic driving world (DESIGN §7): analytic scenes rendered with exact ground truth.

A scene (``drive.sample_scene``) is a street with curvature (``road``), facades of procedural
buildings with intersections (``buildings``), poles and trees, parked and moving cars
(``traffic``) and an ego trajectory with turns, speed changes, pitch and roll (``camera``).
``raycast`` intersects pixel rays with it exactly; ``texture`` colours each hit from its surface
coordinates only (``noise``, ``tex_street``, ``tex_car``), so frame t warped by the true depth
and motion reproduces frame t+1 wherever visible. ``render`` gives colour, depth and object ids,
``flow`` the exact flow and its visibility mask, ``velodyne`` scans and KITTI calib text.
Writers: ``writer`` (a KITTI raw drive), ``flow2015`` (a Flow 2015-layout set), ``cityscapes``
(a Cityscapes-layout set). The ``synth`` stage (``stages/synth.py``) composes them.
"""

from jdof_pipe.data.synth.drive import sample_scene
from jdof_pipe.data.synth.flow import FlowGT, gt_flow
from jdof_pipe.data.synth.render import Frame, render
from jdof_pipe.data.synth.scene import Scene, SceneConfig

__all__ = ["FlowGT", "Frame", "Scene", "SceneConfig", "gt_flow", "render", "sample_scene"]
