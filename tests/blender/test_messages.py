# SPDX-License-Identifier: GPL-3.0-or-later
"""The panel's words for the core's errors (addon.common.messages.panel_message, used by every operator): each option
a message names (``{opt:name}``) becomes the label of the field that holds it, read from the property itself, for
every solve option, load_capture input and Capture Setup option; the command line words the same error as flags."""

from __future__ import annotations

import pytest

from blender_env import ext_module


def _error(message, **kw):
    return ext_module("core.errors").InputError(message, **kw)


def _ref(name):
    return ext_module("core.errors").option_ref(name)


def _label(prop, group=None):
    import bpy

    rna = bpy.types.Scene.bl_rna.properties["effector_retarget"].fixed_type
    if group:
        rna = rna.properties[group].fixed_type
    return rna.properties[prop].name


def test_every_option_is_worded_with_its_fields_label(ext):
    """Every solve option (its field is named after it), every load_capture input and every Capture Setup option
    the core may name: the panel says the field's label, the command line the flag."""
    pm = ext_module("addon.common.messages").panel_message
    flag_message = ext_module("core.cli.common").message
    retarget = ext_module("addon.retarget.props").OPTION_FIELDS
    setup = ext_module("addon.capture_setup.props").OPTION_FIELDS
    specs = ext_module("core.solver.options").SolveOptions.specs()
    assert set(specs) <= set(retarget) and {"calibration", "tracks2d", "tracks3d", "bodyparts"} <= set(retarget)
    fields = [(n, None, p) for n, p in retarget.items()] + [(n, "capture_setup", p) for n, p in setup.items()
                                                             if isinstance(p, str)]
    for name, group, prop in fields:
        e = _error(f"raise {_ref(name)} a little", path="/t.csv")
        assert pm(e) == f"/t.csv: raise {_label(prop, group)} a little", name
        assert flag_message(e) == f"/t.csv: raise --{name.replace('_', '-')} a little", name
    assert pm(_error(f"add {_ref('camera')}")) == "add a camera row"
    assert _label("error_bound") == specs["error_bound"].label == "Error Bound"


def test_the_option_an_error_is_about_is_named_when_its_text_does_not(ext):
    pm = ext_module("addon.common.messages").panel_message
    assert pm(_error("the bound must be between 0.0005 and 0.5 m, got 2", option="error_bound")) == (
        "the bound must be between 0.0005 and 0.5 m, got 2 (panel field: Error Bound)")
    # named in the text: worded in place, nothing added; the file and place stay in front
    assert pm(_error(f"too small: raise {_ref('reach_tolerance')}", path="/t.csv", where="line 3")) == (
        "/t.csv, line 3: too small: raise Reach Tolerance")
    # a name no field holds keeps the core's words
    assert pm(_error(f"set {_ref('no_such_option')}")) == "set option no_such_option"
    plain = _error("nothing to reword", where="camera 'a'")
    assert pm(plain) == str(plain) == "camera 'a': nothing to reword"
    mapping_error = ext_module("addon.retarget.mapping").MappingError("role 'root' has no bone")
    assert pm(mapping_error) == "role 'root' has no bone"


def test_the_board_diagnoses_say_the_capture_setup_fields(ext):
    """core/capture/boards.py names the board options; in Blender they read as the Capture Setup labels."""
    pm = ext_module("addon.common.messages").panel_message
    boards = ext_module("core.capture.boards")
    with pytest.raises(ext_module("core.errors").InputError) as e:
        boards.Board("charuco", 7, 5, 0.04, 0.05)
    assert pm(e.value).startswith(f"ChArUco {_label('marker_mm', 'capture_setup')} must be positive")
    assert ext_module("core.cli.common").message(e.value).startswith("ChArUco --marker-mm must be positive")
    with pytest.raises(ext_module("core.errors").InputError) as e:
        boards.Board("chessboard", 1, 6, 0.025)
    assert pm(e.value).startswith("board Columns (inner corners) must be")


def test_operators_report_in_the_panels_words(ext, monkeypatch):
    """Through an operator (run_guarded): a core error naming an option reaches the user with the field's label."""
    import bpy

    from er_helpers import basic_rig

    take = ext_module("addon.retarget.take")

    def refuse(*a, **k):
        raise _error(f"{_ref('reach_tolerance')} must be in [0, 2], got 3")

    monkeypatch.setattr(take, "retarget_take", refuse)
    bpy.context.scene.effector_retarget.armature = basic_rig()
    with pytest.raises(RuntimeError, match=r"Reach Tolerance must be in \[0, 2\], got 3"):
        bpy.ops.er.retarget()
