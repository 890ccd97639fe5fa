# SPDX-License-Identifier: GPL-3.0-or-later
"""The panel's words for the core's errors (addon.common.messages.panel_message, used by every operator): the
option an error names becomes its panel field's label, read from the property itself; without one the
command-line flags of the core's messages become the Capture Setup fields' labels."""

from __future__ import annotations

import pytest

from blender_env import ext_module


def _error(message, option=None, **kw):
    e = ext_module("core.errors").InputError(message, **kw)
    if option is not None:
        e.option = option  # what core.errors.InputError(..., option=) sets
    return e


def _label(prop, group=None):
    import bpy

    rna = bpy.types.Scene.bl_rna.properties["effector_retarget"].fixed_type
    if group:
        rna = rna.properties[group].fixed_type
    return rna.properties[prop].name


def test_an_errors_option_becomes_its_fields_label(ext):
    pm = ext_module("addon.common.messages").panel_message
    assert _label("error_bound") == "Keyframe Error Bound"
    assert pm(_error("the bound must be between 0.0005 and 0.5 m, got 2", option="error_bound")) == (
        "the bound must be between 0.0005 and 0.5 m, got 2 (panel field: Keyframe Error Bound)")
    # the flag, when the text still names it, is replaced in place; the file and place stay in front
    assert pm(_error("too small: raise --reach-tolerance", option="reach_tolerance", path="/t.csv",
                     where="line 3")) == "/t.csv, line 3: too small: raise Reach Tolerance"
    # an option the panel has no field for: the text as it is (apart from the flags the panel knows)
    assert pm(_error("above 15 px", option="max_reprojection_px")) == "above 15 px"


def test_without_an_option_the_flags_become_the_capture_setup_labels(ext):
    pm = ext_module("addon.common.messages").panel_message
    msg = pm(_error("no board: check --cols/--rows, --square-mm and --legacy; pass at least one --camera NAME PATH",
                    path="/b.avi"))
    assert msg == (f"/b.avi: no board: check {_label('board_cols', 'capture_setup')}/"
                   f"{_label('board_rows', 'capture_setup')}, {_label('square_mm', 'capture_setup')} and "
                   f"{_label('legacy', 'capture_setup')}; pass at least one a camera row")
    assert msg.startswith("/b.avi: no board: check Columns/Rows, Square (mm) and Legacy Layout")
    plain = _error("nothing to reword", where="camera 'a'")
    assert pm(plain) == str(plain) == "camera 'a': nothing to reword"
    mapping_error = ext_module("addon.retarget.mapping").MappingError("role 'root' has no bone")
    assert pm(mapping_error) == "role 'root' has no bone"


def test_operators_report_in_the_panels_words(ext, monkeypatch):
    """Through an operator (run_guarded): a core error naming an option reaches the user with the field's label."""
    import bpy

    from er_helpers import basic_rig

    take = ext_module("addon.retarget.take")

    def refuse(*a, **k):
        raise _error("must be in [0, 2], got 3", option="reach_tolerance")

    monkeypatch.setattr(take, "retarget_take", refuse)
    bpy.context.scene.effector_retarget.armature = basic_rig()
    with pytest.raises(RuntimeError, match=r"must be in \[0, 2\], got 3 \(panel field: Reach Tolerance\)"):
        bpy.ops.er.retarget()
