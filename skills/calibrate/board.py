"""The ChArUco calibration board: its printable image and its pose in a camera frame (OpenCV's ArUco module)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from qdgrasp.errors import ConfigError

MIN_CORNERS = 6  # fewer inner corners give a poorly conditioned pose


@dataclass(frozen=True)
class Board:
    """A ChArUco board: ``squares`` (columns, rows), square and marker sides in metres, an OpenCV ArUco dictionary.

    The default (5 x 4 squares of 40 mm, 30 mm 4x4 markers, 20 x 16 cm) is large enough for 15 px squares at 1 m
    with a 390 px focal length and small enough to sit on a flange.
    """

    squares: tuple[int, int] = (5, 4)
    square: float = 0.04
    marker: float = 0.03
    dictionary: str = "DICT_4X4_50"

    def __post_init__(self) -> None:
        if not 0 < self.marker < self.square:
            raise ConfigError(
                f"board marker side {self.marker} m must be positive and below the square {self.square} m"
            )
        if min(self.squares) < 3:
            raise ConfigError(f"a ChArUco board needs at least 3 x 3 squares; found {self.squares}")
        if not hasattr(cv2.aruco, self.dictionary):
            raise ConfigError(f"unknown ArUco dictionary '{self.dictionary}' (OpenCV names such as DICT_4X4_50)")

    @property
    def size(self) -> tuple[float, float]:
        return self.squares[0] * self.square, self.squares[1] * self.square

    def cv(self) -> cv2.aruco.CharucoBoard:
        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard(self.squares, self.square, self.marker, d)

    def image(self, px_per_square: int = 200) -> np.ndarray:
        """The board as a grayscale image, edge to edge (print it at ``size``)."""
        cols, rows = self.squares
        return self.cv().generateImage((cols * px_per_square, rows * px_per_square), marginSize=0)

    @property
    def T_plate_board(self) -> np.ndarray:
        """The board's OpenCV frame (origin at the image's top-left corner, x right, y down, z into the board) in
        the frame of a plate centred on the image, x right, y up, z out of the printed face."""
        w, h = self.size
        T = np.eye(4)
        T[:3, :3] = np.diag([1.0, -1.0, -1.0])
        T[:3, 3] = [-w / 2, h / 2, 0.0]
        return T


@dataclass(frozen=True)
class BoardView:
    """The board seen in one frame: its pose ``T_C_T`` in the camera and the evidence behind it."""

    T_C_T: np.ndarray
    corners: int
    reprojection_px: float


def detect(board: Board, rgb: np.ndarray, K: np.ndarray, dist: np.ndarray | None = None) -> BoardView | None:
    """The board's pose in a colour image with intrinsics ``K``, or None when fewer than ``MIN_CORNERS`` inner
    corners are found (board not in view, too oblique, too small)."""
    cv_board = board.cv()
    gray = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY)
    corners, ids, _, _ = cv2.aruco.CharucoDetector(cv_board).detectBoard(gray)
    if ids is None or len(ids) < MIN_CORNERS:
        return None
    obj, img = cv_board.matchImagePoints(corners, ids)
    dist = np.zeros(5) if dist is None else np.asarray(dist, float)
    K = np.asarray(K, float)
    ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        return None
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, K, dist, rvec, tvec)
    projected, _ = cv2.projectPoints(obj, rvec, tvec, K, dist)
    error = float(np.sqrt(np.mean(np.sum((projected.reshape(-1, 2) - img.reshape(-1, 2)) ** 2, axis=-1))))
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(rvec)[0]
    T[:3, 3] = tvec.ravel()
    return BoardView(T, len(ids), error)
