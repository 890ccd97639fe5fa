# SPDX-License-Identifier: GPL-3.0-or-later
"""The Frame Rate option in Blender: 0 means the scene's rate (render.fps / fps_base) for a capture whose files
carry none, a rate in the panel or the import dialog wins over the scene's, and the files' own rate over all."""

from __future__ import annotations

import pytest

from blender_env import ext_module
from er_helpers import basic_rig, core_solve, plain_counts


def _take(tmp_path, with_rate: bool):
    """A 3 s 3-D take of the procedural actor (60 samples a second), with or without ``# fps=`` in the file."""
    t3 = ext_module("core.sample").make_motion(3.0, 60.0, 2)
    data = ext_module("core.data").Tracks3D(t3.frames, t3.points, 60.0 if with_rate else None)
    path = tmp_path / ("rated.csv" if with_rate else "unrated.csv")
    ext_module("core.formats").write_tracks3d(data, path)
    assert ("# fps=" in path.read_text()) == with_rate
    return path


def _retarget(bpy, ob, path, panel_fps=0.0):
    s = bpy.context.scene.effector_retarget
    s.armature, s.tracks3d_path, s.fps = ob, str(path), panel_fps
    assert bpy.ops.er.retarget() == {"FINISHED"}
    return s.result


def test_zero_means_the_scenes_rate(ext, tmp_path):
    import bpy

    ob = basic_rig()
    path = _take(tmp_path, with_rate=False)
    body = ext_module("addon.retarget.measure").measure_rig(ob, ext_module("addon.retarget.mapping").detect(ob)
                                                             .mapping).body
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = 30, 1.001                  # NTSC: 29.97 frames per second
    ref = core_solve(tracks3d=path, body=body, fps=30 / 1.001)
    other = core_solve(tracks3d=path, body=body, fps=60.0)
    assert len(ref.keyframes) != len(other.keyframes)                   # the rate changes the result
    r = _retarget(bpy, ob, path)
    assert (r.frames, r.keys) == (len(ref.frames), len(ref.keyframes))
    assert r.max_error == pytest.approx(plain_counts(ref)["max_effector_error"], rel=1e-6)
    # a rate in the panel wins over the scene's
    r = _retarget(bpy, ob, path, panel_fps=60.0)
    assert r.keys == len(other.keyframes)
    assert r.max_error == pytest.approx(plain_counts(other)["max_effector_error"], rel=1e-6)


def test_import_uses_the_scenes_rate_and_keeps_the_files_own(ext, tmp_path):
    """Import Capture sets the scene to the capture's rate: the scene's own (kept) for a file without one, the
    dialog's when given, the file's when it has one."""
    import bpy

    scene = bpy.context.scene
    unrated, rated = _take(tmp_path, with_rate=False), _take(tmp_path, with_rate=True)
    scene.render.fps, scene.render.fps_base = 25, 1.0
    assert bpy.ops.er.import_capture(filepath=str(unrated), import_raw=False) == {"FINISHED"}
    assert (scene.render.fps, scene.render.fps_base) == (25, pytest.approx(1.0))
    scene.render.fps, scene.render.fps_base = 30, 1.001
    assert bpy.ops.er.import_capture(filepath=str(unrated), import_raw=False) == {"FINISHED"}
    assert scene.render.fps / scene.render.fps_base == pytest.approx(30 / 1.001, rel=1e-6)
    assert bpy.ops.er.import_capture(filepath=str(unrated), import_raw=False, fps=48.0) == {"FINISHED"}
    assert (scene.render.fps, scene.render.fps_base) == (48, pytest.approx(1.0))
    scene.render.fps, scene.render.fps_base = 24, 1.0
    assert bpy.ops.er.import_capture(filepath=str(rated), import_raw=False) == {"FINISHED"}
    assert (scene.render.fps, scene.render.fps_base) == (60, pytest.approx(1.0))
