# SPDX-License-Identifier: GPL-3.0-or-later
"""The five ArUco markers the actor wears: dictionary, id -> effector mapping, and the printable sheet."""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .boards import get_dictionary
from ..errors import InputError
from ..names import EFFECTORS

DEFAULT_DICTIONARY = "DICT_4X4_50"
"""Dictionary of the effector markers. Calibration ChArUco boards default to another family (DICT_5X5_100),
so a board in view during a take is never mistaken for a marker."""

DEFAULT_IDS = (0, 1, 2, 3, 4)
"""Marker id of each effector, in EFFECTORS order: 0 Head, 1 LeftHand, 2 RightHand, 3 LeftFoot, 4 RightFoot."""

PAGES_MM = ((210.0, 297.0), (297.0, 420.0))
"""A4 then A3 (portrait; landscape is tried too): the sheet uses the first that holds the five markers."""


@dataclass(frozen=True)
class MarkerSet:
    """Which ArUco marker marks which effector.

    Attributes
    ----------
    dictionary : str
        Predefined dictionary name (:data:`DEFAULT_DICTIONARY`).
    ids : tuple of 5 int
        Marker id of each effector, in ``core.names.EFFECTORS`` order (:data:`DEFAULT_IDS`).
    """

    dictionary: str = DEFAULT_DICTIONARY
    ids: tuple = DEFAULT_IDS

    def __post_init__(self) -> None:
        d = get_dictionary(self.dictionary)
        ids = tuple(self.ids)
        if len(ids) != len(EFFECTORS):
            raise InputError(f"need one marker id per effector ({', '.join(EFFECTORS)}), got {len(ids)}")
        n = int(d.bytesList.shape[0])
        for e, i in zip(EFFECTORS, ids):
            if isinstance(i, bool) or int(i) != i or not 0 <= i < n:
                raise InputError(f"marker id {i!r} of {e} is not in {self.dictionary} (ids 0..{n - 1})")
        if len(set(ids)) != len(ids):
            dup = sorted({i for i in ids if ids.count(i) > 1})
            raise InputError(f"each effector needs its own marker id; repeated: {', '.join(map(str, dup))}")
        object.__setattr__(self, "ids", tuple(int(i) for i in ids))

    def effector_of(self) -> dict:
        """{marker id: effector index}."""
        return {i: k for k, i in enumerate(self.ids)}

    def describe(self) -> str:
        return ", ".join(f"{e}={i}" for e, i in zip(EFFECTORS, self.ids)) + f" ({self.dictionary})"


def parse_ids(text: str | None) -> tuple:
    """Marker ids from the command line: ``"0,1,2,3,4"`` (in EFFECTORS order) or ``"Head=7,LeftHand=3"``
    (the effectors named get these ids, the others keep their defaults). None or "" -> :data:`DEFAULT_IDS`."""
    if text is None or not str(text).strip():
        return DEFAULT_IDS
    parts = [p.strip() for p in str(text).replace(";", ",").split(",") if p.strip()]
    if all("=" not in p for p in parts):
        try:
            return tuple(int(p) for p in parts)
        except ValueError:
            raise InputError(f"marker ids must be whole numbers, got {text!r}") from None
    ids = list(DEFAULT_IDS)
    lower = {e.lower(): k for k, e in enumerate(EFFECTORS)}
    for p in parts:
        if "=" not in p:
            raise InputError(f"mix of plain ids and Effector=id in {text!r}: use one form")
        k, v = (s.strip() for s in p.split("=", 1))
        if k.lower() not in lower:
            raise InputError(f"unknown effector {k!r} in the marker ids (effectors: {', '.join(EFFECTORS)})")
        try:
            ids[lower[k.lower()]] = int(v)
        except ValueError:
            raise InputError(f"marker id of {k} must be a whole number, got {v!r}") from None
    return tuple(ids)


# ---------------------------------------------------------------------------------------------- images
def marker_image(dictionary: str, marker_id: int, side_px: int) -> np.ndarray:
    """One marker with its one-module black border, ``side_px`` square, uint8 (0 black, 255 white), sharp
    module edges (drawn at one pixel per module, then scaled with nearest-neighbour)."""
    import cv2

    d = get_dictionary(dictionary)
    bits = int(d.markerSize) + 2
    m = cv2.aruco.generateImageMarker(d, int(marker_id), bits, borderBits=1)
    return cv2.resize(m, (int(side_px), int(side_px)), interpolation=cv2.INTER_NEAREST)


def _layout(size_mm: float) -> tuple:
    """(page w, h mm, columns, rows, cell w, cell h mm) of the sheet: A4 portrait or landscape if it fits."""
    gap, label, top, bottom, margin = 0.2 * size_mm, 8.0, 14.0, 22.0, 8.0
    cw, ch = size_mm + gap, size_mm + gap + label
    for page in PAGES_MM:
        for (pw, ph) in (page, page[::-1]):
            for ncol in (2, 3, 5, 1):
                nrow = -(-len(EFFECTORS) // ncol)
                if ncol * cw <= pw - 2 * margin and nrow * ch + top + bottom <= ph - 2 * margin:
                    return pw, ph, ncol, nrow, cw, ch
    ncol, nrow = 2, 3
    return ncol * cw + 2 * margin, nrow * ch + top + bottom + 2 * margin, ncol, nrow, cw, ch


def marker_sheet(markers: MarkerSet | None = None, size_mm: float = 80.0, dpi: float = 300.0) -> tuple:
    """A printable page with the five markers, each labelled with its effector and id, and a scale bar.

    Parameters
    ----------
    markers : MarkerSet, optional
    size_mm : float
        Printed side of each marker (outer edge of its black border), millimetres.
    dpi : float
        Dots per inch of the page image.

    Returns
    -------
    image : array (H, W), uint8
    info : dict with ``page_mm`` (w, h), ``dpi``, ``marker_px``, ``size_mm``
    """
    import cv2

    markers = markers or MarkerSet()
    if not (np.isfinite(size_mm) and 10 <= size_mm <= 500):
        raise InputError(f"marker size must be between 10 and 500 mm, got {size_mm!r}")
    if not (np.isfinite(dpi) and 72 <= dpi <= 1200):
        raise InputError(f"dpi must be between 72 and 1200, got {dpi!r}")
    px = dpi / 25.4
    pw, ph, ncol, nrow, cw, ch = _layout(size_mm)
    W, H = int(round(pw * px)), int(round(ph * px))
    page = np.full((H, W), 255, np.uint8)
    side = int(round(size_mm * px))
    thick = max(1, int(round(0.35 * px)))
    font = cv2.FONT_HERSHEY_SIMPLEX

    def text(s, x_mm, y_mm, h_mm, centre=True, weight=1.0):
        scale = cv2.getFontScaleFromHeight(font, int(round(h_mm * px)), max(1, int(round(weight * thick))))
        (tw, _), _ = cv2.getTextSize(s, font, scale, max(1, int(round(weight * thick))))
        x = int(round(x_mm * px - (tw / 2 if centre else 0)))
        cv2.putText(page, s, (x, int(round(y_mm * px))), font, scale, 0, max(1, int(round(weight * thick))),
                    cv2.LINE_AA)

    text(f"Effector Retarget markers: {markers.dictionary}, {size_mm:g} mm", pw / 2, 8 + 8, 5.0, weight=1.5)
    x0 = (pw - ncol * cw) / 2
    y0 = 8 + 14
    for k, (eff, mid) in enumerate(zip(EFFECTORS, markers.ids)):
        r, c = divmod(k, ncol)
        n_in_row = min(ncol, len(EFFECTORS) - r * ncol)
        xr = (pw - n_in_row * cw) / 2 if n_in_row < ncol else x0
        cx = xr + c * cw + cw / 2
        top = y0 + r * ch + 0.1 * size_mm
        X, Y = int(round((cx - size_mm / 2) * px)), int(round(top * px))
        page[Y:Y + side, X:X + side] = marker_image(markers.dictionary, mid, side)
        q, L = int(round(0.08 * size_mm * px)), int(round(3 * px))   # crop marks (open, never a closed outline:
        for cx_, cy_, sx, sy in ((X - q, Y - q, 1, 1), (X + side + q, Y - q, -1, 1),   # a closed one is a quad the
                                 (X + side + q, Y + side + q, -1, -1), (X - q, Y + side + q, 1, -1)):  # detector sees)
            cv2.line(page, (cx_, cy_), (cx_ + sx * L, cy_), 150, thick)
            cv2.line(page, (cx_, cy_), (cx_, cy_ + sy * L), 150, thick)
        text(f"{eff}  (id {mid})", cx, top + size_mm + 0.08 * size_mm + 6.0, 4.0)
    # scale bar
    bar = 100.0 if pw - 20 >= 100 else 50.0
    by = ph - 8 - 12
    bx = (pw - bar) / 2
    X0, X1, Y = int(round(bx * px)), int(round((bx + bar) * px)), int(round(by * px))
    cv2.rectangle(page, (X0, Y), (X1, Y + int(round(2 * px))), 0, -1)
    for mm in range(0, int(bar) + 1, 10):
        x = int(round((bx + mm) * px))
        cv2.line(page, (x, Y - int(round((3 if mm % 50 == 0 else 1.5) * px))), (x, Y), 0, thick)
    text(f"{bar:g} mm: measure this bar to check the print scale (print at 100 %, no 'fit to page')",
         pw / 2, by + 8, 3.0)
    return page, {"page_mm": (pw, ph), "dpi": float(dpi), "marker_px": side, "size_mm": float(size_mm)}


def _png_with_dpi(png: bytes, dpi: float) -> bytes:
    """Insert a pHYs chunk (pixels per metre) after IHDR so that printers and viewers know the scale."""
    ppm = int(round(dpi / 0.0254))
    data = struct.pack(">IIB", ppm, ppm, 1)
    chunk = struct.pack(">I", len(data)) + b"pHYs" + data + struct.pack(">I", zlib.crc32(b"pHYs" + data) & 0xFFFFFFFF)
    end_ihdr = 8 + 4 + 4 + 13 + 4
    return png[:end_ihdr] + chunk + png[end_ihdr:]


def write_marker_sheet(path, markers: MarkerSet | None = None, size_mm: float = 80.0, dpi: float = 300.0) -> dict:
    """Write :func:`marker_sheet` as an image (PNG gets its dpi in a pHYs chunk).

    Returns
    -------
    dict, the ``info`` of :func:`marker_sheet` plus ``path``.
    """
    import cv2

    img, info = marker_sheet(markers, size_mm, dpi)
    p = Path(path)
    suffix = p.suffix.lower() or ".png"
    ok, buf = cv2.imencode(suffix if suffix in (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff") else ".png", img)
    if not ok:
        raise InputError("cannot encode the sheet in this image format", path=str(p))
    data = buf.tobytes()
    if suffix == ".png" or suffix not in (".jpg", ".jpeg", ".bmp", ".tif", ".tiff"):
        data = _png_with_dpi(data, dpi)
    try:
        p.write_bytes(data)
    except OSError as e:
        raise InputError(f"cannot write: {e.strerror or e}", path=str(p)) from None
    info["path"] = str(p)
    return info


# ---------------------------------------------------------------------------------------------- synthetic views
def render_markers(camera, centres: np.ndarray, markers: MarkerSet | None = None, side_m: float = 0.08,
                   background: np.ndarray | int = 90, quiet_zone: float = 0.25) -> np.ndarray:
    """A synthetic BGR frame of the five markers seen by ``camera``, for tests and benchmarks.

    Each marker is a planar square of side ``side_m`` centred on its effector and facing the camera
    (its rows along the camera's x axis), on a white square ``1 + 2 * quiet_zone`` times larger (the
    printed margin); its four corners are projected with the camera's lens distortion and the marker
    image is warped onto them (a homography: the distortion inside one marker is neglected). Markers
    nearer the camera are drawn last. An effector that is NaN or behind the camera is not drawn.

    Parameters
    ----------
    camera : core.cameras.Camera
    centres : array, shape (5, 3), metres, world
    markers : MarkerSet, optional
    side_m : float, marker side, metres
    background : int grey level or an (h, w, 3) uint8 image

    Returns
    -------
    array (h, w, 3), uint8
    """
    import cv2

    markers = markers or MarkerSet()
    w, h = camera.size
    frame = np.full((h, w, 3), background, np.uint8) if np.isscalar(background) else np.array(background, np.uint8)
    P = np.asarray(centres, dtype=np.float64)
    depth = (P @ camera.R.T + camera.t)[:, 2]
    order = np.argsort(-np.nan_to_num(depth, nan=-np.inf))
    m_px = 120
    for k in order:
        if not (np.all(np.isfinite(P[k])) and depth[k] > 0.05):
            continue
        n = camera.center - P[k]
        n /= np.linalg.norm(n)
        right = camera.R[0] - (camera.R[0] @ n) * n
        right /= np.linalg.norm(right)
        down = np.cross(right, n)
        for scale, img in ((1 + 2 * quiet_zone, None), (1.0, marker_image(markers.dictionary, markers.ids[k], m_px))):
            half = 0.5 * side_m * scale
            corners3 = P[k] + half * np.array([-right - down, right - down, right + down, -right + down])
            uv = camera.project(corners3)
            if not np.all(np.isfinite(uv)):
                break
            x0, y0 = np.floor(uv.min(0)).astype(int) - 1
            x1, y1 = np.ceil(uv.max(0)).astype(int) + 2
            X0, Y0, X1, Y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
            if X1 <= X0 or Y1 <= Y0:
                break
            src = np.array([[-0.5, -0.5], [m_px - 0.5, -0.5], [m_px - 0.5, m_px - 0.5], [-0.5, m_px - 0.5]],
                           np.float32)
            H = cv2.getPerspectiveTransform(src, (uv - [X0, Y0]).astype(np.float32))
            tex = np.full((m_px, m_px), 255, np.uint8) if img is None else img
            roi = (X1 - X0, Y1 - Y0)
            warped = cv2.warpPerspective(tex, H, roi, flags=cv2.INTER_LINEAR)
            mask = cv2.warpPerspective(np.full((m_px, m_px), 255, np.uint8), H, roi, flags=cv2.INTER_LINEAR)
            a = (mask.astype(np.float32) / 255.0)[..., None]
            sub = frame[Y0:Y1, X0:X1].astype(np.float32)
            frame[Y0:Y1, X0:X1] = np.clip(sub * (1 - a) + warped[..., None].astype(np.float32) * a + 0.5,
                                          0, 255).astype(np.uint8)
    return frame


def write_marker_video(path, camera, points: np.ndarray, fps: float, markers: MarkerSet | None = None,
                       side_m: float = 0.08, blur_sigma: float = 0.6, noise: float = 2.0, seed: int = 0) -> None:
    """Render :func:`render_markers` for every frame of ``points`` (F, 5, 3) and write an MJPG ``.avi``
    (works without a display or extra codecs), with Gaussian blur and noise. For tests and benchmarks."""
    import cv2

    rng = np.random.default_rng(seed)
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), float(fps), tuple(camera.size))
    if not vw.isOpened():
        raise InputError("cannot open a video writer (MJPG .avi)", path=str(path))
    try:
        for P in np.asarray(points):
            img = render_markers(camera, P, markers, side_m).astype(np.float32)
            if blur_sigma > 0:
                img = cv2.GaussianBlur(img, (0, 0), blur_sigma)
            if noise > 0:
                img += rng.normal(0.0, noise, img.shape).astype(np.float32)
            vw.write(np.clip(img + 0.5, 0, 255).astype(np.uint8))
    finally:
        vw.release()
