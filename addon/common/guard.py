# SPDX-License-Identifier: GPL-3.0-or-later
"""The operators' error path (Rigify's): a user error reported in the panel's words, a bug with its traceback."""

from __future__ import annotations

import traceback

import bpy

from ...core.errors import RetargetError
from .messages import panel_message

DOMAIN_ERRORS = (RetargetError,)
"""Exception types whose message is meant for the user (reported as it is, no traceback): the core's and the
add-on's typed errors (core.errors.RetargetError and its subclasses, e.g. InputError, the add-on's RigError,
MappingError and the retarget's RetargetError)."""


def run_guarded(op, context, work):
    """Run ``work() -> set`` for operator ``op``: a domain error is reported in the panel's words
    (messages.panel_message), an unexpected one with a traceback on the console; the mode and the current frame
    are restored either way."""
    obj = context.view_layer.objects.active
    mode = obj.mode if obj is not None else None
    frame = context.scene.frame_current
    try:
        return work()
    except DOMAIN_ERRORS as e:
        op.report({"ERROR"}, panel_message(e))
        return {"CANCELLED"}
    except Exception as e:  # not a user error: keep the traceback for the bug report
        traceback.print_exc()
        op.report({"ERROR"}, f"unexpected {type(e).__name__}: {e} (traceback in the system console)")
        return {"CANCELLED"}
    finally:
        try:
            cur = context.view_layer.objects.active
            if obj is not None and cur is not None and cur.name == obj.name and mode and cur.mode != mode:
                bpy.ops.object.mode_set(mode=mode)
        except (RuntimeError, ReferenceError):
            pass
        if context.scene.frame_current != frame:
            context.scene.frame_set(frame)
