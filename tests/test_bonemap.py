# SPDX-License-Identifier: GPL-3.0-or-later
"""Bone mapping (addon/retarget/bonemap.py) under plain Python: presets, the generic matcher, validation, files.

addon/retarget/bonemap.py uses the project's typed errors through a relative import (``..core.errors``), so it
is loaded as part of the real package tree under a stand-in package name ("er_ext", rooted at the
repository): that works whatever the checkout folder is called (its parent on sys.path would make
the package name depend on the folder name). A subprocess with Blender's modules blocked proves it
needs no bpy.
"""

from __future__ import annotations

import importlib
import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
RIGS = ROOT / "tests" / "data" / "rigs"
PKG = "er_ext"

LOADER = f"""
import importlib, importlib.util, sys
spec = importlib.util.spec_from_file_location({PKG!r}, {str(ROOT / "__init__.py")!r},
                                              submodule_search_locations=[{str(ROOT)!r}])
pkg = importlib.util.module_from_spec(spec)
sys.modules[{PKG!r}] = pkg
spec.loader.exec_module(pkg)
"""


def _load():
    if PKG not in sys.modules:
        exec(LOADER, {})
    return importlib.import_module(f"{PKG}.addon.retarget.bonemap"), importlib.import_module(f"{PKG}.core.errors")


bm, errors = _load()


def rig(name: str) -> dict:
    return json.loads((RIGS / f"{name}.json").read_text(encoding="utf-8"))


def chain(*names: str, parent: str | None = None) -> dict:
    """{bone: parent} for a simple chain."""
    out = {}
    for n in names:
        out[n] = parent
        parent = n
    return out


# -- import without Blender ----------------------------------------------------------------------

def test_imports_without_bpy():
    code = ("import sys\nfor m in ('bpy', 'mathutils', 'bpy_extras', 'bmesh'):\n    sys.modules[m] = None\n"
            + LOADER + f"import {PKG}.addon.retarget.bonemap as b\nprint(len(b.ROLES), sorted(b.PRESETS))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.startswith("14 ")


# -- presets on the real bone lists ----------------------------------------------------------------

def _chains_follow_heads(mapping: dict, heads: dict) -> None:
    """Independent sanity check from the rest positions: left roles on +X, the arm chain goes outwards
    and the leg chain downwards (the fixtures are Blender-convention rigs, +X = the character's left)."""
    up = 2 if "mixamorig:Hips" not in heads else 1  # the Mixamo fixture is in FBX armature space (Y up)
    for side, sgn in (("Left", 1), ("Right", -1)):
        xs = [heads[mapping[side + p]][0] * sgn for p in ("UpperArm", "Forearm", "Hand")]
        assert xs[0] > 0 and xs[0] < xs[1] < xs[2], (side, xs)
        zs = [heads[mapping[side + p]][up] for p in ("Thigh", "Shin", "Foot")]
        assert zs[0] > zs[1] > zs[2], (side, zs)
        assert heads[mapping[side + "Thigh"]][0] * sgn > 0


def test_rigify_metarig_preset():
    d = rig("rigify_metarig")
    assert len(d["bones"]) == 159
    det = bm.detect_mapping(d["bones"], d["heads"])
    assert (det.preset, det.missing, det.problems, det.confidence) == ("rigify_metarig", [], [], 1.0)
    assert det.mapping["root"] == "spine" and det.mapping["head"] == "spine.006"
    assert det.mapping["LeftUpperArm"] == "upper_arm.L" and det.mapping["RightShin"] == "shin.R"
    _chains_follow_heads(det.mapping, d["heads"])


def test_rigify_generated_prefers_fk_controls_and_def_preset_handles_split_bones():
    d = rig("rigify_generated")
    assert len(d["bones"]) == 706
    det = bm.detect_mapping(d["bones"], d["heads"])
    assert (det.preset, det.missing, det.problems) == ("rigify_fk", [], [])
    assert det.mapping["root"] == "torso" and det.mapping["LeftHand"] == "hand_fk.L"
    _chains_follow_heads(det.mapping, d["heads"])
    dd = bm.preset_mapping("rigify_def", d["bones"])
    assert dd.complete
    # the first of the two DEF segments; its chain continues through the .001 segment
    assert dd.mapping["LeftUpperArm"] == "DEF-upper_arm.L"
    assert d["bones"]["DEF-forearm.L"] == "DEF-upper_arm.L.001"
    assert d["bones"]["DEF-upper_arm.L.001"] == "DEF-upper_arm.L"
    _chains_follow_heads(dd.mapping, d["heads"])
    # the DEF forearm starts where the upper arm's second segment ends: the elbow
    assert d["heads"]["DEF-forearm.L"] == d["heads"]["forearm_fk.L"]


def test_basic_model_preset():
    d = rig("basic_model")
    det = bm.detect_mapping(d["bones"], d["heads"])
    assert (det.preset, det.missing, det.problems) == ("effector_retarget", [], [])
    assert set(det.mapping) == set(bm.ROLES)
    _chains_follow_heads(det.mapping, d["heads"])


@pytest.mark.parametrize("prefix", ["mixamorig:", "", "mixamorig1:", "mixamorig12:", "mixamorig_"])
def test_mixamo_preset_any_namespace(prefix):
    d = rig("mixamo_style")
    ren = {n: prefix + n.split(":", 1)[1] for n in d["bones"]}
    bones = {ren[n]: (ren[p] if p else None) for n, p in d["bones"].items()}
    heads = {ren[n]: h for n, h in d["heads"].items()}
    det = bm.detect_mapping(bones, heads)
    assert (det.preset, det.missing, det.problems) == ("mixamo", [], [])
    assert det.mapping["LeftUpperArm"] == prefix + "LeftArm"      # not LeftShoulder (the clavicle)
    assert det.mapping["LeftShin"] == prefix + "LeftLeg"
    assert det.mapping["HeadEnd"] == prefix + "HeadTop_End"
    assert all(b.startswith(prefix) for b in det.mapping.values())


def test_generic_matcher_agrees_with_presets_on_the_fixtures():
    for name in ("basic_model", "mixamo_style", "rigify_metarig"):
        d = rig(name)
        preset = bm.detect_mapping(d["bones"], d["heads"])
        generic = bm.generic_mapping(d["bones"], d["heads"])
        expected = dict(preset.mapping)
        if name == "rigify_metarig":   # "spine.006" says nothing about a head; the root comes from the thighs
            del expected["head"]
            assert generic.missing == ["head"]
        assert generic.mapping == expected, name
        assert generic.confidence < preset.confidence


def test_detection_is_independent_of_bone_order(rng):
    d = rig("rigify_generated")
    names = list(d["bones"])
    ref = bm.detect_mapping(d["bones"]).mapping
    for _ in range(3):
        order = rng.permutation(len(names))
        shuffled = {names[i]: d["bones"][names[i]] for i in order}
        assert bm.detect_mapping(shuffled).mapping == ref
        assert bm.generic_mapping(shuffled).mapping == bm.generic_mapping(d["bones"]).mapping


# -- the generic matcher on hand-written rigs ----------------------------------------------------

UE4 = {
    "root": None, "pelvis": "root", "spine_01": "pelvis", "spine_02": "spine_01", "spine_03": "spine_02",
    "neck_01": "spine_03", "head": "neck_01",
    "ik_foot_root": "root", "ik_foot_l": "ik_foot_root", "ik_foot_r": "ik_foot_root",
    "ik_hand_root": "root", "ik_hand_gun": "ik_hand_root", "ik_hand_l": "ik_hand_gun", "ik_hand_r": "ik_hand_gun",
}
for _s in ("l", "r"):
    UE4.update({f"clavicle_{_s}": "spine_03", f"upperarm_{_s}": f"clavicle_{_s}", f"lowerarm_{_s}": f"upperarm_{_s}",
                f"hand_{_s}": f"lowerarm_{_s}", f"upperarm_twist_01_{_s}": f"upperarm_{_s}",
                f"lowerarm_twist_01_{_s}": f"lowerarm_{_s}", f"thigh_{_s}": "pelvis", f"calf_{_s}": f"thigh_{_s}",
                f"foot_{_s}": f"calf_{_s}", f"ball_{_s}": f"foot_{_s}", f"calf_twist_01_{_s}": f"calf_{_s}",
                f"thigh_twist_01_{_s}": f"thigh_{_s}", f"index_01_{_s}": f"hand_{_s}"})


def test_generic_ue4_mannequin():
    det = bm.detect_mapping(UE4)
    assert (det.preset, det.missing, det.problems) == ("generic", [], [])
    assert det.mapping == {
        "root": "pelvis", "head": "head",
        "LeftUpperArm": "upperarm_l", "LeftForearm": "lowerarm_l", "LeftHand": "hand_l",
        "RightUpperArm": "upperarm_r", "RightForearm": "lowerarm_r", "RightHand": "hand_r",
        "LeftThigh": "thigh_l", "LeftShin": "calf_l", "LeftFoot": "foot_l",
        "RightThigh": "thigh_r", "RightShin": "calf_r", "RightFoot": "foot_r"}
    assert 0 < det.confidence < 1


def test_generic_blender_spaced_names_and_biped():
    blender = {"Hips": None, "Spine": "Hips", "Chest": "Spine", "Neck": "Chest", "Head": "Neck"}
    biped = {"Bip01": None, "Bip01 Pelvis": "Bip01", "Bip01 Spine": "Bip01 Pelvis", "Bip01 Neck": "Bip01 Spine",
             "Bip01 Head": "Bip01 Neck", "Bip01 HeadNub": "Bip01 Head"}
    for s in ("L", "R"):
        blender.update(chain(f"Shoulder.{s}", f"Upper Arm.{s}", f"Forearm.{s}", f"Hand.{s}", parent="Chest"))
        blender.update(chain(f"Thigh.{s}", f"Shin.{s}", f"Foot.{s}", f"Toe.{s}", parent="Hips"))
        biped.update(chain(f"Bip01 {s} Clavicle", f"Bip01 {s} UpperArm", f"Bip01 {s} Forearm", f"Bip01 {s} Hand",
                           f"Bip01 {s} Finger0", parent="Bip01 Neck"))
        biped.update(chain(f"Bip01 {s} Thigh", f"Bip01 {s} Calf", f"Bip01 {s} Foot", f"Bip01 {s} Toe0",
                           parent="Bip01 Pelvis"))
    d = bm.detect_mapping(blender)
    assert (d.missing, d.problems) == ([], [])
    assert d.mapping["LeftUpperArm"] == "Upper Arm.L" and d.mapping["RightShin"] == "Shin.R"
    assert d.mapping["root"] == "Hips" and "HeadEnd" not in d.mapping
    d = bm.detect_mapping(biped)
    assert (d.missing, d.problems) == ([], [])
    assert d.mapping["root"] == "Bip01 Pelvis" and d.mapping["HeadEnd"] == "Bip01 HeadNub"
    assert d.mapping["LeftShin"] == "Bip01 L Calf" and d.mapping["RightUpperArm"] == "Bip01 R UpperArm"


@pytest.mark.parametrize("name, side, key, index", [
    ("mixamorig:LeftForeArm", "Left", "forearm", 0),
    ("DEF-upper_arm.L.001", "Left", "upperarm", 1),
    ("Bip01 R Calf", "Right", "calf", 0),
    ("calf_r", "Right", "calf", 0),
    ("l_thigh", "Left", "thigh", 0),
    ("J_Bip_L_UpperArm", "Left", "upperarm", 0),
    ("Upper Arm.R", "Right", "upperarm", 0),
    ("LeftUpLeg", "Left", "upleg", 0),
    ("HeadTop_End", None, "headtopend", 0),
    ("upperarm_twist_01_l", "Left", "", 0),     # twist bones are no candidates
    ("MCH-forearm_ik.L", "Left", "", 0),
    ("LeftHandThumb1", "Left", "handthumb", 1),
])
def test_canonical_name(name, side, key, index):
    c = bm.canonical_name(name)
    assert (c.side, c.key, c.index) == (side, key, index)


def test_generic_prefers_a_valid_chain_over_a_better_named_stray_bone():
    bones = {"hips": None}
    for s in ("L", "R"):
        bones.update(chain(f"upper_arm.{s}", f"forearm.{s}", f"wrist.{s}", parent="hips"))
        bones.update(chain(f"thigh.{s}", f"shin.{s}", f"foot.{s}", parent="hips"))
        bones[f"hand_ctrl.{s}"] = "hips"       # "hand" names it better, but it is not below the forearm
    bones["head"] = "hips"
    d = bm.generic_mapping(bones)
    assert d.mapping["LeftHand"] == "wrist.L" and d.mapping["RightHand"] == "wrist.R"
    assert d.problems == []


def test_structural_fallbacks_side_from_rest_position_middle_bone_and_root():
    # Names without side markers (as after duplicating a chain): the rest x decides left (+X) and right.
    bones, heads = {"Torso0": None, "head": "Torso0"}, {"Torso0": (0, 0, 1.0), "head": (0, 0, 1.6)}
    for suffix, x in (("", -1.0), (".001", 1.0)):
        bones.update(chain(f"upperarm{suffix}", f"Bone.A{suffix}", f"hand{suffix}", parent="Torso0"))
        bones.update(chain(f"thigh{suffix}", f"shin{suffix}", f"foot{suffix}", parent="Torso0"))
        heads.update({f"upperarm{suffix}": (0.2 * x, 0, 1.4), f"Bone.A{suffix}": (0.5 * x, 0, 1.4),
                      f"hand{suffix}": (0.8 * x, 0, 1.4), f"thigh{suffix}": (0.1 * x, 0, 0.9),
                      f"shin{suffix}": (0.1 * x, 0, 0.5), f"foot{suffix}": (0.1 * x, 0, 0.1)})
    d = bm.detect_mapping(bones, heads)
    assert d.preset == "generic" and d.missing == [] and d.problems == []
    assert d.mapping["LeftUpperArm"] == "upperarm.001" and d.mapping["RightUpperArm"] == "upperarm"
    assert d.mapping["LeftForearm"] == "Bone.A.001" and d.mapping["RightForearm"] == "Bone.A"   # from the path
    assert d.mapping["root"] == "Torso0"                                    # common ancestor of the thighs
    # mirrored rest positions swap the sides
    mirrored = {n: (-h[0], h[1], h[2]) for n, h in heads.items()}
    m = bm.detect_mapping(bones, mirrored).mapping
    assert m["LeftUpperArm"] == "upperarm" and m["LeftFoot"] == "foot"
    # without rest positions the sides cannot be told: those roles are reported missing
    assert "LeftUpperArm" in bm.detect_mapping(bones).missing


def test_nothing_to_match():
    d = bm.detect_mapping({"Bone": None, "Bone.001": "Bone"})
    assert d.missing == list(bm.ROLES) and d.confidence == 0.0 and d.mapping == {}


# -- validation ----------------------------------------------------------------------------------

def test_validate_mapping_names_role_and_bone():
    d = rig("rigify_metarig")
    good = bm.preset_mapping("rigify_metarig", d["bones"]).mapping
    assert bm.validate_mapping(good, d["bones"]) == []
    bad = dict(good)
    del bad["LeftFoot"]
    bad["RightHand"] = "hand.R.typo"
    bad["LeftForearm"] = "forearm.R"          # not below upper_arm.L
    bad["HeadEnd"] = "spine.006"              # same bone as head
    bad["Tail"] = "spine.001"
    probs = bm.validate_mapping(bad, d["bones"])
    text = "\n".join(probs)
    assert "role 'LeftFoot' has no bone" in text
    assert "role 'RightHand': bone 'hand.R.typo' is not in the armature" in text
    assert "role 'LeftForearm': bone 'forearm.R' is not below 'LeftUpperArm' bone 'upper_arm.L'" in text
    assert "bone 'spine.006' is mapped to both 'head' and 'HeadEnd'" in text
    assert "unknown role 'Tail' (bone 'spine.001')" in text
    # a valid chain that skips levels (Rigify's split DEF bones) is fine
    g = rig("rigify_generated")
    assert bm.validate_mapping(bm.PRESETS["rigify_def"], g["bones"]) == []


def test_hierarchy_cycles_do_not_hang():
    bones = {"a": "b", "b": "a"}
    assert bm._ancestors("a", bones) == ["b"]
    assert bm.validate_mapping({"LeftUpperArm": "a", "LeftForearm": "b"}, bones)  # reports, returns


def test_unknown_preset():
    with pytest.raises(KeyError, match="unknown bone-mapping preset 'maya'.*mixamo"):
        bm.preset_mapping("maya", {})


# -- the mapping file ----------------------------------------------------------------------------

def test_mapping_file_round_trip(tmp_path):
    d = rig("mixamo_style")
    m = bm.detect_mapping(d["bones"]).mapping
    p = tmp_path / "map.json"
    bm.save_mapping(m, p, preset="mixamo")
    doc = json.loads(p.read_text(encoding="utf-8"))
    assert doc["format"] == bm.FILE_FORMAT and doc["version"] == 1 and doc["preset"] == "mixamo"
    assert list(doc["bones"]) == [r for r in bm.ALL_ROLES if r in m]       # roles in canonical order
    assert bm.load_mapping(p) == m
    assert bm.mapping_from_json(bm.mapping_to_json(m)) == m


@pytest.mark.parametrize("text, match", [
    ('{"format": "effector_retarget.bonemap", "version": 1, "bones": {', r"map\.json, line 1: not valid JSON"),
    ('[1, 2]', r"map\.json: a bone mapping must be a JSON object"),
    ('{"format": "bvh", "version": 1, "bones": {}}', r"map\.json, format: key 'format' must be"),
    ('{"format": "effector_retarget.bonemap", "version": 7, "bones": {}}', r"map\.json, version: key 'version'"),
    ('{"format": "effector_retarget.bonemap", "version": 1, "bones": []}', r"map\.json, bones: key 'bones'"),
    ('{"format": "effector_retarget.bonemap", "version": 1, "bones": {"Tail": "x"}}',
     r"map\.json, bones\.Tail: unknown role 'Tail'"),
    ('{"format": "effector_retarget.bonemap", "version": 1, "bones": {"head": 3}}',
     r"map\.json, bones\.head: the bone name must be a non-empty string, got 3"),
])
def test_mapping_file_errors_name_file_and_key(tmp_path, text, match):
    p = tmp_path / "map.json"
    p.write_text(text, encoding="utf-8")
    with pytest.raises(errors.FormatError, match=match):
        bm.load_mapping(p)


def test_mapping_file_missing_and_bad_mapping(tmp_path):
    with pytest.raises(errors.FormatError, match=r"nothere\.json: cannot read"):
        bm.load_mapping(tmp_path / "nothere.json")
    with pytest.raises(ValueError, match="unknown role 'Tail'"):
        bm.mapping_to_json({"Tail": "x"})
    with pytest.raises(ValueError, match="role 'head': the bone name must be a non-empty string"):
        bm.mapping_to_json({"head": ""})
