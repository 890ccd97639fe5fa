# SPDX-License-Identifier: GPL-3.0-or-later
"""OpenPose JSON folders (one per camera, one file per frame) -> Tracks2D, picking the actor among people."""

from __future__ import annotations

import itertools
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from ..cameras import Camera
from ..data import Tracks2D
from ..errors import FormatError, InputError
from ..fileio import MAX_PIXELS, canonical, check_magnitude, load_json


@dataclass(frozen=True)
class Layout:
    """Where the five effectors sit in an OpenPose keypoint layout.

    Attributes
    ----------
    name : str
    n_keypoints : int
    head : tuple of int
        One index (a head keypoint) or several (nose, eyes, ears: the Head is their mean).
    hands, feet : tuple of int
        (left wrist, right wrist), (left ankle, right ankle).
    face : tuple of int
        Nose, eyes and ears (the Head when ``head="face"`` is asked for).
    """

    name: str
    n_keypoints: int
    head: tuple
    hands: tuple
    feet: tuple
    face: tuple


LAYOUTS = {
    "BODY_25B": Layout("BODY_25B", 25, head=(18,), hands=(9, 10), feet=(15, 16), face=(0, 1, 2, 3, 4)),
    "BODY_25": Layout("BODY_25", 25, head=(0, 15, 16, 17, 18), hands=(7, 4), feet=(14, 11),
                      face=(0, 15, 16, 17, 18)),
    "COCO": Layout("COCO", 18, head=(0, 14, 15, 16, 17), hands=(7, 4), feet=(13, 10), face=(0, 14, 15, 16, 17)),
}
"""The accepted layouts. BODY_25B: 0 Nose 1-2 eyes 3-4 ears 5-6 shoulders 7-8 elbows 9 LWrist 10 RWrist
11-12 hips 13-14 knees 15 LAnkle 16 RAnkle 17 Neck 18 Head 19-24 feet. BODY_25: 0 Nose 1 Neck 2-4 right arm
(4 RWrist) 5-7 left arm (7 LWrist) 8 MidHip 9-11 right leg (11 RAnkle) 12-14 left leg (14 LAnkle)
15 REye 16 LEye 17 REar 18 LEar 19-24 feet. COCO: as BODY_25 without MidHip and feet: 8-10 right leg
(10 RAnkle), 11-13 left leg (13 LAnkle), 14 REye 15 LEye 16 REar 17 LEar."""

TAU = 0.2
"""Cap of a keypoint's reprojection error, in units of the person's image size (bounding-box diagonal)."""
MISSING = 0.5 * TAU
"""Cost of a keypoint a candidate does not have (so that more keypoints in agreement win)."""
PRIOR_WEIGHT = 0.1
"""Weight of the temporal / prominence prior against the multi-view cost."""
MAX_COMBOS = 256
"""At most this many combinations of candidates are scored per frame (the least likely are pruned)."""


# --------------------------------------------------------------------------------------------- files
_NUMBER = re.compile(r"(\d+)(?!.*\d)")


def frame_number(path: str | Path) -> int:
    """The frame number of an OpenPose file: the last run of digits in its name without ``.json``.

    ``cam01.0042.json`` -> 42, ``000000000042_keypoints.json`` -> 42.
    """
    m = _NUMBER.search(Path(path).name[: -len(".json")] if str(path).lower().endswith(".json") else Path(path).name)
    if not m:
        raise FormatError("no frame number in the file name (expected e.g. cam01.0042.json or "
                          "000000000042_keypoints.json)", path=str(path))
    return int(m.group(1))


def _frame_files(folder: Path) -> dict[int, Path]:
    if not folder.is_dir():
        raise FormatError("not a folder of OpenPose JSON files", path=str(folder))
    files = sorted(p for p in folder.iterdir() if p.suffix.lower() == ".json" and p.is_file())
    if not files:
        raise FormatError("no .json files in this folder", path=str(folder))
    out: dict[int, Path] = {}
    for p in files:
        n = frame_number(p)
        if n in out:
            raise FormatError(f"frame {n} appears twice: {out[n].name} and {p.name}", path=str(folder))
        out[n] = p
    return out


def load_people(path: str | Path, n_keypoints: int | None = None) -> np.ndarray:
    """The ``pose_keypoints_2d`` of every person in one OpenPose JSON file.

    Returns
    -------
    array, shape (P, K, 3): x, y in pixels, score in [0, 1] (0 = not detected; negative -> 0, above 1 -> 1);
    P may be 0.

    Raises
    ------
    FormatError
        Not UTF-8, not JSON (or nested too deeply, NaN/Infinity), not the OpenPose structure, a
        keypoint that is not a number or not finite, a coordinate beyond +-1e6 px, keypoint counts
        that differ.
    """
    p = Path(path)
    doc = load_json(p)
    people = doc.get("people") if isinstance(doc, dict) else None
    if not isinstance(people, list):
        raise FormatError("expected an OpenPose object {\"people\": [{\"pose_keypoints_2d\": [...]}, ...]}",
                          path=str(p))
    rows = []
    for i, person in enumerate(people):
        kp = person.get("pose_keypoints_2d") if isinstance(person, dict) else None
        if not isinstance(kp, list) or len(kp) % 3 or not kp:
            raise FormatError("pose_keypoints_2d must be a list of x, y, score triples", path=str(p),
                              where=f"people[{i}]")
        if n_keypoints is not None and len(kp) != 3 * n_keypoints:
            raise FormatError(f"expected {n_keypoints} keypoints, got {len(kp) // 3}", path=str(p),
                              where=f"people[{i}]")
        try:
            if any(isinstance(x, bool) or not isinstance(x, (int, float)) for x in kp):
                raise TypeError
            a = np.array(kp, dtype=np.float64).reshape(-1, 3)
        except (TypeError, ValueError):
            raise FormatError("pose_keypoints_2d holds something that is not a number", path=str(p),
                              where=f"people[{i}]") from None
        if rows and a.shape != rows[0].shape:
            raise FormatError(f"people hold different keypoint counts ({rows[0].shape[0]} and {a.shape[0]})",
                              path=str(p), where=f"people[{i}]")
        if not np.all(np.isfinite(a)):
            raise FormatError("pose_keypoints_2d holds NaN or inf", path=str(p), where=f"people[{i}]")
        check_magnitude(a[:, :2], MAX_PIXELS, "keypoint coordinate (pixels)", p,
                        lambda j: f"people[{i}].pose_keypoints_2d[{3 * (j // 2) + j % 2}]")
        a[a[:, 2] <= 0] = 0.0
        a[:, 2] = np.minimum(a[:, 2], 1.0)  # scores are in [0, 1]; tools that write more mean "sure"
        rows.append(a)
    if not rows:
        return np.zeros((0, n_keypoints or 0, 3))
    return np.stack(rows)


# --------------------------------------------------------------------------------------------- layout
def detect_layout(people: list[np.ndarray], source: str = "") -> Layout:
    """Choose the layout from sample people (each (K, 3)).

    18 keypoints -> COCO. 25 keypoints -> BODY_25 or BODY_25B, by which layout's geometry the
    people follow: BODY_25 puts the Neck (1) at the middle of the shoulders (2, 5) and the MidHip (8)
    at the middle of the hips (9, 12); BODY_25B puts the eyes (1, 2) next to the nose (0). Each
    person with keypoints 0, 1, 2, 5, 8, 9, 12 seen votes for the smaller of the two misfits
    (distances over the person's size); the majority wins.
    """
    counts = {p.shape[0] for p in people}
    if not counts:
        raise FormatError("no person in the sampled files: cannot tell the layout; pass layout= explicitly",
                          path=source or None)
    if len(counts) > 1:
        raise FormatError(f"files hold different keypoint counts {sorted(counts)}", path=source or None)
    k = counts.pop()
    if k == 18:
        return LAYOUTS["COCO"]
    if k != 25:
        raise FormatError(f"unknown keypoint layout with {k} keypoints (accepted: BODY_25 and BODY_25B with 25, "
                          "COCO with 18)", path=source or None)
    votes = [0, 0]
    need = [0, 1, 2, 5, 8, 9, 12]
    for p in people:
        if not np.all(p[need, 2] > 0):
            continue
        xy = p[:, :2]
        size = _size(p)
        mis25 = (np.linalg.norm(xy[1] - (xy[2] + xy[5]) / 2) + np.linalg.norm(xy[8] - (xy[9] + xy[12]) / 2)) / size
        mis25b = (np.linalg.norm(xy[0] - xy[1]) + np.linalg.norm(xy[0] - xy[2])) / size
        votes[0 if mis25 < mis25b else 1] += 1
    if votes[0] == votes[1]:
        raise FormatError("cannot tell BODY_25 from BODY_25B (no person with nose, neck/eyes, shoulders and hips "
                          "seen): pass layout='BODY_25' or 'BODY_25B'", path=source or None)
    return LAYOUTS["BODY_25" if votes[0] > votes[1] else "BODY_25B"]


def effectors_from_keypoints(kp: np.ndarray, layout: Layout, head: str = "keypoint") -> tuple[np.ndarray, np.ndarray]:
    """The five effectors of people's keypoints.

    Head: the layout's head keypoint (BODY_25B: 18, the top of the head), else (BODY_25, COCO, or
    ``head="face"``) the mean of the seen ones of nose, eyes and ears with the mean of their scores;
    hands: wrists; feet: ankles.

    Parameters
    ----------
    kp : array, shape (..., K, 3)
    layout : Layout
    head : {"keypoint", "face"}

    Returns
    -------
    points : array, shape (..., 5, 2), pixels, NaN = not seen
    confidence : array, shape (..., 5), the OpenPose score, 0 = not seen
    """
    kp = np.asarray(kp, dtype=np.float64)
    shp = kp.shape[:-2]
    pts = np.full(shp + (5, 2), np.nan)
    conf = np.zeros(shp + (5,))
    if head not in ("keypoint", "face"):
        raise InputError(f"head must be 'keypoint' or 'face', got {head!r}")
    head_kp = kp[..., list(layout.head if head == "keypoint" else layout.face), :]
    seen = head_kp[..., 2] > 0
    n = seen.sum(-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        pts[..., 0, :] = np.where(n[..., None] > 0, (head_kp[..., :2] * seen[..., None]).sum(-2) / n[..., None],
                                  np.nan)
        conf[..., 0] = np.where(n > 0, np.clip((head_kp[..., 2] * seen).sum(-1) / np.maximum(n, 1), 0.0, 1.0), 0.0)
    for e, idx in enumerate(layout.hands + layout.feet, start=1):
        s = kp[..., idx, 2] > 0
        pts[..., e, :] = np.where(s[..., None], kp[..., idx, :2], np.nan)
        conf[..., e] = np.where(s, np.clip(kp[..., idx, 2], 0.0, 1.0), 0.0)
    return pts, conf


# --------------------------------------------------------------------------------------------- folders
def _folder_label(folder: Path) -> str:
    name = folder.name
    return re.sub(r"[_\-.]?json$", "", name, flags=re.IGNORECASE) or name


def _match_camera(folder: Path, names: list[str]) -> str | None:
    label = _folder_label(folder)
    for candidate in (folder.name, label):
        if candidate in names:
            return candidate
    hits = [n for n in names if canonical(n) == canonical(label)]
    if len(hits) == 1:
        return hits[0]
    num = re.findall(r"\d+", label)
    if num:
        hits = [n for n in names if re.findall(r"\d+", n) and int(re.findall(r"\d+", n)[-1]) == int(num[-1])]
        if len(hits) == 1:
            return hits[0]
    return None


def camera_folders(folders, cameras: "list[Camera] | None" = None) -> list[tuple[str, Path]]:
    """Pair each folder with a camera name.

    ``folders`` is a dict camera name -> folder (names must be calibration names when cameras are
    given), or a list of folders. A listed folder goes to the calibration camera whose name equals
    the folder name, or the folder name without a ``_json`` suffix, or equals it ignoring case and
    separators, or carries the same (last) number (``cam01_json`` -> ``cam_01``). Without cameras,
    the name is the folder name without ``_json``.

    Returns
    -------
    list of (camera name, folder), in calibration order when cameras are given.
    """
    names = None if cameras is None else [c.name for c in cameras]
    if isinstance(folders, (str, Path)):
        folders = [folders]
    pairs: list[tuple[str, Path]] = []
    if isinstance(folders, dict):
        for cam, folder in folders.items():
            if names is not None and cam not in names:
                raise InputError(f"camera {cam!r} is not in the calibration (cameras: {', '.join(names)})",
                                 path=str(folder))
            pairs.append((str(cam), Path(folder)))
    else:
        for folder in map(Path, folders):
            if names is None:
                pairs.append((_folder_label(folder), folder))
                continue
            cam = _match_camera(folder, names)
            if cam is None:
                raise InputError(f"cannot tell which calibration camera this folder is (cameras: {', '.join(names)}); "
                                 "pass a dict {camera name: folder}", path=str(folder))
            pairs.append((cam, folder))
    seen: dict[str, Path] = {}
    for cam, folder in pairs:
        if cam in seen:
            raise InputError(f"two folders for camera {cam!r}: {seen[cam]} and {folder}")
        seen[cam] = folder
    if not pairs:
        raise InputError("no OpenPose folders given")
    if names is not None:
        pairs.sort(key=lambda cf: names.index(cf[0]))
    return pairs


# --------------------------------------------------------------------------------------------- selection
def _size(kp: np.ndarray) -> float:
    """A person's image size: the diagonal of the bounding box of its seen keypoints (>= 1 px)."""
    s = kp[kp[:, 2] > 0, :2]
    if len(s) < 2:
        return 1.0
    return max(float(np.linalg.norm(s.max(0) - s.min(0))), 1.0)


def _prior(cands: np.ndarray, prev: np.ndarray | None) -> np.ndarray:
    """Per-candidate prior cost in [0, 1]: distance to the previous choice over its size (median over
    common keypoints, capped at 1), or, with no previous choice, 0.5 * (1 - prominence / best)."""
    n = len(cands)
    if prev is None:
        prom = np.array([_size(c) * c[c[:, 2] > 0, 2].sum() for c in cands])
        return 0.5 * (1.0 - prom / max(prom.max(), 1e-12))
    size = _size(prev)
    out = np.ones(n)
    for i, c in enumerate(cands):
        both = (c[:, 2] > 0) & (prev[:, 2] > 0)
        if both.any():
            d = np.linalg.norm(c[both, :2] - prev[both, :2], axis=1)
            out[i] = min(float(np.median(d)) / size, 1.0)
    return out


def _with_merges(cands: np.ndarray) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """Add the union of every pair of detections that share at most 2 keypoints (a person OpenPose
    split in two, e.g. upper and lower body); per keypoint the higher score wins."""
    out = [c for c in cands]
    src = [(i, -1) for i in range(len(cands))]
    K = cands.shape[1]
    for i, j in itertools.combinations(range(len(cands)), 2):
        a, b = cands[i], cands[j]
        sa, sb = a[:, 2] > 0, b[:, 2] > 0
        if (sa & sb).sum() <= max(2, K // 12) and sa.sum() >= 2 and sb.sum() >= 2:
            out.append(np.where((a[:, 2] >= b[:, 2])[:, None], a, b))
            src.append((i, j) if sa.sum() >= sb.sum() else (j, i))
    return np.stack(out), src


def _dlt(xn: np.ndarray, w: np.ndarray, Rt: np.ndarray) -> np.ndarray:
    """Confidence-weighted linear triangulation in normalised image coordinates.

    Parameters
    ----------
    xn : array, shape (..., V, 2), undistorted normalised coordinates
    w : array, shape (..., V), weights (0 = not seen)
    Rt : array, shape (V, 3, 4), [R | t] per view

    Returns
    -------
    array, shape (..., 3); NaN where fewer than two views have weight.
    """
    rows_x = xn[..., 0, None] * Rt[:, 2] - Rt[:, 0]
    rows_y = xn[..., 1, None] * Rt[:, 2] - Rt[:, 1]
    A = np.concatenate([rows_x, rows_y], axis=-2) * np.concatenate([w, w], axis=-1)[..., None]
    AtA = np.einsum("...ij,...ik->...jk", A, A)
    _, vec = np.linalg.eigh(AtA)
    X = vec[..., :, 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        P = X[..., :3] / X[..., 3:4]
    P[(w > 0).sum(-1) < 2] = np.nan
    return P


def _multiview_cost(combo_kp: np.ndarray, combo_xn: np.ndarray, Rt: np.ndarray, focal: np.ndarray,
                    sizes: np.ndarray) -> np.ndarray:
    """Per (combination, camera) cost: mean over keypoints of min(reprojection error / size, TAU), MISSING for
    keypoints the candidate lacks or that fewer than two views see.

    combo_kp (M, V, K, 3) pixels + score; combo_xn (M, V, K, 2) normalised; Rt (V, 3, 4); focal (V,);
    sizes (M, V). Returns (M, V).
    """
    w = combo_kp[..., 2]  # (M, V, K)
    xn = np.moveaxis(combo_xn, 2, 1)  # (M, K, V, 2)
    X = _dlt(xn, np.moveaxis(w, 2, 1), Rt)  # (M, K, 3)
    Xc = np.einsum("vij,mkj->mvki", Rt[:, :, :3], X) + Rt[None, :, None, :, 3]  # (M, V, K, 3)
    with np.errstate(divide="ignore", invalid="ignore"):
        proj = Xc[..., :2] / Xc[..., 2:3]
        err = np.linalg.norm(proj - combo_xn, axis=-1) * focal[None, :, None] / sizes[..., None]
    err = np.where((Xc[..., 2] > 0) & np.isfinite(err), np.minimum(err, TAU), TAU)
    cost = np.where((w > 0) & np.isfinite(X[:, None, :, 0]), err, MISSING)
    return cost.mean(-1)


class _Selector:
    """Chooses one detection (or a merge of two) per camera and frame; see read_openpose."""

    def __init__(self, cameras: "list[Camera] | None"):
        self.cams = cameras
        self.prev: list[np.ndarray | None] = [None] * (0 if cameras is None else len(cameras))
        if cameras is not None:
            self.Rt = np.stack([np.hstack([c.R, c.t[:, None]]) for c in cameras])
            self.focal = np.array([(c.K[0, 0] + c.K[1, 1]) / 2 for c in cameras])
        self.multi_frames = 0
        self.merges = 0

    def choose(self, people: list[np.ndarray]) -> list[tuple[np.ndarray | None, tuple[int, int]]]:
        """people: per camera an array (P, K, 3). Returns per camera (keypoints (K, 3) or None, (i, j))."""
        if len(self.prev) < len(people):
            self.prev += [None] * (len(people) - len(self.prev))
        result: list[tuple[np.ndarray | None, tuple[int, int]]] = [(None, (-1, -1))] * len(people)
        multi = any(len(p) > 1 for p in people)
        active = [v for v, p in enumerate(people) if len(p)]
        if multi:
            self.multi_frames += 1
        if not multi or self.cams is None or len(active) < 2:
            for v in active:
                i = int(np.argmin(_prior(people[v], self.prev[v]))) if len(people[v]) > 1 else 0
                result[v] = (people[v][i], (i, -1))
        else:
            result = self._choose_multiview(people, active, result)
        for v, (kp, _) in enumerate(result):
            if kp is not None:
                self.prev[v] = kp
        return result

    def _choose_multiview(self, people, active, result):
        cands, srcs, priors = {}, {}, {}
        for v in active:
            c, s = _with_merges(people[v]) if len(people[v]) > 1 else (people[v], [(0, -1)])
            cands[v], srcs[v], priors[v] = c, s, _prior(c, self.prev[v])
        keep = {v: np.argsort(priors[v], kind="stable") for v in active}
        while np.prod([len(keep[v]) for v in active]) > MAX_COMBOS:
            v = max(active, key=lambda a: len(keep[a]))
            keep[v] = keep[v][:-1]
        xn = {v: self.cams[v].undistort(cands[v][:, :, :2]) for v in active}
        combos = np.array(list(itertools.product(*[keep[v] for v in active])))  # (M, V)
        V = len(active)
        kp = np.stack([cands[active[a]][combos[:, a]] for a in range(V)], axis=1)  # (M, V, K, 3)
        x = np.stack([xn[active[a]][combos[:, a]] for a in range(V)], axis=1)
        cand_size = {v: np.array([_size(c) for c in cands[v]]) for v in active}
        sizes = np.stack([cand_size[active[a]][combos[:, a]] for a in range(V)], axis=1)  # (M, V)
        Rt = self.Rt[active]
        cost = _multiview_cost(kp, x, Rt, self.focal[active], sizes).sum(-1)
        cost = cost + PRIOR_WEIGHT * sum(priors[active[a]][combos[:, a]] for a in range(V))
        best = combos[int(np.argmin(cost))]
        for a, v in enumerate(active):
            i = int(best[a])
            src = srcs[v][i]
            if src[1] >= 0:
                self.merges += 1
            result[v] = (cands[v][i], src)
        return result


# --------------------------------------------------------------------------------------------- reader
def read_openpose(folders, cameras: "list[Camera] | None" = None, layout: str = "auto", head: str = "keypoint",
                  fps: float | None = None, progress: Callable[[float], None] | None = None) -> Tracks2D:
    """Read OpenPose JSON folders (one per camera, one ``*.json`` per frame) as Tracks2D.

    Parameters
    ----------
    folders : dict of str -> path, or list of paths
        See :func:`camera_folders` for how folders are matched to calibration cameras.
    cameras : list of Camera, optional
        The calibration. With it, the result holds every calibration camera in calibration order
        (a camera without a folder is all unseen), and the actor is chosen by multi-view agreement.
    layout : {"auto", "BODY_25B", "BODY_25", "COCO"}
        The keypoint layout; "auto" follows :func:`detect_layout` on up to 20 people per camera.
    head : {"keypoint", "face"}
        Where the Head effector is: "keypoint" = the layout's head keypoint where it has one
        (BODY_25B: 18, the top of the head), else the face; "face" = the mean of the seen nose, eyes
        and ears in every layout (nearer the head centre that core.body's Head means).
    fps : float, optional
        OpenPose files carry no frame rate; this is stored in the result.
    progress : callable(fraction), optional

    Returns
    -------
    Tracks2D
        Frame numbers from the file names (union over cameras; a missing file = not seen). Points
        in pixels, confidence = OpenPose score (score 0 = not seen). ``meta["person"]``, shape
        (C, F, 2): the index of the chosen person in each file's ``people`` (-1 = none); the second
        index is set when two detections were merged. ``meta["layout"]``.

    Notes
    -----
    When a file holds several people, one is chosen per camera and frame. With cameras, every
    combination of candidates across the cameras that hold people is triangulated keypoint by
    keypoint (confidence-weighted DLT) and scored by its reprojection error over person size (capped,
    missing keypoints cost a fixed amount), plus a small prior: the candidate's distance to the one
    chosen in the previous frame of that camera (or, at the start, its prominence: size x scores).
    Pairs of detections that share at most two keypoints are also tried merged (OpenPose sometimes
    splits one person in two). Without cameras only the prior decides. Frames where every camera
    holds at most one person take that person.
    """
    if head not in ("keypoint", "face"):
        raise InputError(f"head must be 'keypoint' or 'face', got {head!r}")
    pairs = camera_folders(folders, cameras)
    files = [_frame_files(folder) for _, folder in pairs]
    frames = np.array(sorted(set().union(*[set(f) for f in files])), dtype=np.int64)
    lay = _resolve_layout(layout, files, pairs)

    if cameras is not None:
        by_name = {c.name: c for c in cameras}
        rig = [by_name[name] for name, _ in pairs]
        out_names = [c.name for c in cameras]
    else:
        rig = None
        out_names = [name for name, _ in pairs]
    C, F = len(out_names), frames.size
    slot = [out_names.index(name) for name, _ in pairs]
    points = np.full((C, F, 5, 2), np.nan)
    conf = np.zeros((C, F, 5))
    person = np.full((C, F, 2), -1, dtype=np.int64)
    selector = _Selector(rig)
    empty = np.zeros((0, lay.n_keypoints, 3))
    chunk = 1024   # chosen keypoints are buffered and turned into effectors a chunk at a time
    buf = np.zeros((C, chunk, lay.n_keypoints, 3))
    for fi, frame in enumerate(frames.tolist()):
        people = [load_people(f[frame], lay.n_keypoints) if frame in f else empty for f in files]
        for v, (kp, src) in enumerate(selector.choose(people)):
            if kp is not None:
                buf[slot[v], fi % chunk] = kp
                person[slot[v], fi] = src
        if fi % chunk == chunk - 1 or fi == F - 1:
            lo = fi - fi % chunk
            points[:, lo:fi + 1], conf[:, lo:fi + 1] = effectors_from_keypoints(buf[:, :fi + 1 - lo], lay, head)
            buf[:] = 0.0
        if progress is not None and (fi % 100 == 0 or fi == F - 1):
            progress((fi + 1) / F)
    meta = {"format": "openpose", "layout": lay.name, "head": head, "person": person,
            "folders": {name: str(folder) for name, folder in pairs},
            "multi_person_frames": selector.multi_frames, "merged": selector.merges}
    source = str(pairs[0][1].parent) if len(pairs) > 1 else str(pairs[0][1])
    return Tracks2D(cameras=tuple(out_names), frames=frames, points=points, confidence=conf, fps=fps,
                    source=source, meta=meta)


def _resolve_layout(layout: str, files: list[dict], pairs) -> Layout:
    if layout != "auto":
        key = str(layout).upper().replace("-", "_")
        if key not in LAYOUTS:
            raise InputError(f"unknown OpenPose layout {layout!r} (accepted: auto, {', '.join(LAYOUTS)})")
        return LAYOUTS[key]
    sample = []
    for f in files:
        got = 0
        for frame in sorted(f)[:500]:
            people = load_people(f[frame])
            sample.extend(people)
            got += len(people)
            if got >= 20:
                break
    return detect_layout(sample, source=str(pairs[0][1]))


__all__ = ["LAYOUTS", "Layout", "camera_folders", "detect_layout", "effectors_from_keypoints", "frame_number",
           "load_people", "read_openpose"]
