# SPDX-License-Identifier: GPL-3.0-or-later
"""The panel's words for an error: every option a core message names (``{opt:name}``) becomes its field's label.

The core names options in its messages as ``{opt:<name>}`` (core.errors.option_ref) and each front end words them:
the command line as flags (core.cli.common.message), the panel here, as the label (RNA name) of the field that holds
the option. Each feature declares which field holds which option (register_fields, at registration); the labels are
read from the properties themselves, so a renamed field renames the message too.
"""

from __future__ import annotations

from ...core.errors import InputError, default_option_word

_FIELDS: dict = {}
"""option (or load_capture input) name -> (settings group below Scene.effector_retarget or None, property), or a
plain-words string where the panel has no single field (a camera row). Filled by register_fields."""


def register_fields(group: str | None, fields: dict) -> None:
    """Declare which property of Scene.effector_retarget (``group`` None) or of its pointer ``group`` (e.g.
    "capture_setup") holds each option: ``{option name: property name, or (None, plain words)}``."""
    for name, prop in fields.items():
        _FIELDS[name] = prop[1] if isinstance(prop, tuple) else (group, prop)


def unregister_fields(names) -> None:
    """Forget the fields of ``names`` (a feature's unregister)."""
    for name in names:
        _FIELDS.pop(name, None)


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


def option_label(name: str) -> str | None:
    """The panel's words for option ``name``: its field's label (or the plain words declared), None when no field
    holds it."""
    where = _FIELDS.get(name)
    if isinstance(where, str) or where is None:
        return where
    return field_label(*where)


def panel_message(err: BaseException) -> str:
    """What the sidebar reports for ``err``: a core InputError with every option it names worded as its field's
    label (an option without a field keeps the core's "option <name>"); when the error is about an option
    (``err.option``) its text does not name, the field is added ("(panel field: Label)"). Any other error as it is.
    """
    if not isinstance(err, InputError):
        return str(err)
    text = err.text(lambda name: option_label(name) or default_option_word(name))
    label = option_label(err.option) if err.option else None
    if label and err.option not in err.options:
        text += f" (panel field: {label})"
    return text
