# SPDX-License-Identifier: GPL-3.0-or-later
"""The bone mapping of an armature object: detected from its bones, checked against them, saved with it."""

from __future__ import annotations

from ...core.errors import RetargetError
from . import bonemap


class MappingError(RetargetError):
    """A bone mapping that cannot be used on this armature; the message lists every role and bone to fix."""


def rig_bones(armature_obj) -> tuple[dict, dict]:
    """``({bone: parent or None}, {bone: rest head (x, y, z)})`` of an armature object, names only."""
    bones = armature_obj.data.bones
    return ({b.name: (b.parent.name if b.parent else None) for b in bones},
            {b.name: tuple(b.head_local) for b in bones})


def detect(armature_obj):
    """bonemap.detect_mapping on the armature's bones (hierarchy and rest heads)."""
    parents, heads = rig_bones(armature_obj)
    return bonemap.detect_mapping(parents, heads)


def check_mapping(armature_obj, mapping: dict) -> None:
    """Raise MappingError naming every role and bone to fix (validate_mapping against the armature)."""
    parents, _ = rig_bones(armature_obj)
    problems = bonemap.validate_mapping(mapping, parents)
    if problems:
        raise MappingError(f"bone mapping of '{armature_obj.name}' cannot be used: " + "; ".join(problems)
                           + " (fix it in Retarget > Bone Mapping or run Detect)")


def resolve_mapping(armature_obj, mapping: dict | None = None, *, report=print) -> tuple[dict, str, object]:
    """The mapping to use: ``mapping`` if given, else the one saved on the armature, else auto-detection.

    Returns ``(mapping, preset, detection)`` (detection None unless auto-detection ran; nothing is stored
    here); raises MappingError when the mapping is incomplete or wrong for this rig.
    """
    preset = "custom"
    det = None
    settings = getattr(armature_obj, "effector_retarget", None)
    if mapping is None and settings is not None and any(it.bone for it in settings.mapping):
        mapping = mapping_dict(armature_obj)
        preset = settings.preset or "custom"
    if mapping is None:
        det = detect(armature_obj)
        if det.missing:
            raise MappingError(f"could not find bones for {', '.join(det.missing)} in '{armature_obj.name}' "
                               f"(best guess: {det.preset}); map them by hand or load a mapping file")
        mapping, preset = dict(det.mapping), det.preset
        report(f"'{armature_obj.name}': detected the {det.preset} bone mapping (confidence {det.confidence:.2f})")
    check_mapping(armature_obj, mapping)
    return mapping, preset, det


def store_detection(armature_obj, det) -> None:
    """Save an auto-detected mapping on the armature (Object.effector_retarget), when registered."""
    if getattr(armature_obj, "override_library", None) is not None:
        return  # a library override's collection properties cannot grow: the mapping is detected again next time
    if det is not None and getattr(armature_obj, "effector_retarget", None) is not None:
        store_mapping(armature_obj, det.mapping, bonemap.ALL_ROLES, det.preset, det.confidence)


def mapping_dict(obj) -> dict:
    """The armature object's stored mapping as ``{role: bone}`` (roles with no bone left out)."""
    return {it.role: it.bone for it in obj.effector_retarget.mapping if it.bone}


def store_mapping(obj, mapping: dict, roles=None, preset: str = "", confidence: float = 0.0) -> None:
    """Write ``{role: bone}`` to the armature, one row per role (``roles`` order, missing roles with no bone)."""
    s = obj.effector_retarget
    s.mapping.clear()
    order = list(roles) if roles else []
    order += [r for r in mapping if r not in order]
    for role in order:
        it = s.mapping.add()
        it.role = role
        it.bone = mapping.get(role) or ""
    s.preset = preset or ""
    s.confidence = max(0.0, min(1.0, float(confidence or 0.0)))
    s.active_index = 0
