# SPDX-License-Identifier: GPL-3.0-or-later
"""Bone mapping as data: rig-family presets, a name matcher with hierarchy checks, and the mapping file (bpy-free).

A mapping says which bone of a character rig plays each *role* the retarget needs. Everything here
works on plain data -- ``{bone: parent}`` and optional rest head positions -- so it runs and is
tested without Blender (tests/test_bonemap.py). The joint a role stands for is the bone's HEAD:
shoulder = upper arm head, elbow = forearm head, wrist = hand head, hip = thigh head, knee = shin
head, ankle = foot head (addon/measure.py). Rigify splits its DEF limb bones in two
(``DEF-upper_arm.L`` + ``DEF-upper_arm.L.001``): map the first one; the segment's end is measured at
the next role's head, so the split does not matter.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path

from ...core.errors import FormatError

ROLES = (
    "root", "head",
    "LeftUpperArm", "LeftForearm", "LeftHand",
    "RightUpperArm", "RightForearm", "RightHand",
    "LeftThigh", "LeftShin", "LeftFoot",
    "RightThigh", "RightShin", "RightFoot",
)
"""Roles every mapping must fill. ``root`` is the bone whose location moves the whole character."""

OPTIONAL_ROLES = ("HeadEnd",)
"""Roles a mapping may fill: ``HeadEnd`` is a bone whose head marks the top of the head."""

ALL_ROLES = ROLES + OPTIONAL_ROLES

CHAINS = (
    ("LeftUpperArm", "LeftForearm", "LeftHand"),
    ("RightUpperArm", "RightForearm", "RightHand"),
    ("LeftThigh", "LeftShin", "LeftFoot"),
    ("RightThigh", "RightShin", "RightFoot"),
)
"""Limb chains: each bone must lie below the previous one in the hierarchy (not necessarily its child)."""

FILE_FORMAT = "effector_retarget.bonemap"
FILE_VERSION = 1


def _sided(left: tuple, right: tuple) -> dict:
    """Role table of the 12 limb roles from (upperarm, forearm, hand, thigh, shin, foot) bone names."""
    parts = ("UpperArm", "Forearm", "Hand", "Thigh", "Shin", "Foot")
    out = {}
    for side, names in (("Left", left), ("Right", right)):
        for part, bone in zip(parts, names):
            out[side + part] = bone
    return out


def _lr(fmt: str, *parts: str) -> tuple[tuple, tuple]:
    return tuple(fmt.format(p, s="L") for p in parts), tuple(fmt.format(p, s="R") for p in parts)


_RIGIFY_PARTS = ("upper_arm", "forearm", "hand", "thigh", "shin", "foot")

PRESETS: dict[str, dict[str, str]] = {
    # The sample rig sample_rigs/basic_model.blend: the paper's model, one bone per role.
    "effector_retarget": {"root": "Root", "head": "Head",
                          **{r: r for r in ROLES if r not in ("root", "head")}},
    # Rigify's generated rig: the FK controls the animator keys; "torso" carries the body.
    "rigify_fk": {"root": "torso", "head": "head", **_sided(*_lr("{}_fk.{s}", *_RIGIFY_PARTS))},
    # Rigify's generated rig: the deform bones (first segment of each split limb bone).
    "rigify_def": {"root": "DEF-spine", "head": "DEF-spine.006", **_sided(*_lr("DEF-{}.{s}", *_RIGIFY_PARTS))},
    # Rigify's human metarig (bpy.ops.object.armature_human_metarig_add).
    "rigify_metarig": {"root": "spine", "head": "spine.006", **_sided(*_lr("{}.{s}", *_RIGIFY_PARTS))},
    # Mixamo (names without their "mixamorig:" / "mixamorig1:" namespace, see PRESET_PREFIX).
    "mixamo": {"root": "Hips", "head": "Head", "HeadEnd": "HeadTop_End",
               **_sided(("LeftArm", "LeftForeArm", "LeftHand", "LeftUpLeg", "LeftLeg", "LeftFoot"),
                        ("RightArm", "RightForeArm", "RightHand", "RightUpLeg", "RightLeg", "RightFoot"))},
}

PRESET_ORDER = ("effector_retarget", "rigify_fk", "rigify_def", "rigify_metarig", "mixamo")
"""Which preset wins when several match a rig completely (Rigify's FK controls before its DEF bones)."""

PRESET_PREFIX = {"mixamo": re.compile(r"^(?:[A-Za-z0-9_ ]*[:|]|mixamorig\d*_)?$")}
"""Name prefixes a preset accepts in front of its table names (Mixamo's namespace: ``mixamorig:``,
``mixamorig1:``, none, or ``mixamorig_`` after an exporter replaced the colon)."""


@dataclass(frozen=True)
class PoseSwitch:
    """A rig family's mode switch: a float custom property on pose bones that must be at least ``minimum`` for
    keys on the family's controls to move the rig. It applies when a mapped limb bone (upper arm, forearm,
    thigh or shin role) ends with one of ``bone_suffixes``; ``message`` takes ``{bones}``, the switches that
    are below the minimum."""

    prop: str
    minimum: float
    bone_suffixes: tuple
    message: str


PRESET_SWITCHES = {
    "rigify_fk": PoseSwitch(
        "IK_FK", 0.5, ("_fk.L", "_fk.R"),
        "Rigify limbs are in IK mode (IK_FK < 0.5 on {bones}): the keys on the FK controls will not move the rig "
        "until you set IK_FK to 1 (FK) on those bones"),
}
"""Mode switches of the presets' rig families (preset -> PoseSwitch): Rigify's limbs follow their FK controls
only with IK_FK = 1, so a rig left in IK mode is warned about (switch_warnings)."""

SWITCH_PROPS = tuple(sorted({sw.prop for sw in PRESET_SWITCHES.values()}))
"""The pose-bone custom properties switch_warnings reads."""


def switch_warnings(mapping: dict, values: dict) -> list:
    """Warnings for the rig-family switches that keep the mapped bones' keys from moving the rig.

    Parameters
    ----------
    mapping : dict of str -> str
        role -> bone.
    values : dict of str -> dict of str -> float
        Pose bone -> {switch property (SWITCH_PROPS): value} for the bones that have one.

    Returns
    -------
    list of str, one warning per switch whose family's controls are mapped and that is below its minimum
    (naming those bones, sorted).
    """
    keyed = [mapping.get(c[i]) or "" for c in CHAINS for i in (0, 1)]
    out = []
    for sw in PRESET_SWITCHES.values():
        if not any(b.endswith(sw.bone_suffixes) for b in keyed):
            continue
        low = sorted(b for b, props in values.items() if sw.prop in props and props[sw.prop] < sw.minimum)
        if low:
            out.append(sw.message.format(bones=", ".join(low)))
    return out


@dataclass
class Detection:
    """The result of matching a rig's bones to the roles.

    Attributes
    ----------
    preset : str
        The preset that matched (a key of PRESETS) or ``"generic"`` for the name matcher.
    mapping : dict of str -> str
        role -> bone name, for the roles that were found (HeadEnd only when found).
    missing : list of str
        Required roles (ROLES) with no bone.
    confidence : float
        1.0 for a complete preset match with a valid hierarchy; less for the generic matcher
        (0.8 x the found fraction) and halved again when the hierarchy check reports problems.
    problems : list of str
        What validate_mapping found wrong with ``mapping``.
    """

    preset: str
    mapping: dict
    missing: list
    confidence: float
    problems: list = field(default_factory=list)

    @property
    def complete(self) -> bool:
        return not self.missing and not self.problems


# -- hierarchy helpers ---------------------------------------------------------------------------

def _ancestors(bone: str, bones: dict) -> list:
    out, seen = [], {bone}
    p = bones.get(bone)
    while p is not None and p not in seen:
        out.append(p)
        seen.add(p)
        p = bones.get(p)
    return out


def _is_below(child: str, parent: str, bones: dict) -> bool:
    return parent in _ancestors(child, bones)


def validate_mapping(mapping: dict, bones: dict) -> list:
    """Problems of a mapping against a rig, each naming the role and the bone; empty when it is usable.

    Parameters
    ----------
    mapping : dict of str -> str
        role -> bone name.
    bones : dict of str -> str or None
        Every bone of the rig -> its parent's name (None for a root bone).

    Returns
    -------
    list of str
        Unknown roles, required roles without a bone, bones the rig does not have, one bone used for
        two roles, limb chains out of hierarchy order (a forearm that is not below its upper arm ...),
        and a HeadEnd that is not below the head.
    """
    problems = []
    for role in mapping:
        if role not in ALL_ROLES:
            problems.append(f"unknown role '{role}' (bone '{mapping[role]}'); roles are {', '.join(ALL_ROLES)}")
    for role in ROLES:
        if not mapping.get(role):
            problems.append(f"role '{role}' has no bone")
    for role in ALL_ROLES:
        bone = mapping.get(role)
        if bone and bone not in bones:
            problems.append(f"role '{role}': bone '{bone}' is not in the armature")
    used: dict = {}
    for role in ALL_ROLES:
        bone = mapping.get(role)
        if bone:
            if bone in used:
                problems.append(f"bone '{bone}' is mapped to both '{used[bone]}' and '{role}'")
            used.setdefault(bone, role)
    pairs = [(c[i], c[i + 1]) for c in CHAINS for i in range(2)] + [("head", "HeadEnd")]
    for upper, lower in pairs:
        bu, bl = mapping.get(upper), mapping.get(lower)
        if bu in bones and bl in bones and bu != bl and not _is_below(bl, bu, bones):
            problems.append(f"role '{lower}': bone '{bl}' is not below '{upper}' bone '{bu}' in the hierarchy")
    return problems


# -- presets -------------------------------------------------------------------------------------

def _resolve_preset(name: str, bones: dict) -> dict:
    """role -> bone for one preset on this rig, trying the prefixes the preset accepts."""
    table = PRESETS[name]
    pattern = PRESET_PREFIX.get(name)
    if pattern is None:
        return {r: b for r, b in table.items() if b in bones}
    best: dict = {}
    anchor = table["root"]
    prefixes = {b[: -len(anchor)] for b in bones if b.endswith(anchor)} | {""}
    for prefix in sorted(prefixes):
        if not pattern.match(prefix):
            continue
        found = {r: prefix + b for r, b in table.items() if prefix + b in bones}
        if len(found) > len(best):
            best = found
    return best


def preset_mapping(name: str, bones: dict) -> Detection:
    """Apply one preset (a key of PRESETS) to a rig; the Detection says what is missing or wrong."""
    if name not in PRESETS:
        raise KeyError(f"unknown bone-mapping preset '{name}'; presets are {', '.join(PRESET_ORDER)}")
    mapping = _resolve_preset(name, bones)
    return _detection(name, mapping, bones, 1.0)


def _detection(preset: str, mapping: dict, bones: dict, weight: float) -> Detection:
    missing = [r for r in ROLES if r not in mapping]
    problems = validate_mapping(mapping, bones)
    conf = weight * (len(ROLES) - len(missing)) / len(ROLES)
    if [p for p in problems if "has no bone" not in p]:
        conf *= 0.5
    return Detection(preset, dict(mapping), missing, round(conf, 4), problems)


# -- the generic name matcher --------------------------------------------------------------------

_SIDE = {"l": "Left", "left": "Left", "lf": "Left", "lft": "Left",
         "r": "Right", "right": "Right", "rt": "Right", "rgt": "Right"}
_NOISE = {"def", "org", "bip", "biped", "valve", "mixamorig", "j", "c", "cc", "base", "jnt", "joint",
          "bn", "b", "bone", "deform", "fk", "sk", "skel", "char", "character", "armature", "rig", "ctrl",
          "control"}
_REJECT = {"ik", "mch", "tweak", "parent", "pole", "target", "twist", "roll", "socket", "helper", "offset",
           "ref", "wgt", "widget", "null", "nub", "end", "tip", "vis", "share", "rot", "pivot", "master",
           "prop", "snap", "tgt", "aim", "lock", "guide", "corrective", "pv"}
# canonical part key -> (part, rank); lower rank = stronger evidence.
_SYNONYMS = {
    "upperarm": ("UpperArm", 0), "uparm": ("UpperArm", 0), "arm": ("UpperArm", 1), "humerus": ("UpperArm", 1),
    "forearm": ("Forearm", 0), "lowerarm": ("Forearm", 0), "loarm": ("Forearm", 0), "elbow": ("Forearm", 1),
    "hand": ("Hand", 0), "wrist": ("Hand", 1),
    "thigh": ("Thigh", 0), "upleg": ("Thigh", 0), "upperleg": ("Thigh", 0), "femur": ("Thigh", 1),
    "hip": ("Thigh", 2),
    "shin": ("Shin", 0), "calf": ("Shin", 0), "lowerleg": ("Shin", 0), "loleg": ("Shin", 0),
    "leg": ("Shin", 1), "knee": ("Shin", 1), "shank": ("Shin", 1), "tibia": ("Shin", 1),
    "foot": ("Foot", 0), "ankle": ("Foot", 1),
}
_SIDELESS = {
    "head": ("head", 0), "skull": ("head", 1), "cranium": ("head", 1),
    "hips": ("root", 0), "pelvis": ("root", 0), "hip": ("root", 1), "torso": ("root", 1),
    "cog": ("root", 2), "centerofgravity": ("root", 2), "root": ("root", 3), "center": ("root", 3),
    "centre": ("root", 3),
    "headtop": ("HeadEnd", 0), "headtopend": ("HeadEnd", 0), "headend": ("HeadEnd", 0),
    "headnub": ("HeadEnd", 1), "headtip": ("HeadEnd", 1),
}
_TOKEN = re.compile(r"[A-Z]+(?![a-z])|[A-Z]?[a-z]+|\d+")


@dataclass(frozen=True)
class Canonical:
    """What a bone name says: side ("Left", "Right" or None), body part key, segment index, noise count."""

    side: str | None
    key: str
    index: int
    noise: int


def canonical_name(name: str) -> Canonical:
    """Canonicalise a bone name: drop namespaces and rig prefixes, find the side marker and the part.

    ``"mixamorig:LeftForeArm"`` -> (Left, "forearm", 0); ``"DEF-upper_arm.L.001"`` -> (Left, "upperarm", 1);
    ``"Bip01 L UpperArm"`` -> (Left, "upperarm", 0); ``"calf_r"`` -> (Right, "calf", 0);
    ``"HeadTop_End"`` -> (None, "headtopend", 0). Tokens such as ik/twist/pole/MCH make the key empty
    (the bone is not a candidate for any role).
    """
    base = re.split(r"[:|]", name)[-1]
    tokens = []
    for chunk in re.split(r"[\s_.\-]+", base):
        tokens += [t.lower() for t in _TOKEN.findall(chunk)]
    index = 0
    if len(tokens) > 1 and tokens[-1].isdigit():
        index = int(tokens.pop())
    sides = {_SIDE[t] for t in tokens if t in _SIDE}
    side = sides.pop() if len(sides) == 1 else None
    raw = [t for t in tokens if t not in _SIDE]
    kept = [t for t in raw if t not in _NOISE and not t.isdigit()]
    key = "".join(kept)
    if key not in _SIDELESS and any(t in _REJECT for t in kept):
        key = ""
    return Canonical(side, key, index, len(raw) - len(kept))


def _side_from_rest(name: str, rest_heads: dict | None) -> str | None:
    if not rest_heads or name not in rest_heads:
        return None
    x = float(rest_heads[name][0])
    return "Left" if x > 1e-6 else "Right" if x < -1e-6 else None


def _candidates(bones: dict, rest_heads: dict | None) -> dict:
    """role -> list of (score tuple, bone), best first."""
    cands: dict = {r: [] for r in ALL_ROLES}
    for bone in bones:
        c = canonical_name(bone)
        if not c.key:
            continue
        if c.key in _SIDELESS and c.side is None:
            role, rank = _SIDELESS[c.key]
        elif c.key in _SYNONYMS:
            part, rank = _SYNONYMS[c.key]
            side = c.side or _side_from_rest(bone, rest_heads)
            if side is None:
                continue
            if c.side is None:
                rank += 1  # side only from the rest position: weaker evidence
            role = side + part
        else:
            continue
        cands[role].append(((rank, c.index, c.noise, len(bone), bone), bone))
    for role in cands:
        cands[role].sort()
    return cands


def _best_chain(chain: tuple, cands: dict, bones: dict) -> dict:
    """The best-scoring (upper, middle, end) choice whose bones lie in hierarchy order."""
    lists = [cands[r][:8] for r in chain]
    best, best_score = {}, None
    for a in lists[0] or [None]:
        for b in lists[1] or [None]:
            for c in lists[2] or [None]:
                picked = [x for x in (a, b, c) if x is not None]
                names = [x[1] for x in picked]
                if len(set(names)) != len(names):
                    continue
                ok = all(_is_below(names[i + 1], names[i], bones) for i in range(len(names) - 1))
                score = (-len(picked), not ok, sum(x[0][0] for x in picked), [x[0] for x in picked])
                if best_score is None or score < best_score:
                    best_score = score
                    best = {r: x[1] for r, x in zip(chain, (a, b, c)) if x is not None}
    return best


def _fill_from_path(chain: tuple, found: dict, bones: dict) -> None:
    """Structural fallback: a missing middle bone is taken from the hierarchy between its neighbours."""
    up, mid, end = chain
    if mid in found or up not in found or end not in found:
        return
    path = []
    p = bones.get(found[end])
    while p is not None and p != found[up]:
        path.append(p)
        p = bones.get(p)
    if p == found[up] and path:
        found[mid] = path[(len(path) - 1) // 2 + (len(path) - 1) % 2]  # the middle (upper one on a tie)


def generic_mapping(bones: dict, rest_heads: dict | None = None) -> Detection:
    """Match roles by canonical names and synonyms, then check and complete the limb chains.

    Per limb, the candidates (best synonym rank, then no segment index, fewer prefix tokens, shorter
    name) are combined so that the three bones lie in hierarchy order; a missing middle bone is taken
    from the hierarchy between the two ends; with no root-like name, the root is the lowest common
    ancestor of the two thighs.

    Parameters
    ----------
    bones : dict of str -> str or None
        bone -> parent.
    rest_heads : dict of str -> (x, y, z), optional
        Rest head positions in armature space. A bone name with no side marker is taken as Left when
        its head has x > 0 (the character's left is +X in Blender's convention), Right when x < 0.
    """
    cands = _candidates(bones, rest_heads)
    found: dict = {}
    for chain in CHAINS:
        found.update(_best_chain(chain, cands, bones))
        _fill_from_path(chain, found, bones)
    thighs = [found[r] for r in ("LeftThigh", "RightThigh") if r in found]
    roots = sorted(cands["root"], key=lambda x: (x[0][0], -sum(_is_below(t, x[1], bones) for t in thighs), x[0]))
    if roots:
        found["root"] = roots[0][1]
    elif len(thighs) == 2:  # structural fallback: the lowest common ancestor of the thighs
        up = _ancestors(thighs[1], bones)
        common = [a for a in _ancestors(thighs[0], bones) if a in up]
        if common:
            found["root"] = common[0]
    heads = cands["head"]
    if heads:
        found["head"] = heads[0][1]
        ends = sorted(cands["HeadEnd"], key=lambda x: (not _is_below(x[1], found["head"], bones), x[0]))
        if ends:
            found["HeadEnd"] = ends[0][1]
    return _detection("generic", found, bones, 0.8)


def detect_mapping(bones: dict, rest_heads: dict | None = None) -> Detection:
    """Find the bone for every role: a complete preset first (PRESET_ORDER), else the generic matcher.

    Parameters
    ----------
    bones : dict of str -> str or None
        Every bone of the armature -> its parent's name (None for a root bone).
    rest_heads : dict of str -> (x, y, z), optional
        Rest head positions (armature space), used to tell left from right when names do not.

    Returns
    -------
    Detection
        The preset that matched completely with a valid hierarchy; otherwise whichever of the best
        partial preset and the generic matcher finds more roles (generic on a tie).
    """
    partial = []
    for name in PRESET_ORDER:
        d = preset_mapping(name, bones)
        if d.complete:
            return d
        partial.append(d)
    generic = generic_mapping(bones, rest_heads)
    best = max(partial, key=lambda d: (d.confidence, -PRESET_ORDER.index(d.preset)))
    return best if best.confidence > generic.confidence else generic


# -- the mapping file ----------------------------------------------------------------------------

def mapping_to_json(mapping: dict, preset: str = "custom") -> str:
    """The mapping file's text: ``{"format", "version", "preset", "bones": {role: bone}}``, roles in order."""
    for role, bone in mapping.items():
        if role not in ALL_ROLES:
            raise ValueError(f"unknown role '{role}' (bone '{bone}')")
        if not isinstance(bone, str) or not bone:
            raise ValueError(f"role '{role}': the bone name must be a non-empty string, got {bone!r}")
    ordered = {r: mapping[r] for r in ALL_ROLES if r in mapping}
    doc = {"format": FILE_FORMAT, "version": FILE_VERSION, "preset": preset, "bones": ordered}
    return json.dumps(doc, indent=2) + "\n"


def mapping_from_json(text: str, path: str | None = None) -> dict:
    """Parse a mapping file's text; errors are FormatError naming ``path`` and the key at fault.

    Returns
    -------
    dict of str -> str
        role -> bone. Required roles may be absent (validate_mapping reports them against a rig).
    """
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise FormatError(f"not valid JSON: {e.msg}", path=path, where=f"line {e.lineno}") from None
    except RecursionError:
        raise FormatError("not usable JSON: nested too deeply", path=path) from None
    if not isinstance(doc, dict):
        raise FormatError("a bone mapping must be a JSON object", path=path)
    if doc.get("format") != FILE_FORMAT:
        raise FormatError(f"key 'format' must be \"{FILE_FORMAT}\", got {doc.get('format')!r}", path=path,
                          where="format")
    if doc.get("version") != FILE_VERSION:
        raise FormatError(f"key 'version' must be {FILE_VERSION}, got {doc.get('version')!r}", path=path,
                          where="version")
    bones = doc.get("bones")
    if not isinstance(bones, dict):
        raise FormatError("key 'bones' must be an object {role: bone name}", path=path, where="bones")
    out = {}
    for role, bone in bones.items():
        if role not in ALL_ROLES:
            raise FormatError(f"unknown role '{role}'; roles are {', '.join(ALL_ROLES)}", path=path,
                              where=f"bones.{role}")
        if not isinstance(bone, str) or not bone:
            raise FormatError(f"the bone name must be a non-empty string, got {bone!r}", path=path,
                              where=f"bones.{role}")
        out[role] = bone
    return out


def save_mapping(mapping: dict, path: str | Path, preset: str = "custom") -> None:
    """Write a mapping file (UTF-8 JSON)."""
    Path(path).write_text(mapping_to_json(mapping, preset), encoding="utf-8")


def load_mapping(path: str | Path) -> dict:
    """Read a mapping file; FormatError names the file (and the key) when it cannot be used."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as e:
        raise FormatError(f"cannot read: {e.strerror}", path=str(p)) from None
    except UnicodeDecodeError as e:
        raise FormatError(f"not UTF-8 text (byte {e.start})", path=str(p)) from None
    return mapping_from_json(text, path=str(p))
