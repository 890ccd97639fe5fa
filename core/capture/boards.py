# SPDX-License-Identifier: GPL-3.0-or-later
"""Calibration boards (chessboard, ChArUco): geometry, detection, and plain-words checks of the user's parameters."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError, option_ref

KINDS = ("chessboard", "charuco")

DETECT_MAX_SIDE = 1280
"""Chessboards in larger images are searched for in a copy scaled to this longest side, then refined at full size."""

MIN_CHARUCO_CORNERS = 6
"""A ChArUco view with fewer interpolated corners (or all of them on one line) is not used."""


def dictionary_names() -> list[str]:
    """The predefined ArUco dictionary names cv2 knows (``DICT_4X4_50``, ..., ``DICT_APRILTAG_36h11``)."""
    import cv2

    return sorted(n for n in dir(cv2.aruco) if n.startswith("DICT_"))


def get_dictionary(name: str):
    """A predefined ArUco dictionary by name (``"DICT_4X4_50"``, case-insensitive, ``DICT_`` optional).

    Raises
    ------
    InputError
        An unknown name, listing the known ones.
    """
    import cv2

    key = str(name).strip().upper()
    if not key.startswith("DICT_"):
        key = "DICT_" + key
    known = {n.upper(): n for n in dir(cv2.aruco) if n.startswith("DICT_")}
    if key not in known:
        raise InputError(f"unknown ArUco dictionary {name!r} (known: "
                         f"{', '.join(sorted({n.upper() for n in known}))})")
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, known[key]))


@dataclass(frozen=True)
class Detection:
    """Board corners found in one image.

    Attributes
    ----------
    corners : array, shape (n, 2), pixels (distorted image coordinates, sub-pixel)
    ids : array of int, shape (n,)
        Index of each corner in :meth:`Board.object_points`.
    """

    corners: np.ndarray
    ids: np.ndarray


@dataclass(frozen=True)
class Board:
    """A planar calibration target.

    Attributes
    ----------
    kind : {"chessboard", "charuco"}
    cols, rows : int
        Chessboard: inner corners per row and per column (a board of 10 x 7 squares has 9 x 6).
        ChArUco: squares along x and along y (as in ``cv2.aruco.CharucoBoard((cols, rows), ...)``).
    square : float
        Side of one square, metres.
    marker : float
        ChArUco only: side of the ArUco markers, metres (< square).
    dictionary : str
        ChArUco only: predefined dictionary name (default ``"DICT_5X5_100"``: another family than the
        effector markers' DICT_4X4_50, so a board in view is never taken for a marker).
    legacy : bool
        ChArUco only: the layout of OpenCV < 4.6 (matters for boards with an even number of rows).
    """

    kind: str
    cols: int
    rows: int
    square: float
    marker: float = 0.0
    dictionary: str = "DICT_5X5_100"
    legacy: bool = False

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise InputError(f"board kind must be one of {', '.join(KINDS)}, got {self.kind!r}")
        lo = 2 if self.kind == "chessboard" else 3
        what = "inner corners" if self.kind == "chessboard" else "squares"
        for n, v in (("cols", self.cols), ("rows", self.rows)):
            if isinstance(v, bool) or int(v) != v or v < lo:
                raise InputError(f"board {option_ref(n)} ({what}) must be a whole number >= {lo}, got {v!r}")
        object.__setattr__(self, "cols", int(self.cols))
        object.__setattr__(self, "rows", int(self.rows))
        if not (np.isfinite(self.square) and self.square > 0):
            raise InputError(f"square size must be a positive length, got {self.square!r}")
        if self.kind == "charuco":
            if not (np.isfinite(self.marker) and 0 < self.marker < self.square):
                raise InputError(f"ChArUco {option_ref('marker_mm')} must be positive and smaller than the square "
                                 f"({self.square * 1000:g} mm), got {self.marker * 1000:g} mm")
            get_dictionary(self.dictionary)
            n_markers = (self.cols * self.rows) // 2
            if n_markers > self._dictionary_size():
                raise InputError(f"a {self.cols}x{self.rows} ChArUco board needs {n_markers} markers but "
                                 f"{self.dictionary} holds only {self._dictionary_size()}: choose a larger "
                                 f"{option_ref('dictionary')}")

    # ------------------------------------------------------------------------------------ geometry
    @property
    def grid(self) -> tuple[int, int]:
        """(columns, rows) of the corner grid: inner corners of the chessboard / of the ChArUco board."""
        if self.kind == "chessboard":
            return self.cols, self.rows
        return self.cols - 1, self.rows - 1

    @property
    def n_corners(self) -> int:
        c, r = self.grid
        return c * r

    def object_points(self) -> np.ndarray:
        """Corner positions in the board frame, shape (n_corners, 3), metres, z = 0.

        Corner ``i`` is at column ``i % grid[0]``, row ``i // grid[0]``: x along a row, y down the
        columns (OpenCV's order for both kinds).
        """
        c, r = self.grid
        ij = np.stack(np.meshgrid(np.arange(c), np.arange(r)), axis=-1).reshape(-1, 2)
        return np.hstack([ij * self.square, np.zeros((c * r, 1))]).astype(np.float64)

    def neighbours(self) -> np.ndarray:
        """Pairs of corner indices one square apart (along rows and columns), shape (m, 2)."""
        c, r = self.grid
        idx = np.arange(c * r).reshape(r, c)
        h = np.stack([idx[:, :-1].ravel(), idx[:, 1:].ravel()], axis=1)
        v = np.stack([idx[:-1, :].ravel(), idx[1:, :].ravel()], axis=1)
        return np.vstack([h, v])

    def describe(self) -> str:
        if self.kind == "chessboard":
            return f"chessboard of {self.cols}x{self.rows} inner corners, {self.square * 1000:g} mm squares"
        return (f"ChArUco board of {self.cols}x{self.rows} squares ({self.square * 1000:g} mm, markers "
                f"{self.marker * 1000:g} mm, {self.dictionary}{', legacy layout' if self.legacy else ''})")

    def _dictionary_size(self) -> int:
        return int(get_dictionary(self.dictionary).bytesList.shape[0])

    def cv_board(self):
        """The ``cv2.aruco.CharucoBoard`` (ChArUco only)."""
        import cv2

        if self.kind != "charuco":
            raise InputError("a chessboard has no ArUco board object")
        b = cv2.aruco.CharucoBoard((self.cols, self.rows), float(self.square), float(self.marker),
                                   get_dictionary(self.dictionary))
        if self.legacy:
            b.setLegacyPattern(True)
        return b

    def render(self, px_per_square: int = 100, margin_px: int = 0) -> np.ndarray:
        """The board as an 8-bit grey image, ``px_per_square`` pixels per square plus a white margin.

        Returns
        -------
        array, shape (rows_sq * px + 2 m, cols_sq * px + 2 m), uint8. Corner 0 (the board frame origin of
        :meth:`object_points`) is at pixel coordinate (m + px - 0.5, m + px - 0.5) (pixel centres at whole
        numbers), x along the image columns. A chessboard of c x r inner corners is drawn with
        (c + 1) x (r + 1) squares, black first.
        """
        import cv2

        s = int(px_per_square)
        if self.kind == "charuco":
            size = (self.cols * s + 2 * margin_px, self.rows * s + 2 * margin_px)
            return self.cv_board().generateImage(size, marginSize=int(margin_px), borderBits=1)
        cs, rs = self.cols + 1, self.rows + 1
        ii, jj = np.meshgrid(np.arange(cs * s) // s, np.arange(rs * s) // s)
        img = np.where((ii + jj) % 2 == 0, 0, 255).astype(np.uint8)
        return cv2.copyMakeBorder(img, margin_px, margin_px, margin_px, margin_px, cv2.BORDER_CONSTANT, value=255)

    # ------------------------------------------------------------------------------------ detection
    def detect(self, gray: np.ndarray) -> Detection | None:
        """Find the board in one 8-bit grey image; None when it is not there (or too little of it).

        Chessboard: ``cv2.findChessboardCorners`` (on a copy scaled to :data:`DETECT_MAX_SIDE` for
        large images) then ``cv2.cornerSubPix`` at full size, the window half the corner spacing
        (at most 11 px). ChArUco: ``cv2.aruco.CharucoDetector.detectBoard`` (markers, then corners
        interpolated and refined to sub-pixel); a view needs :data:`MIN_CHARUCO_CORNERS` corners not
        on one line.
        """
        if self.kind == "chessboard":
            return _detect_chessboard(gray, (self.cols, self.rows))
        return _detect_charuco(gray, self)


def _gray(img: np.ndarray) -> np.ndarray:
    import cv2

    if img.ndim == 3:
        return cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
    return img


def _find_chessboard(gray: np.ndarray, pattern: tuple[int, int], fast: bool = False):
    """Corners (n, 2) at the full image scale, unrefined, or None."""
    import cv2

    h, w = gray.shape[:2]
    scale = min(1.0, DETECT_MAX_SIDE / max(h, w))
    small = gray if scale == 1.0 else cv2.resize(gray, (round(w * scale), round(h * scale)),
                                                 interpolation=cv2.INTER_AREA)
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    if fast:
        flags |= cv2.CALIB_CB_FAST_CHECK
    ok, c = cv2.findChessboardCorners(small, pattern, flags=flags)
    if not ok:
        return None
    return c.reshape(-1, 2).astype(np.float64) / scale


def _detect_chessboard(gray: np.ndarray, pattern: tuple[int, int]) -> Detection | None:
    import cv2

    gray = _gray(gray)
    c = _find_chessboard(gray, pattern)
    if c is None:
        return None
    grid = c.reshape(pattern[1], pattern[0], 2)
    spacing = min(np.linalg.norm(np.diff(grid, axis=1), axis=-1).min(),
                  np.linalg.norm(np.diff(grid, axis=0), axis=-1).min())
    half = int(np.clip(round(0.5 * spacing) - 1, 2, 11))
    crit = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 40, 0.001)
    ref = cv2.cornerSubPix(gray, c.reshape(-1, 1, 2).astype(np.float32), (half, half), (-1, -1), crit)
    return Detection(corners=ref.reshape(-1, 2).astype(np.float64), ids=np.arange(c.shape[0]))


def _charuco_detector(board: Board):
    import cv2

    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    return cv2.aruco.CharucoDetector(board.cv_board(), cv2.aruco.CharucoParameters(), params)


_DETECTORS: dict = {}


def _detect_charuco(gray: np.ndarray, board: Board) -> Detection | None:
    gray = _gray(gray)
    det = _DETECTORS.get(board)
    if det is None:
        det = _DETECTORS[board] = _charuco_detector(board)
    cc, ci, _, _ = det.detectBoard(gray)
    if ci is None or len(ci) < MIN_CHARUCO_CORNERS:
        return None
    ids = ci.ravel().astype(np.int64)
    c, _ = board.grid
    if np.unique(ids % c).size < 2 or np.unique(ids // c).size < 2:
        return None
    return Detection(corners=cc.reshape(-1, 2).astype(np.float64), ids=ids)


# ---------------------------------------------------------------------------------------------- rendering
_RAYS: dict = {}


def _pixel_rays(camera) -> np.ndarray:
    """Normalised rays (x, y, 1) of every pixel of ``camera``, shape (h * w, 3), cached per intrinsics."""
    key = (camera.size, camera.K.tobytes(), camera.dist.tobytes())
    if key not in _RAYS:
        if len(_RAYS) > 8:
            _RAYS.clear()
        w, h = camera.size
        uu, vv = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        xy = camera.undistort(np.stack([uu, vv], axis=-1).reshape(-1, 2))
        _RAYS[key] = np.hstack([xy, np.ones((xy.shape[0], 1))])
    return _RAYS[key]


def render_view(board: Board, camera, R_bw: np.ndarray, t_bw: np.ndarray, px_per_square: int = 48,
                blur_sigma: float = 0.6, noise: float = 2.0, background: int = 128, rng=None) -> np.ndarray:
    """A synthetic grey image of ``board`` seen by ``camera`` (with its lens distortion), for tests and benchmarks.

    Every image pixel is undistorted to a ray, intersected with the board plane and looked up in
    :meth:`Board.render` (bilinear), so the image is exact for the camera model up to the texture's
    resolution; then Gaussian blur and noise.

    Parameters
    ----------
    board : Board
    camera : core.cameras.Camera
    R_bw, t_bw : board -> world pose: ``X_world = R_bw @ X_board + t_bw`` (metres)
    px_per_square : int, texture resolution
    blur_sigma : float, pixels; noise : float, grey levels (std); background : int, grey outside the board
    rng : numpy Generator, optional

    Returns
    -------
    array (h, w), uint8
    """
    import cv2

    w, h = camera.size
    margin = px_per_square // 2
    tex = board.render(px_per_square, margin)
    d = _pixel_rays(camera)
    R_bc = camera.R @ np.asarray(R_bw, dtype=np.float64)
    t_bc = camera.R @ np.asarray(t_bw, dtype=np.float64) + camera.t
    n = R_bc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = (n @ t_bc) / (d @ n)
    P = d * s[:, None] - t_bc
    Xb = P @ R_bc                               # R_bc^T (P_c - t_bc), row-wise
    off = margin + px_per_square - 0.5
    mx = (off + Xb[:, 0] / board.square * px_per_square).reshape(h, w).astype(np.float32)
    my = (off + Xb[:, 1] / board.square * px_per_square).reshape(h, w).astype(np.float32)
    bad = ~(s > 0).reshape(h, w)
    mx[bad] = -1e6
    img = cv2.remap(tex, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                    borderValue=int(background)).astype(np.float64)
    if blur_sigma > 0:
        img = cv2.GaussianBlur(img, (0, 0), blur_sigma)
    if noise > 0:
        rng = rng if rng is not None else np.random.default_rng(0)
        img = img + rng.normal(0.0, noise, img.shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


# ---------------------------------------------------------------------------------------------- checks
def diagnose(board: Board, images: list, camera: str, n_images: int) -> str:
    """Why ``board`` was found in none of a camera's images, in plain words (best guess from a few images).

    Parameters
    ----------
    board : Board
    images : list of arrays
        A few grey images of the camera (the diagnosis tries alternatives on them).
    camera : str
    n_images : int
        How many images were searched in total (for the message).

    Returns
    -------
    str, the message of the error to raise.
    """
    head = f"no {board.describe()} found in any of the {n_images} images of camera '{camera}'"
    if board.kind == "chessboard":
        return head + _diagnose_chessboard(board, images)
    return head + _diagnose_charuco(board, images)


_COLS_ROWS = f"{option_ref('cols')}/{option_ref('rows')}"
"""The board size options in a message (each front end words them: ``--cols/--rows``, ``Columns/Rows``)."""


def _diagnose_chessboard(board: Board, images: list) -> str:
    c, r = board.cols, board.rows
    tries = [((c - 1, r - 1), f"{_COLS_ROWS} count the INNER corners (squares - 1 along each side)"),
             ((c + 1, r + 1), "the board has one more inner corner along each side"),
             ((c - 1, r), "one fewer inner corner along the rows"), ((c, r - 1), "one fewer inner corner down the columns"),
             ((c + 1, r), "one more inner corner along the rows"), ((c, r + 1), "one more inner corner down the columns")]
    for (cc, rr), why in tries:
        if cc < 2 or rr < 2:
            continue
        for img in images:
            if _find_chessboard(_gray(img), (cc, rr), fast=True) is not None:
                return (f"; a chessboard of {cc}x{rr} inner corners is there: use {option_ref('cols')} {cc} "
                        f"{option_ref('rows')} {rr} ({why})")
    return ("; nothing board-like was found either: check that the whole board is in view, sharp and evenly "
            f"lit, and that {_COLS_ROWS} count inner corners")


def check_chessboard_size(board: Board, gray: np.ndarray, camera: str, image: str) -> None:
    """Raise InputError when the chessboard in ``gray`` is larger than the one given (a sub-board was found:
    its corners would not correspond between images and cameras)."""
    from ..errors import CalibrationError

    for cc, rr in ((board.cols + 1, board.rows), (board.cols, board.rows + 1)):
        if _find_chessboard(_gray(gray), (cc, rr), fast=True) is not None:
            raise CalibrationError(
                f"the chessboard has more inner corners than {option_ref('cols')} {board.cols} "
                f"{option_ref('rows')} {board.rows}: a {cc}x{rr} board is in view ({image}); give the full count "
                f"({option_ref('cols')} {cc} {option_ref('rows')} {rr}), "
                "otherwise a different part of the board is picked in each image", where=f"camera '{camera}'")


def _markers(gray: np.ndarray, dictionary: str):
    import cv2

    det = cv2.aruco.ArucoDetector(get_dictionary(dictionary), cv2.aruco.DetectorParameters())
    _, ids, _ = det.detectMarkers(gray)
    return np.zeros(0, dtype=np.int64) if ids is None else ids.ravel().astype(np.int64)


def _diagnose_charuco(board: Board, images: list) -> str:
    n_markers = int(board.cv_board().getIds().size)
    found = np.concatenate([_markers(_gray(im), board.dictionary) for im in images]) if images else np.zeros(0)
    if found.size == 0:
        others = []
        for name in ("DICT_4X4_50", "DICT_5X5_50", "DICT_6X6_50", "DICT_7X7_50", "DICT_ARUCO_ORIGINAL",
                     "DICT_APRILTAG_36h11"):
            if name.upper() == board.dictionary.upper():
                continue
            n = sum(_markers(_gray(im), name).size for im in images)
            if n:
                others.append((n, name))
        if others:
            n, name = max(others)
            fam = name.rsplit("_", 1)[0] if name.split("_")[-1].isdigit() else name
            return (f"; no marker of {board.dictionary} was seen, but {n} markers of the {fam} family were: "
                    f"use {option_ref('dictionary')} {name} (or the size of that family your board was made with)")
        return ("; no ArUco marker was seen at all: check the dictionary, focus and lighting, and that the "
                "markers are not too small in the image")
    out = found[found >= n_markers]
    if out.size:
        return (f"; markers were found but their ids ({', '.join(map(str, sorted(set(out.tolist()))[:8]))}) are out "
                f"of this board's range 0..{n_markers - 1}: wrong dictionary or board size ({_COLS_ROWS} count "
                "SQUARES for a ChArUco board)")
    alt = Board("charuco", board.cols, board.rows, board.square, board.marker, board.dictionary, not board.legacy)
    if any(_detect_charuco(_gray(im), alt) is not None for im in images):
        return (f"; the markers form a board with the {'new' if board.legacy else 'legacy (OpenCV < 4.6)'} "
                f"layout: {'drop' if board.legacy else 'add'} {option_ref('legacy')}")
    if board.cols != board.rows:
        sw = Board("charuco", board.rows, board.cols, board.square, board.marker, board.dictionary, board.legacy)
        if any(_detect_charuco(_gray(im), sw) is not None for im in images):
            return f"; markers match a {board.rows}x{board.cols} board: swap {option_ref('cols')} and {option_ref('rows')}"
    return (f"; {found.size} markers with ids in range were seen but too few corners could be interpolated "
            f"(at least {MIN_CHARUCO_CORNERS} per image): check {_COLS_ROWS} (squares) and {option_ref('marker_mm')}, and "
            "show more of the board")
