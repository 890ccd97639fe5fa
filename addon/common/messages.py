# SPDX-License-Identifier: GPL-3.0-or-later
"""The panel's words for an error: the one place where a core message naming a command-line option is reworded."""

from __future__ import annotations

import copy

# The core's messages name command-line flags; in the sidebar the same settings are fields of
# Scene.effector_retarget. flag -> (path of the settings group below Scene.effector_retarget, property), or
# (None, plain words) where the panel has no single field. Applied in this order (longest flag first where
# one is the start of another). The labels are read from the properties themselves (their RNA names).
FLAG_FIELDS = (
    ("--cols", ("capture_setup", "board_cols")), ("--rows", ("capture_setup", "board_rows")),
    ("--square-mm", ("capture_setup", "square_mm")), ("--marker-mm", ("capture_setup", "marker_mm")),
    ("--dictionary", ("capture_setup", "board_dictionary")), ("--legacy", ("capture_setup", "legacy")),
    ("--camera NAME PATH", (None, "a camera row")), ("--camera", (None, "a camera row")),
)


def field_label(group: str | None, prop: str) -> str | None:
    """The label (RNA name) of property ``prop`` of Scene.effector_retarget (``group`` = "" or None) or of its
    pointer ``group`` (e.g. "capture_setup"); None when the extension is not registered or has no such field."""
    try:
        import bpy

        rna = bpy.types.Scene.bl_rna.properties["effector_retarget"].fixed_type
        if group:
            rna = rna.properties[group].fixed_type
        return rna.properties[prop].name
    except (ImportError, KeyError, AttributeError):
        return None


def _flag(option: str) -> str:
    return "--" + option.replace("_", "-")


def panel_message(err: BaseException) -> str:
    """What the sidebar reports for ``err``: its text with the command-line words replaced by the panel's.

    When the error names the option it is about (``err.option``, a field name of core.solver.pipeline.SolveOptions,
    which is also the name of the Scene.effector_retarget property), the option's flag in the text is replaced
    by the panel field's label, or the label is added when the text has no flag. Otherwise the flags of
    FLAG_FIELDS are replaced by their fields' labels. Errors without a ``message`` (not core InputErrors) are
    reported as they are.
    """
    message = getattr(err, "message", None)
    if not isinstance(message, str):
        return str(err)
    option = getattr(err, "option", None)
    label = field_label(None, option) if isinstance(option, str) and option else None
    if label is not None:
        flag = _flag(option)
        text = message.replace(flag, label) if flag in message else f"{message} (panel field: {label})"
    else:
        text = message
        for flag, (group, prop) in FLAG_FIELDS:
            if flag in text:
                words = prop if group is None else field_label(group, prop)
                if words:
                    text = text.replace(flag, words)
    if text == message:
        return str(err)
    worded = copy.copy(err)
    worded.message = text
    return str(worded)
