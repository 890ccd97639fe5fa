# SPDX-License-Identifier: GPL-3.0-or-later
"""A new action on an object and bulk keys on its F-curves, on every Blender 4.2+ action API (feature-detected).

* 4.2/4.3: legacy actions, ``action.fcurves.new(data_path, index=, action_group=)``.
* 4.4/4.5: slotted actions; a slot is made and assigned, the first F-curve comes from
  ``Action.fcurve_ensure_for_datablock`` (which builds layer, strip and channel bag), the channel bag from
  ``bpy_extras.anim_utils.action_get_channelbag_for_slot``; groups through the channel bag.
* 5.0+: ``action.fcurves``/``action.groups`` are gone; ``anim_utils.action_ensure_channelbag_for_slot`` and
  ``channelbag.fcurves.new(..., group_name=)``.
Nothing here compares version numbers: each branch looks the API up first (docs/blender_notes.md). Keys are
written in bulk (``keyframe_points.add`` + ``foreach_set``): Bezier keys with explicit handles (the retarget),
linear or constant keys (the imported empties and diagnostics).
"""

from __future__ import annotations

import bpy
import numpy as np

try:
    from bpy_extras import anim_utils
except ImportError:  # pragma: no cover - bpy_extras ships with every Blender
    anim_utils = None


def keyframe_enum(prop: str, item: str) -> int:
    """The integer value of a Keyframe enum item (``interpolation``, ``handle_left_type``...), read from RNA."""
    return bpy.types.Keyframe.bl_rna.properties[prop].enum_items[item].value


def _params(type_name: str, func: str) -> set:
    """Parameter names of ``bpy.types.<type_name>.<func>`` (empty when either does not exist)."""
    rna_type = getattr(bpy.types, type_name, None)
    f = None if rna_type is None else rna_type.bl_rna.functions.get(func)
    return set() if f is None else {p.identifier for p in f.parameters}


def has_slots() -> bool:
    return "slots" in bpy.types.Action.bl_rna.properties


class ActionWriter:
    """Creates one new action on ``obj`` and its F-curves; :meth:`discard` undoes everything it did.

    The object's previous action (if any) is not modified. When unassigning it would leave it with no users
    (Blender drops such data on save), its fake user is set so that it survives; ``protected_previous`` says so.
    """

    def __init__(self, obj, name: str):
        self.obj = obj
        ad = obj.animation_data
        self._had_animdata = ad is not None
        self._prev_action = ad.action if ad is not None else None
        self._prev_slot = getattr(ad, "action_slot", None) if ad is not None else None
        self._prev_fake = self._prev_action.use_fake_user if self._prev_action is not None else None
        self.protected_previous = False
        self.action = bpy.data.actions.new(name)
        self.slot = None
        self._channelbag = None
        self._groups: dict = {}
        try:
            if not has_slots() and "id_root" in bpy.types.Action.bl_rna.properties:
                self.action.id_root = "OBJECT"
            if self._prev_action is not None and self._prev_action.users <= 1 and not self._prev_fake:
                self._prev_action.use_fake_user = True
                self.protected_previous = True
            ad = obj.animation_data or obj.animation_data_create()
            if has_slots():
                kw = {"name": obj.name}
                if "id_type" in _params("ActionSlots", "new"):
                    kw["id_type"] = "OBJECT"
                self.slot = self.action.slots.new(**kw)
                ad.action = self.action
                if ad.action_slot != self.slot:
                    ad.action_slot = self.slot
            else:
                ad.action = self.action
        except Exception:
            self.discard()
            raise

    # -- F-curves ---------------------------------------------------------------------------------
    def _bag(self, data_path: str, index: int):
        """The channel bag of our slot (4.4+), created on first use; None on legacy actions."""
        if self._channelbag is not None or self.slot is None:
            return self._channelbag
        if anim_utils is not None and hasattr(anim_utils, "action_ensure_channelbag_for_slot"):
            self._channelbag = anim_utils.action_ensure_channelbag_for_slot(self.action, self.slot)
        else:  # 4.4/4.5: the first F-curve builds layer, strip and channel bag for the assigned slot
            self.action.fcurve_ensure_for_datablock(self.obj, data_path, index=index)
            self._channelbag = anim_utils.action_get_channelbag_for_slot(self.action, self.slot)
        return self._channelbag

    def _group(self, container, name: str):
        grp = self._groups.get(name)
        if grp is None:
            grp = container.groups.get(name) or container.groups.new(name)
            self._groups[name] = grp
        return grp

    def fcurve(self, data_path: str, index: int, group: str):
        """A new F-curve for ``data_path[index]`` in channel group ``group``."""
        bag = self._bag(data_path, index)
        if bag is None:  # legacy action
            return self.action.fcurves.new(data_path, index=index, action_group=group)
        fc = bag.fcurves.find(data_path, index=index)
        if fc is None:
            if "group_name" in _params("ActionChannelbagFCurves", "new"):
                return bag.fcurves.new(data_path, index=index, group_name=group)
            fc = bag.fcurves.new(data_path, index=index)
        if fc.group is None or fc.group.name != group:
            fc.group = self._group(bag, group)
        return fc

    # -- failure ----------------------------------------------------------------------------------
    def discard(self) -> None:
        """Remove the action and restore the object's animation data and the previous action's fake user."""
        obj = self.obj
        ad = obj.animation_data
        if ad is not None:
            if not self._had_animdata:
                obj.animation_data_clear()
            else:
                ad.action = self._prev_action
                if self._prev_slot is not None and hasattr(ad, "action_slot"):
                    try:
                        ad.action_slot = self._prev_slot
                    except (TypeError, RuntimeError, ReferenceError):
                        pass
        if self.protected_previous and self._prev_action is not None:
            self._prev_action.use_fake_user = self._prev_fake
        if self.action is not None and self.action.name in bpy.data.actions:
            bpy.data.actions.remove(self.action)
        self.action = None


def write_bezier(fcurve, times: np.ndarray, values: np.ndarray, left: np.ndarray, right: np.ndarray,
                 handle_type: str = "FREE") -> int:
    """Bulk-write Bezier keys with explicit handles into an empty F-curve.

    Parameters
    ----------
    times, values : arrays, shape (n,), frames and channel values
    left, right : arrays, shape (n, 2), handle points (frame, value)
    handle_type : 'FREE' or 'ALIGNED' (both survive ``fcurve.update()``; AUTO types would be recomputed)

    Returns
    -------
    int, keys written
    """
    n = len(times)
    kp = fcurve.keyframe_points
    kp.add(n)
    co = np.stack([np.asarray(times, np.float64), np.asarray(values, np.float64)], axis=-1)
    kp.foreach_set("co", co.astype(np.float32).ravel())
    kp.foreach_set("handle_left", np.asarray(left, np.float32).ravel())
    kp.foreach_set("handle_right", np.asarray(right, np.float32).ravel())
    kp.foreach_set("interpolation", np.full(n, keyframe_enum("interpolation", "BEZIER"), np.int32))
    ht = np.full(n, keyframe_enum("handle_left_type", handle_type), np.int32)
    kp.foreach_set("handle_left_type", ht)
    kp.foreach_set("handle_right_type", np.full(n, keyframe_enum("handle_right_type", handle_type), np.int32))
    fcurve.update()
    return n


def write_constant(fcurve, time: float, value: float) -> int:
    """One key holding ``value`` (constant interpolation): a channel kept at its rest value."""
    kp = fcurve.keyframe_points
    kp.add(1)
    kp.foreach_set("co", np.array([time, value], np.float32))
    kp.foreach_set("interpolation", np.array([keyframe_enum("interpolation", "CONSTANT")], np.int32))
    fcurve.update()
    return 1


def evaluate(fcurve, frames: np.ndarray) -> np.ndarray:
    """``fcurve.evaluate`` at each frame, shape (n,)."""
    ev = fcurve.evaluate
    return np.fromiter((ev(f) for f in np.asarray(frames, dtype=np.float64).tolist()), np.float64, len(frames))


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
    kp.foreach_set("interpolation", np.full(n, keyframe_enum("interpolation", interpolation), dtype=np.int32))
    vector = np.full(n, keyframe_enum("handle_left_type", "VECTOR"), dtype=np.int32)
    kp.foreach_set("handle_left_type", vector)
    kp.foreach_set("handle_right_type", vector)
    fcurve.update()
    return n


def key_vector(writer: ActionWriter, data_path: str, frames: np.ndarray, values: np.ndarray,
               interpolation: str = "LINEAR", group: str = "Channels") -> int:
    """Key every component of a vector property (``values`` shape (n, k)) through ``writer`` in bulk; returns
    the keys written."""
    vals = np.asarray(values, dtype=np.float64)
    if vals.ndim == 1:
        vals = vals[:, None]
    return sum(write_keys(writer.fcurve(data_path, i, group), frames, vals[:, i], interpolation)
               for i in range(vals.shape[1]))
