# SPDX-License-Identifier: GPL-3.0-or-later
"""The extension shell: registration, properties, sidebar, mapping operators, retarget error paths, contact sheet."""

from __future__ import annotations

import math

import numpy as np
import pytest

from blender_env import EXT_MODULE, ROOT, _disable, _enable, ext_module
from er_helpers import (action_fcurves, basic_rig, core_solve, fake_stages, plain_counts, rig_deviation,
                        scene_state, synthetic_motion, write_tracks3d_csv)

OUR_TYPES = ("ER_JointLimits", "ER_ResultSummary", "ER_SceneSettings", "ER_BoneMapItem", "ER_ObjectSettings",
             "ER_OT_import_capture", "ER_OT_detect_mapping", "ER_OT_load_mapping", "ER_OT_save_mapping",
             "ER_OT_retarget", "ER_OT_reset_limits", "ER_OT_render_contact_sheet", "ER_UL_bone_map",
             "VIEW3D_PT_er_retarget", "VIEW3D_PT_er_capture", "VIEW3D_PT_er_rig", "VIEW3D_PT_er_options",
             "VIEW3D_PT_er_limits", "VIEW3D_PT_er_result",
             # addon/capture_setup
             "ER_CaptureCamera", "ER_CaptureSetup", "ER_OT_calibrate_cameras", "ER_OT_track_markers",
             "ER_OT_capture_camera_add", "ER_OT_capture_camera_remove", "ER_UL_capture_cameras",
             "VIEW3D_PT_er_capture_setup", "VIEW3D_PT_er_calibrate", "VIEW3D_PT_er_track")


def _ours_on_bpy_types(bpy):
    return sorted(n for n in dir(bpy.types) if n.startswith(("ER_", "VIEW3D_PT_er_")))


def _import_menu_funcs(bpy):
    return [f"{getattr(f, '__module__', '')}.{getattr(f, '__name__', '')}"
            for f in bpy.types.TOPBAR_MT_file_import._dyn_ui_initialize()]


@pytest.mark.own_extension_cycle
def test_enable_disable_enable_leaves_nothing(bpy_module):
    bpy = bpy_module
    assert _ours_on_bpy_types(bpy) == []
    for _ in range(2):
        _enable(bpy)
        classes = [c for m in ("capture_setup.props", "retarget.props", "retarget.ops", "capture_setup.ops",
                               "retarget.panels", "capture_setup.panels")
                   for c in ext_module(f"addon.{m}").CLASSES]
        assert sorted(c.__name__ for c in classes) == sorted(OUR_TYPES)
        assert all(c.is_registered for c in classes)
        assert set(_ours_on_bpy_types(bpy)) <= set(OUR_TYPES)
        assert hasattr(bpy.types.Scene, "effector_retarget") and hasattr(bpy.types.Object, "effector_retarget")
        assert f"{EXT_MODULE}.addon.retarget.ops.menu_import_capture" in _import_menu_funcs(bpy)
        assert "retarget" in dir(bpy.ops.er)
        _disable()
        assert _ours_on_bpy_types(bpy) == []
        assert not any(c.is_registered for c in classes)
        assert not hasattr(bpy.types.Scene, "effector_retarget")
        assert not hasattr(bpy.types.Object, "effector_retarget")
        assert f"{EXT_MODULE}.addon.retarget.ops.menu_import_capture" not in _import_menu_funcs(bpy)


def test_manifest_matches_the_issue_and_validates(tmp_path):
    import subprocess
    import sys
    import tomllib

    m = tomllib.loads((ROOT / "blender_manifest.toml").read_text(encoding="utf-8"))
    assert m["schema_version"] == "1.0.0" and m["id"] == "effector_retarget" and m["type"] == "add-on"
    assert m["blender_version_min"] == "4.2.0" and m["license"] == ["SPDX:GPL-3.0-or-later"]
    assert set(m["tags"]) == {"Animation", "Rigging", "Tracking"} and "files" in m["permissions"]
    bpy = pytest.importorskip("bpy")
    from pathlib import Path

    scripts = Path(bpy.__file__).resolve().parents[2]  # .../bpy/<version>/scripts
    script = next(iter(scripts.glob("addons_core/bl_pkg/cli/blender_ext.py")), None)
    if script is None:
        pytest.skip("Blender's blender_ext.py is not in this bpy")
    r = subprocess.run([sys.executable, str(script), "validate", str(ROOT)], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def _all_props(cls):
    return [p for p in cls.bl_rna.properties if p.identifier not in ("rna_type", "name")]


def test_every_property_is_described(ext):
    props = ext_module("addon.retarget.props")
    for cls in props.CLASSES:
        for p in _all_props(cls):
            assert p.name and p.description, f"{cls.__name__}.{p.identifier} needs a name and a description"
            if p.type == "FLOAT":
                assert p.hard_min > -math.inf and p.hard_max < math.inf, f"{cls.__name__}.{p.identifier} limits"


def _expected_property(spec):
    """What the panel property of a solve option must be, from its core OptionSpec alone (docs/addon_architecture.md:
    name = label, the help in the description, default, hard and soft limits, subtype by unit, enum items = choices;
    an optional number keeps 0 for "not set", an optional vector the zero vector)."""
    if spec.kind == "bool":
        return {"type": "BOOLEAN", "default": bool(spec.default)}
    if spec.kind == "choice":
        return {"type": "ENUM", "default": spec.default, "items": [(i, label) for i, label, _ in spec.choices]}
    if spec.kind == "vector3":
        return {"type": "FLOAT", "default": [0.0, 0.0, 0.0], "subtype": "XYZ"}
    if spec.kind == "limits":
        return {"type": "POINTER"}
    low = min(spec.min, 0.0) if spec.optional else spec.min
    soft = spec.soft_min if spec.soft_min is not None else spec.min
    subtype = "DISTANCE" if spec.unit == "m" else "FACTOR" if (spec.min, spec.max, spec.unit) == (0.0, 1.0, "") \
        else "NONE"
    return {"type": "FLOAT", "default": 0.0 if spec.default is None else spec.default, "hard": (low, spec.max),
            "soft": (min(soft, 0.0) if spec.optional else soft,
                     spec.soft_max if spec.soft_max is not None else spec.max), "subtype": subtype}


def _rna_property(rna):
    got = {"type": rna.type}
    if rna.type == "ENUM":
        got.update(default=rna.default, items=[(i.identifier, i.name) for i in rna.enum_items])
    elif rna.type == "FLOAT":
        got.update(default=list(rna.default_array) if rna.is_array else rna.default, subtype=rna.subtype)
        if not rna.is_array:
            got.update(hard=(rna.hard_min, rna.hard_max), soft=(rna.soft_min, rna.soft_max))
    elif rna.type == "BOOLEAN":
        got["default"] = rna.default
    return got


def _approx(d):
    return {k: (pytest.approx(v, rel=1e-6) if k in ("default", "hard", "soft") and not isinstance(v, str) else v)
            for k, v in d.items()}


def test_every_solve_option_is_one_panel_property_made_from_its_spec(ext):
    """The panel's solve options are the specs: one property of Scene.effector_retarget per option, named after it,
    whose label, description, default, limits, subtype and enum items are the spec's (float32 defaults to 1e-6)."""
    import bpy

    specs = ext_module("core.solver.options").SolveOptions.specs()
    rna = bpy.types.Scene.bl_rna.properties["effector_retarget"].fixed_type.properties
    for name, spec in specs.items():
        prop = rna[name]
        assert prop.name == spec.label, name
        assert prop.description.lower().startswith(spec.help.lower()), name
        assert _approx(_rna_property(prop)) == _expected_property(spec), name
    assert "0 = the scene's frame rate" in rna["fps"].description
    assert rna["limits"].fixed_type.identifier == "ER_JointLimits"


def test_the_panels_options_are_the_specs_values(ext):
    """Left alone, the panel gives SolveOptions' defaults (the scene's rate for the frame rate, up not set); every
    field reaches the solver; a changed bound of the limit table reaches it in degrees; Reset puts the paper back."""
    import bpy

    opt_mod = ext_module("core.solver.options")
    props = ext_module("addon.retarget.props")
    s = bpy.context.scene.effector_retarget
    got = props.options_from_settings(s).to_mapping()
    ref = opt_mod.SolveOptions(fps=bpy.context.scene.render.fps / bpy.context.scene.render.fps_base).to_mapping()
    assert got.keys() == ref.keys()
    for name in ref:
        assert got[name] == (pytest.approx(ref[name], abs=1e-4) if name == "limits" else pytest.approx(ref[name])), name
    s.fps, s.error_bound, s.max_reprojection_px, s.align, s.up, s.ik_every_frame = 50.0, 0.02, 8.0, "keep", \
        (0.0, 1.0, 0.0), True
    opts = props.options_from_settings(s)
    assert (opts.fps, opts.error_bound, opts.max_reprojection_px, opts.align, opts.up, opts.ik_every_frame) == (
        50.0, pytest.approx(0.02), 8.0, "keep", (0.0, 1.0, 0.0), True)
    assert props.options_from_settings(s, fps=24.0).fps == 24.0           # an operator's own Frame Rate wins
    s.limits.left_arm_theta2_max = math.radians(60.0)
    opts = props.options_from_settings(s)
    assert opts.limits.table[0, 1, 1] == pytest.approx(60.0, abs=1e-4)
    bpy.ops.er.reset_limits()
    assert math.degrees(s.limits.left_arm_theta2_max) == pytest.approx(90.0)
    kin = ext_module("core.solver.kinematics")
    np.testing.assert_allclose(kin.JointLimits.from_dict(props.limits_degrees(s.limits)).table,
                               kin.JointLimits.paper().table, atol=1e-4)


def _batch_option_flags():
    parser = ext_module("addon.cli").build_parser()
    retarget = parser._subparsers._group_actions[0].choices["retarget"]
    return {a.dest: a.option_strings for a in retarget._actions}


def test_every_spec_has_one_field_and_one_flag_in_each_command_line(ext):
    """One option, one place: every spec is one panel field drawn once (in the Options panel, or the one OWN_PLACE
    names), one flag of the batch and one of ``python -m core solve``, all named after it."""
    import bpy

    specs = ext_module("core.solver.options").SolveOptions.specs()
    panels = ext_module("addon.retarget.panels")
    s = bpy.context.scene.effector_retarget
    drawn, bounds = {}, set()
    for cls in panels.CLASSES:
        if issubclass(cls, bpy.types.Panel):
            log = {"props": [], "ops": [], "lists": []}
            cls.draw(type("P", (), {"layout": _Layout(log)})(), bpy.context)
            for data, prop in log["props"]:
                if data == s and prop in specs:
                    drawn.setdefault(prop, []).append(cls.__name__)
                if data == s.limits:                         # the limits option is its table's fields
                    drawn.setdefault("limits", []).append(cls.__name__) if not bounds else None
                    bounds.add(prop)
    assert drawn == {n: [panels.OWN_PLACE.get(n, "VIEW3D_PT_er_options")] for n in specs}
    assert bounds == {p.identifier for p in s.limits.bl_rna.properties if p.identifier not in ("rna_type", "name")}
    core_solve = ext_module("core.cli").build_parser()._subparsers._group_actions[0].choices["solve"]
    core_flags = {a.dest: a.option_strings for a in core_solve._actions}
    batch = _batch_option_flags()
    for name in specs:
        flag = "--" + name.replace("_", "-")
        assert batch[name] == core_flags[name] == [flag], name
    assert [d for d, f in batch.items() if f == ["--no-scale"]] == ["no_scale"]


def test_no_addon_module_restates_an_option():
    """The add-on declares no property of a solve option by hand: no ``*Property(...)`` annotation named after an
    option and no property call labelled with an option's label (they come from option_property)."""
    import ast

    specs = ext_module("core.solver.options").SolveOptions.specs()
    labels = {s.label for s in specs.values()}
    bad = []
    for path in sorted((ROOT / "addon").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and node.target.id in specs \
                    and isinstance(node.value, ast.Call) and getattr(node.value.func, "id", "").endswith("Property"):
                bad.append(f"{path.name}:{node.lineno}: {node.target.id} declared by hand")
            if isinstance(node, ast.Call) and getattr(node.func, "id", "").endswith("Property"):
                for kw in node.keywords:
                    if kw.arg == "name" and isinstance(kw.value, ast.Constant) and kw.value.value in labels:
                        bad.append(f"{path.name}:{node.lineno}: a property labelled {kw.value.value!r}")
    assert bad == []


def test_a_new_spec_gets_its_field_its_flags_and_its_value_without_another_edit(ext):
    """Adding an option is adding its spec: the same generators give a new spec a registered panel property with its
    label and range, a flag in the command line that parses back through option_argv, and its plain value."""
    import argparse
    import dataclasses

    import bpy

    opt_mod = ext_module("core.solver.options")
    props = ext_module("addon.retarget.props")
    cli_options = ext_module("core.cli.options")
    fake = opt_mod.OptionSpec("float", "Smoothing Window", "seconds of the fake smoother", 0.25, unit="s", min=0.0,
                              max=2.0, soft_max=1.0, name="smooth_window")
    specs = dict(opt_mod.SolveOptions.specs(), smooth_window=fake)
    group = type("ER_FakeOptions", (bpy.types.PropertyGroup,), {
        "__annotations__": {n: props.option_property(sp) for n, sp in specs.items() if sp.kind != "limits"}})
    bpy.utils.register_class(group)
    try:
        bpy.types.Scene.er_fake = bpy.props.PointerProperty(type=group)
        rna = group.bl_rna.properties["smooth_window"]
        assert rna.name == "Smoothing Window" and _approx(_rna_property(rna)) == _expected_property(fake)
        bpy.context.scene.er_fake.smooth_window = 0.5
        assert props.option_value(bpy.context.scene.er_fake, fake) == 0.5
        del bpy.types.Scene.er_fake
    finally:
        bpy.utils.unregister_class(group)
    p = argparse.ArgumentParser()
    cli_options.add_option_arguments(p, specs)
    args = p.parse_args(["--smooth-window", "0.5"])
    assert cli_options.option_values(args, specs) == {"smooth_window": 0.5}
    assert cli_options.option_argv(args, specs) == ["--smooth-window", "0.5"]
    assert dataclasses.replace(fake, name="x").range_text() in p.format_help().replace("\n", " ")


class _Layout:
    """Stands in for UILayout in draw(): records every property and operator a panel draws."""

    def __init__(self, log):
        self.log = log

    def __getattr__(self, name):
        if name in ("row", "column", "box", "split", "grid_flow", "column_flow"):
            return lambda *a, **k: _Layout(self.log)
        if name == "panel":
            return lambda *a, **k: (_Layout(self.log), _Layout(self.log))
        if name == "prop":
            return lambda data, prop, **k: self.log["props"].append((data, prop))
        if name == "prop_search":
            return lambda data, prop, sdata, sprop, **k: self.log["props"].extend([(data, prop), (sdata, sprop)])
        if name == "operator":
            return lambda idname, **k: self.log["ops"].append(idname)
        if name == "template_list":
            return lambda lst, lid, data, prop, adata, aprop, **k: self.log["props"].extend(
                [(data, prop), (adata, aprop)]) or self.log["lists"].append(lst)
        return lambda *a, **k: None

    def __setattr__(self, name, value):
        object.__setattr__(self, name, value)


def test_sidebar_draws_existing_properties_and_operators(ext):
    import bpy

    panels = ext_module("addon.retarget.panels")
    ob = basic_rig()
    bpy.context.scene.effector_retarget.armature = ob
    bpy.ops.er.detect_mapping()
    bpy.context.scene.effector_retarget.result.valid = True
    log = {"props": [], "ops": [], "lists": []}
    for cls in panels.CLASSES:
        if issubclass(cls, bpy.types.Panel):
            assert cls.bl_category == "Retarget" and cls.bl_space_type == "VIEW_3D"
            fake = type("P", (), {"layout": _Layout(log)})()
            cls.draw(fake, bpy.context)
    for data, prop in log["props"]:
        assert prop in data.bl_rna.properties, f"panel draws a missing property {prop}"
    for idname in log["ops"]:
        mod, name = idname.split(".")
        assert name in dir(getattr(bpy.ops, mod)), f"panel draws a missing operator {idname}"
    assert {"er.retarget", "er.detect_mapping", "er.load_mapping", "er.save_mapping", "er.import_capture"} <= set(
        log["ops"])
    assert log["lists"] == ["ER_UL_bone_map"]
    # every mapping row is edited with a search over the armature's bones
    row_log = {"props": [], "ops": [], "lists": []}
    item = ob.effector_retarget.mapping[0]
    panels.ER_UL_bone_map.draw_item(None, bpy.context, _Layout(row_log), ob.effector_retarget, item, 0, None, "", 0)
    assert (ob.data, "bones") in row_log["props"] and (item, "bone") in row_log["props"]


def test_detect_save_load_mapping(ext, tmp_path):
    import bpy

    bonemap = ext_module("addon.retarget.bonemap")
    ob = basic_rig()
    bpy.context.scene.effector_retarget.armature = ob
    assert bpy.ops.er.detect_mapping() == {"FINISHED"}
    s = ob.effector_retarget
    assert s.preset == "effector_retarget" and s.confidence == pytest.approx(1.0)
    got = {it.role: it.bone for it in s.mapping}
    assert [it.role for it in s.mapping] == list(bonemap.ALL_ROLES)
    assert {r: b for r, b in got.items() if b} == bonemap.PRESETS["effector_retarget"]
    path = tmp_path / "map.json"
    assert bpy.ops.er.save_mapping(filepath=str(path)) == {"FINISHED"}
    assert bonemap.load_mapping(path) == bonemap.PRESETS["effector_retarget"]
    # edit one row by hand, then loading the file puts it back
    s.mapping[2].bone = "LeftForearm"
    bpy.ops.er.load_mapping(filepath=str(path))
    assert {it.role: it.bone for it in s.mapping if it.bone} == bonemap.PRESETS["effector_retarget"]
    # a file naming bones this rig does not have is refused, naming them, and the mapping stays
    bad = dict(bonemap.PRESETS["effector_retarget"], LeftHand="mixamorig:LeftHand")
    bonemap.save_mapping(bad, tmp_path / "bad.json")
    before = [(it.role, it.bone) for it in s.mapping]
    with pytest.raises(RuntimeError, match="mixamorig:LeftHand"):
        bpy.ops.er.load_mapping(filepath=str(tmp_path / "bad.json"))
    assert [(it.role, it.bone) for it in s.mapping] == before


def test_retarget_without_capture_names_what_to_set(ext):
    import bpy

    ob = basic_rig()
    bpy.context.scene.effector_retarget.armature = ob
    before = scene_state([ob.name])
    with pytest.raises(RuntimeError, match=r"a capture needs Calibration and 2-D Tracks \(or 3-D Tracks\)"):
        bpy.ops.er.retarget()
    bpy.context.scene.effector_retarget.tracks3d_path = "/nonexistent/take.trc"
    with pytest.raises(RuntimeError, match="/nonexistent/take.trc: no such file or folder"):
        bpy.ops.er.retarget()
    assert scene_state([ob.name]) == before


def test_retarget_with_missing_bones_names_them(ext, tmp_path):
    import bpy

    ob = basic_rig()
    s = bpy.context.scene.effector_retarget
    s.armature = ob
    s.tracks3d_path = str(write_tracks3d_csv(tmp_path / "take.csv", synthetic_motion()))
    bpy.ops.er.detect_mapping()
    ob.effector_retarget.mapping[3].bone = ""          # LeftForearm
    ob.effector_retarget.mapping[4].bone = "NoSuchBone"  # LeftHand
    before = scene_state([ob.name])
    with pytest.raises(RuntimeError, match=r"LeftForearm.*NoSuchBone|NoSuchBone.*LeftForearm"):
        bpy.ops.er.retarget()
    assert scene_state([ob.name]) == before


def test_failing_retarget_changes_nothing(ext, tmp_path, monkeypatch):
    import bpy

    ob = basic_rig()
    s = bpy.context.scene.effector_retarget
    s.armature = ob
    s.tracks3d_path = str(write_tracks3d_csv(tmp_path / "take.csv", synthetic_motion()))
    calls = fake_stages(monkeypatch, fail_in_retarget=True)
    before = scene_state([ob.name])
    assert before[ob.name]["mapping"] == []  # auto-detection would store a mapping: not on failure
    with pytest.raises(RuntimeError, match="unexpected RuntimeError: retarget exploded half way"):
        bpy.ops.er.retarget()
    assert calls["retarget"], "the failure must come from inside retarget (after it wrote an action)"
    assert scene_state([ob.name]) == before
    assert not s.result.valid


def test_retarget_operator_real_run_summary_and_progress(ext, tmp_path, monkeypatch):
    """The Retarget button on a synthetic stereo take, nothing faked: the sidebar's figures are the ones an
    independent run of the core gives (frames, keys, drops and clamps counted by a plain loop, the solver's
    effector error), and its key deviation is what the depsgraph shows against core FK at every frame."""
    import bpy

    ob = basic_rig()
    paths = ext_module("core.sample").write_sample(tmp_path / "take", seconds=2.0, seed=4)
    s = bpy.context.scene.effector_retarget
    s.armature = ob
    s.calibration_path, s.tracks2d_path = str(paths["calibration"]), str(paths["tracks2d"])
    ops = ext_module("addon.retarget.ops")
    seen = []
    real = ops.wm_progress
    monkeypatch.setattr(ops, "wm_progress", lambda wm: real(_RecordingWM(seen) if wm is not None else None))
    assert bpy.ops.er.retarget(action_name="walk") == {"FINISHED"}
    assert ob.animation_data.action.name == "walk"
    assert ob.effector_retarget.preset == "effector_retarget"   # the detected mapping was saved on the rig
    mapping = {it.role: it.bone for it in ob.effector_retarget.mapping if it.bone}
    # the independent run: the core on the same files, for the body measured from the same rig
    meas = ext_module("addon.retarget.measure").measure_rig(ob, mapping)
    motion = core_solve(calibration=paths["calibration"], tracks2d=paths["tracks2d"], body=meas.body)
    ref = plain_counts(motion)
    r = s.result
    assert r.valid and r.armature == ob.name and r.action == "walk"
    assert (r.frames, r.keys, r.dropped, r.clamps) == (ref["frames"], ref["keys"], ref["dropped_samples"],
                                                       ref["clamped_frames"])
    assert ref["dropped_samples"] > 0 and r.frames == 120        # the sample has outliers to drop
    assert r.max_error == pytest.approx(ref["max_effector_error"], rel=1e-6)
    # the deviation the sidebar shows is the depsgraph's: the keyed rig against core FK at every frame
    dev = rig_deviation(ob, mapping, meas, motion)
    assert dev.max() < 2e-3 and r.max_deviation == pytest.approx(dev.max(), abs=2e-5)
    # the root is keyed exactly at the spline's keys
    root_keys = sorted({kp.co[0] for fc in action_fcurves(ob.animation_data.action)
                        if fc.data_path == f'pose.bones["{mapping["root"]}"].location' for kp in fc.keyframe_points})
    np.testing.assert_allclose(root_keys, motion.keyframes, atol=1e-3)
    # the window manager's progress bar: begun once, increasing to the end, ended
    assert seen[0] == ("begin", 0, 1000) and seen[-1] == ("end",) and len([e for e in seen if e[0] == "begin"]) == 1
    ups = [e[1] for e in seen if e[0] == "update"]
    assert len(ups) >= 10 and ups == sorted(ups) and ups[-1] == 1000


class _RecordingWM:
    def __init__(self, log):
        self.log = log

    def progress_begin(self, a, b):
        self.log.append(("begin", a, b))

    def progress_update(self, v):
        self.log.append(("update", v))

    def progress_end(self):
        self.log.append(("end",))


def test_progress_outermost_only_clamped_and_ended(ext):
    progress = ext_module("addon.common.progress")
    log = []
    wm = _RecordingWM(log)
    with pytest.raises(ValueError):
        with progress.wm_progress(wm) as outer:
            outer(0.25)
            with progress.wm_progress(wm) as inner:  # a nested stage shares the outer bar
                inner(0.5)
                progress.sub_range(outer, 0.5, 1.0)(2.0)  # clamped to the range's end
            outer(-1)
            raise ValueError("stage failed")
    assert log == [("begin", 0, 1000), ("update", 250), ("update", 1000), ("update", 0), ("end",)]


def test_contact_sheet_shows_the_rig_moving(ext, tmp_path):
    import bpy

    report = ext_module("addon.retarget.report")
    fc = ext_module("addon.common.anim")
    ob = basic_rig()
    for o in list(bpy.data.objects):  # the stand-in mesh path: no skinned mesh
        if o.type == "MESH":
            bpy.data.objects.remove(o)
    act = fc.ActionWriter(ob, "wave")
    pb = ob.pose.bones["LeftUpperArm"]
    pb.rotation_mode = "XYZ"
    frames = np.arange(1, 25)
    ang = np.stack([np.linspace(0, 1.2, 24), np.zeros(24), np.linspace(0, 1.2, 24)], axis=1)
    fc.key_vector(act, 'pose.bones["LeftUpperArm"].rotation_euler', frames, ang)
    fc.key_vector(act, 'pose.bones["Root"].location', frames,
                  np.stack([np.linspace(0, 0.6, 24), np.zeros(24), np.zeros(24)], 1))
    n_before = {c: len(getattr(bpy.data, c)) for c in ("objects", "meshes", "cameras", "images")}
    engine = bpy.context.scene.render.engine
    out = report.render_contact_sheet(bpy.context.scene, ob, tmp_path / "sheet.png", count=3, columns=3,
                                      tile=(120, 160))
    assert out.is_file()
    assert {c: len(getattr(bpy.data, c)) for c in n_before} == n_before
    assert bpy.context.scene.render.engine == engine
    img = bpy.data.images.load(str(out))
    try:
        assert tuple(img.size) == (360, 160)
        px = np.empty(360 * 160 * 4, np.float32)
        img.pixels.foreach_get(px)
    finally:
        bpy.data.images.remove(img)
    px = px.reshape(160, 360, 4)[..., :3]
    tiles = [px[:, i * 120:(i + 1) * 120] for i in range(3)]
    bg = np.median(px.reshape(-1, 3), axis=0)
    fg = [np.abs(t - bg).sum(-1) > 0.15 for t in tiles]
    assert all(f.sum() > 100 for f in fg), "every tile shows the rig"
    assert (fg[0] ^ fg[2]).sum() > 50, "the rig moves between the first and the last frame"
