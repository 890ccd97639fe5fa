# SPDX-License-Identifier: GPL-3.0-or-later
"""Bulk linear/constant keys for object-level channels (empties, custom properties); actions via addon.anim."""

from __future__ import annotations

import bpy
import numpy as np


def _enum_value(prop: str, item: str) -> int:
    return bpy.types.Keyframe.bl_rna.properties[prop].enum_items[item].value


def new_action(id_block, name: str):
    """A new action assigned to ``id_block``: an addon.anim.ActionWriter (``.action``, ``.fcurve()``,
    ``.discard()``), which handles the legacy, slotted (4.4/4.5) and 5.x action APIs."""
    from .anim import ActionWriter

    return ActionWriter(id_block, name)


def write_keys(fcurve, frames: np.ndarray, values: np.ndarray, interpolation: str = "LINEAR") -> int:
    """Replace the keys of ``fcurve`` by ``(frames[i], values[i])`` in one bulk write; NaN values are skipped.

    Parameters
    ----------
    frames : array, shape (n,), frame numbers
    values : array, shape (n,)
    interpolation : Keyframe interpolation identifier ('LINEAR', 'CONSTANT', 'BEZIER')

    Returns
    -------
    int, the number of keys written
    """
    f = np.asarray(frames, dtype=np.float64).ravel()
    v = np.asarray(values, dtype=np.float64).ravel()
    ok = np.isfinite(v) & np.isfinite(f)
    f, v = f[ok], v[ok]
    kp = fcurve.keyframe_points
    if len(kp):
        kp.clear()
    n = int(f.size)
    if n == 0:
        return 0
    kp.add(n)
    co = np.empty(2 * n, dtype=np.float32)
    co[0::2] = f
    co[1::2] = v
    kp.foreach_set("co", co)
    kp.foreach_set("handle_left", co)
    kp.foreach_set("handle_right", co)
    kp.foreach_set("interpolation", np.full(n, _enum_value("interpolation", interpolation), dtype=np.int32))
    vector = np.full(n, _enum_value("handle_left_type", "VECTOR"), dtype=np.int32)
    kp.foreach_set("handle_left_type", vector)
    kp.foreach_set("handle_right_type", vector)
    fcurve.update()
    return n


def key_vector(writer, data_path: str, frames: np.ndarray, values: np.ndarray, interpolation: str = "LINEAR",
               group: str = "Channels") -> int:
    """Key every component of a vector property (``values`` shape (n, k)) through ``writer`` (new_action) in
    bulk; returns the keys written."""
    vals = np.asarray(values, dtype=np.float64)
    if vals.ndim == 1:
        vals = vals[:, None]
    return sum(write_keys(writer.fcurve(data_path, i, group), frames, vals[:, i], interpolation)
               for i in range(vals.shape[1]))
