# SPDX-License-Identifier: GPL-3.0-or-later
"""Writers of the foreign 2-D formats the registry reads, from their documented layouts (MediaPipe Pose JSON,
DeepLabCut CSV, OpenPose COCO JSON folders): the same observations as a core Tracks2D, for the core's registry tests
(tests/test_formats_registry.py) and the add-on's front-end tests (tests/blender/test_formats_wired.py)."""

from __future__ import annotations

import json

import numpy as np

EFFECTORS = ("Head", "LeftHand", "RightHand", "LeftFoot", "RightFoot")
"""core.names.EFFECTORS, written out (the order of the Tracks2D effector axis)."""
MEDIAPIPE_INDEX = {"Head": (0, 7, 8), "LeftHand": (15,), "RightHand": (16,), "LeftFoot": (27,), "RightFoot": (28,)}
"""MediaPipe Pose landmarks of each effector (nose and ears for the head; wrists; ankles)."""
DLC_PARTS = ("nose", "left_wrist", "right_wrist", "left_ankle", "right_ankle")
"""Common DeepLabCut body-part names (the reader's defaults recognise them)."""
COCO_INDEX = {"Head": (0, 14, 15, 16, 17), "LeftHand": (7,), "RightHand": (4,), "LeftFoot": (13,), "RightFoot": (10,)}
"""OpenPose COCO keypoints of each effector (nose, eyes and ears for the head; wrists; ankles)."""


def _seen(pts, conf, k, e) -> bool:
    return conf[k, e] > 0 and bool(np.isfinite(pts[k, e]).all())


def write_mediapipe_json(path, frames, pts, conf, size):
    """MediaPipe Pose: one entry per frame, 33 landmarks in normalised image coordinates, visibility.
    ``pts`` (F, 5, 2) pixels, ``conf`` (F, 5), ``size`` (width, height) of the camera."""
    w, h = size
    out = []
    for k, f in enumerate(frames):
        lms = [{"x": 0.0, "y": 0.0, "z": 0.0, "visibility": 0.0} for _ in range(33)]
        for e, name in enumerate(EFFECTORS):
            if _seen(pts, conf, k, e):
                for i in MEDIAPIPE_INDEX[name]:
                    lms[i] = {"x": pts[k, e, 0] / w, "y": pts[k, e, 1] / h, "z": 0.0, "visibility": conf[k, e]}
        out.append({"frame": int(f), "landmarks": lms})
    path.write_text(json.dumps(out))


def write_dlc_csv(path, frames, pts, conf, parts=DLC_PARTS):
    """DeepLabCut: scorer / bodyparts / coords header rows, then frame, x, y, likelihood per body part (``parts``
    in effector order)."""
    rows = ["scorer," + ",".join(["DLC_resnet50_testshuffle1_1000"] * 15),
            "bodyparts," + ",".join(p for p in parts for _ in range(3)),
            "coords," + ",".join(["x", "y", "likelihood"] * 5)]
    for k, f in enumerate(frames):
        cells = []
        for e in range(5):
            cells += [repr(float(pts[k, e, 0])), repr(float(pts[k, e, 1])), repr(float(conf[k, e]))] \
                if _seen(pts, conf, k, e) else ["", "", ""]
        rows.append(f"{int(f)}," + ",".join(cells))
    path.write_text("\n".join(rows) + "\n")


def write_openpose_coco(folder, camera, frames, pts, conf):
    """OpenPose: one ``<camera>_<frame:012d>_keypoints.json`` per frame in ``folder``, one COCO person (18
    keypoints) whose nose, eyes and ears sit at the Head effector, wrists and ankles at the hands and feet (every
    other keypoint unseen, score 0)."""
    folder.mkdir(parents=True, exist_ok=True)
    for k, f in enumerate(frames):
        kp = np.zeros((18, 3))
        for e, name in enumerate(EFFECTORS):
            if _seen(pts, conf, k, e):
                kp[list(COCO_INDEX[name])] = [pts[k, e, 0], pts[k, e, 1], conf[k, e]]
        doc = {"version": 1.3, "people": [{"person_id": [-1], "pose_keypoints_2d": [float(v) for v in kp.ravel()]}]}
        (folder / f"{camera}_{int(f):012d}_keypoints.json").write_text(json.dumps(doc))
