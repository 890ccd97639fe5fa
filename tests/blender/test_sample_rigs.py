# SPDX-License-Identifier: GPL-3.0-or-later
"""The committed sample rigs: they open, are skinned, match what make_rigs.py builds and the JSON bone lists."""

from __future__ import annotations

import json

import numpy as np
import pytest

import blender_env
from blender_env import ROOT
from test_measure import ARMATURES, SAMPLES, make_rigs, open_rig

RIG_JSON = ROOT / "tests" / "data" / "rigs"
NAMES = tuple(ARMATURES)


def bone_table(ob) -> dict:
    return {b.name: (b.parent.name if b.parent else None, tuple(b.head_local), tuple(b.tail_local))
            for b in ob.data.bones}


def test_readme_and_licence():
    text = (SAMPLES / "README.md").read_text(encoding="utf-8")
    assert "CC0" in text
    for name in NAMES:
        assert f"{name}.blend" in text
    assert "make_rigs.py" in text


@pytest.mark.parametrize("name", NAMES)
def test_sample_file_is_small_skinned_and_matches_its_bone_list(bpy_module, name):
    path = SAMPLES / f"{name}.blend"
    assert path.stat().st_size < 1024 * 1024, f"{path.name} is {path.stat().st_size} bytes"
    with open(path, "rb") as f:
        magic = f.read(2)
    assert magic in (b"\x28\xb5", b"\x1f\x8b"), "save with compress=True (zstd or gzip)"
    ob = open_rig(bpy_module, name)
    assert ob.type == "ARMATURE"
    dump = json.loads((RIG_JSON / f"{name}.json").read_text(encoding="utf-8"))
    table = bone_table(ob)
    assert {n: p for n, (p, _, _) in table.items()} == dump["bones"]
    for n, h in dump["heads"].items():
        np.testing.assert_allclose(table[n][1], h, atol=1e-4, err_msg=n)
    meshes = [o for o in bpy_module.data.objects if o.type == "MESH" and o.parent is ob]
    assert len(meshes) == 1
    mesh = meshes[0]
    mods = [m for m in mesh.modifiers if m.type == "ARMATURE"]
    assert len(mods) == 1 and mods[0].object is ob
    groups = {g.index: g.name for g in mesh.vertex_groups}
    assert set(groups.values()) <= set(table), "vertex groups must name bones"
    for v in mesh.data.vertices:  # every vertex follows exactly one bone, fully
        assert [(groups[g.group], round(g.weight, 6)) for g in v.groups][0][1] == 1.0
        assert len(v.groups) == 1


def test_skin_follows_the_pose(bpy_module):
    ob = open_rig(bpy_module, "basic_model")
    mesh = bpy_module.data.objects["Body"]
    gi = mesh.vertex_groups["LeftForearm"].index
    idx = [v.index for v in mesh.data.vertices if v.groups[0].group == gi]

    def evaluated():
        dg = bpy_module.context.evaluated_depsgraph_get()
        me = mesh.evaluated_get(dg).to_mesh()
        co = np.array([me.vertices[i].co[:] for i in idx])
        mesh.evaluated_get(dg).to_mesh_clear()
        return co

    rest = evaluated()
    pb = ob.pose.bones["LeftForearm"]
    pb.rotation_mode = "XYZ"
    pb.rotation_euler = (0.0, 0.0, np.radians(90.0))
    bpy_module.context.view_layer.update()
    posed = evaluated()
    elbow = np.array(ob.data.bones["LeftForearm"].head_local)
    # a rigid rotation about the elbow: distances to it are kept, the forearm's skin moved
    np.testing.assert_allclose(np.linalg.norm(posed - elbow, axis=1), np.linalg.norm(rest - elbow, axis=1),
                               atol=1e-5)
    assert np.max(np.linalg.norm(posed - rest, axis=1)) > 0.2


@pytest.mark.parametrize("name", ["basic_model", "mixamo_style", "rigify_metarig"])
def test_committed_file_is_what_the_script_builds(bpy_module, name):
    """Regenerate in memory and compare bone by bone (rigify_generated is too slow to rebuild here)."""
    committed = bone_table(open_rig(bpy_module, name))
    mr = make_rigs()
    mr.reset_scene()
    built = bone_table(mr.BUILDERS[name]())
    # Rigify's own metarig moves by up to 0.1 mm between Blender versions (finger tails, 4.2 vs 5.3)
    tol = 1e-3 if name.startswith("rigify") else 1e-5
    assert set(built) == set(committed)
    for n, (p, h, t) in built.items():
        assert committed[n][0] == p, n
        np.testing.assert_allclose(committed[n][1], h, atol=tol, err_msg=n)
        np.testing.assert_allclose(committed[n][2], t, atol=tol, err_msg=n)


def test_script_writes_a_file(bpy_module, tmp_path):
    mr = make_rigs()
    assert mr.main(["--only", "basic_model", "--out", str(tmp_path), "--dump-json", str(tmp_path)]) == 0
    assert (tmp_path / "basic_model.blend").stat().st_size > 10_000
    dump = json.loads((tmp_path / "basic_model.json").read_text(encoding="utf-8"))
    assert dump["bones"] == json.loads((RIG_JSON / "basic_model.json").read_text(encoding="utf-8"))["bones"]


def test_basic_model_is_the_papers_model(bpy_module, ext):
    """8 joints / 15 DOF: one root that carries the translation and four 2-segment limbs ending in hands/feet."""
    bonemap = blender_env.ext_module("addon.retarget.bonemap")
    ob = open_rig(bpy_module, "basic_model")
    bones = ob.data.bones
    assert bones["Root"].parent is None
    assert [b.name for b in bones if b.parent is None] == ["Root"]
    for role in bonemap.ROLES:
        assert role == "root" or role == "head" or role in bones
    for up, mid, end in bonemap.CHAINS:
        assert bones[mid].parent.name == up and bones[end].parent.name == mid
    # T-pose: arms horizontal along +-X, legs vertical; the left side is +X
    for s, sgn in (("Left", 1), ("Right", -1)):
        for part in ("UpperArm", "Forearm"):
            d = np.array(bones[s + part].tail_local - bones[s + part].head_local)
            np.testing.assert_allclose(d / np.linalg.norm(d), [sgn, 0, 0], atol=1e-6)
        for part in ("Thigh", "Shin"):
            d = np.array(bones[s + part].tail_local - bones[s + part].head_local)
            np.testing.assert_allclose(d / np.linalg.norm(d), [0, 0, -1], atol=1e-6)


def test_rigify_generated_limbs_are_in_fk(bpy_module):
    """The retarget keys Rigify's FK controls: the sample rig's limbs are switched to FK (IK_FK = 1)."""
    rig = open_rig(bpy_module, "rigify_generated")
    for n in ("upper_arm_parent.L", "upper_arm_parent.R", "thigh_parent.L", "thigh_parent.R"):
        assert rig.pose.bones[n]["IK_FK"] == pytest.approx(1.0), n
