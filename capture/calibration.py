"""Camera calibration: intrinsics from a ChArUco board, extrinsics camera -> mocap world by PnP.

OpenCV 5 API: `cv2.aruco.CharucoBoard((cols, rows), square, marker, dictionary)`,
`cv2.aruco.CharucoDetector(board).detectBoard(img)`, `board.matchImagePoints(corners, ids)`,
`cv2.calibrateCamera`. The board frame: origin at the board's top-left chessboard corner, x along the
columns, y along the rows (down the printed image), z into the board; units metres.

The camera file (`camera.json`, format "sportscap.camera" v1) is documented in the README (capture section) and docs/paired-dataset-format.md:
K (3x3, pixels), dist (OpenCV k1 k2 p1 p2 k3), image_size [w, h], rms_px, the board, and optionally the
pose world -> camera (`R`, `t` metres; x_cam = R x_world + t; the world is mocap, metres, Y up).
"""
from __future__ import annotations

import json
import logging
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Iterable, Iterator

import numpy as np

from capture.errors import BoardSpecError, CalibrationError, CameraFileError
from capture.errors import CameraFileVersionError
from core.atomic import atomic_write_text
from core.errors import MissingFileError
from core.errors import newer_version_error

log = logging.getLogger(__name__)

CAMERA_FORMAT = "sportscap.camera"
CAMERA_VERSION = 1
IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"}
_BOARD_RE = re.compile(r"(\d+)x(\d+):([0-9.]+):([0-9.]+):(DICT_\w+)\Z")


@dataclass(frozen=True)
class BoardSpec:
    """A ChArUco board: `cols` x `rows` squares, square/marker side in metres, ArUco dictionary name."""

    cols: int
    rows: int
    square_m: float
    marker_m: float
    dictionary: str = "DICT_5X5_100"

    def __post_init__(self) -> None:
        import cv2

        if self.cols < 3 or self.rows < 3:
            raise BoardSpecError(f"board must be at least 3x3 squares, got {self.cols}x{self.rows}")
        if not (0 < self.marker_m < self.square_m):
            raise BoardSpecError(f"marker side {self.marker_m} m must be > 0 and < square side {self.square_m} m")
        if not hasattr(cv2.aruco, self.dictionary):
            raise BoardSpecError(f"unknown ArUco dictionary {self.dictionary!r} (e.g. DICT_5X5_100, DICT_4X4_50)")

    @classmethod
    def parse(cls, text: str) -> "BoardSpec":
        """'7x5:0.04:0.03:DICT_5X5_100' = 7 columns, 5 rows, 40 mm squares, 30 mm markers."""
        m = _BOARD_RE.match(text.strip())
        if not m:
            raise BoardSpecError(f"board {text!r} is not COLSxROWS:SQUARE_M:MARKER_M:DICT (e.g. 7x5:0.04:0.03:DICT_5X5_100)")
        return cls(int(m[1]), int(m[2]), float(m[3]), float(m[4]), m[5])

    def __str__(self) -> str:
        return f"{self.cols}x{self.rows}:{self.square_m:g}:{self.marker_m:g}:{self.dictionary}"

    def board(self):
        import cv2

        d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard((self.cols, self.rows), self.square_m, self.marker_m, d)

    def corner_points(self) -> np.ndarray:
        """(N, 3) float64 board-frame positions (metres) of the inner chessboard corners, by ChArUco id."""
        return np.asarray(self.board().getChessboardCorners(), dtype=np.float64).reshape(-1, 3)

    def to_dict(self) -> dict:
        return {"cols": self.cols, "rows": self.rows, "square_m": self.square_m, "marker_m": self.marker_m,
                "dictionary": self.dictionary}


@dataclass(frozen=True, eq=False)
class CameraModel:
    """A calibrated pinhole camera with OpenCV distortion, optionally posed in the mocap world.

    K: (3, 3) float64 pixels; dist: (5,) float64 k1 k2 p1 p2 k3; image_size: (width, height) pixels.
    R: (3, 3), t: (3,) metres, world -> camera (x_cam = R @ x_world + t); None until extrinsics are solved.
    """

    K: np.ndarray
    dist: np.ndarray
    image_size: tuple[int, int]
    rms_px: float = float("nan")
    n_views: int = 0
    board: BoardSpec | None = None
    R: np.ndarray | None = None
    t: np.ndarray | None = None
    extrinsics: dict = field(default_factory=dict)  # rms_px, residual_mm, n_points of the PnP solution

    @property
    def has_pose(self) -> bool:
        return self.R is not None and self.t is not None

    def world_to_camera(self, points: np.ndarray) -> np.ndarray:
        """points: (..., 3) metres world -> (..., 3) metres camera frame (x right, y down, z forward)."""
        if not self.has_pose:
            raise CalibrationError("camera has no extrinsics (run `sportscap capture calibrate --world ...`)")
        return np.asarray(points, dtype=np.float64) @ self.R.T + self.t

    def project(self, points: np.ndarray, *, world: bool = True) -> np.ndarray:
        """(..., 3) metres (world, or camera frame with world=False) -> (..., 2) pixels, distortion applied."""
        import cv2

        pts = np.asarray(points, dtype=np.float64)
        cam = self.world_to_camera(pts) if world else pts
        flat = cam.reshape(-1, 3)
        if flat.shape[0] == 0:
            return np.zeros(pts.shape[:-1] + (2,))
        uv, _ = cv2.projectPoints(flat, np.zeros(3), np.zeros(3), self.K, self.dist)
        return uv.reshape(pts.shape[:-1] + (2,))

    def to_dict(self) -> dict:
        d = {"format": CAMERA_FORMAT, "version": CAMERA_VERSION, "image_size": list(self.image_size),
             "K": self.K.tolist(), "dist": self.dist.tolist(), "rms_px": self.rms_px, "n_views": self.n_views,
             "board": self.board.to_dict() if self.board else None}
        if self.has_pose:
            d["world_to_camera"] = {"R": self.R.tolist(), "t_m": self.t.tolist(), **self.extrinsics}
        return d

    def save(self, path: str | Path, *, overwrite: bool = True) -> Path:
        return atomic_write_text(path, json.dumps(self.to_dict(), indent=2) + "\n", overwrite=overwrite)

    @classmethod
    def from_dict(cls, d: dict, source: str | Path | None = None) -> "CameraModel":
        if d.get("format") != CAMERA_FORMAT:
            raise CameraFileError(f"not a camera file (format {d.get('format')!r}, expected {CAMERA_FORMAT!r})", path=source)
        if int(d.get("version", 0)) > CAMERA_VERSION:
            raise newer_version_error("camera file", d["version"], str(CAMERA_VERSION), path=source,
                                      cls=CameraFileVersionError)
        try:
            K = np.asarray(d["K"], dtype=np.float64)
            dist = np.asarray(d["dist"], dtype=np.float64).ravel()
            w, h = (int(v) for v in d["image_size"])
            pose = d.get("world_to_camera")
            R = np.asarray(pose["R"], dtype=np.float64) if pose else None
            t = np.asarray(pose["t_m"], dtype=np.float64) if pose else None
            board = BoardSpec(**d["board"]) if d.get("board") else None
        except (KeyError, TypeError, ValueError) as exc:
            raise CameraFileError(f"malformed camera file: {exc}", path=source) from None
        if K.shape != (3, 3) or dist.size not in (4, 5, 8, 12, 14) or (R is not None and (R.shape != (3, 3) or t.shape != (3,))):
            raise CameraFileError("malformed camera file: K must be 3x3, dist 4/5/8/12/14 values, R 3x3, t 3", path=source)
        extr = {k: v for k, v in (pose or {}).items() if k not in ("R", "t_m")}
        return cls(K, dist, (w, h), float(d.get("rms_px", float("nan"))), int(d.get("n_views", 0)), board, R, t, extr)

    @classmethod
    def load(cls, path: str | Path) -> "CameraModel":
        path = Path(path)
        if not path.is_file():
            raise MissingFileError("camera file not found", path=path, hint="run `sportscap capture calibrate` first")
        try:
            d = json.loads(path.read_text(encoding="utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise CameraFileError(f"not JSON: {exc}", path=path) from None
        return cls.from_dict(d, path)


def undistort_normalized(uv: np.ndarray, K: np.ndarray, dist: np.ndarray, iterations: int = 30) -> np.ndarray:
    """(..., 2) distorted pixels -> (..., 2) ideal normalized coordinates (x/z, y/z), OpenCV model (k1 k2 p1 p2 k3)."""
    k1, k2, p1, p2, k3 = (list(np.ravel(dist)) + [0.0] * 5)[:5]
    xd = (uv[..., 0] - K[0, 2]) / K[0, 0]
    yd = (uv[..., 1] - K[1, 2]) / K[1, 1]
    x, y = xd.copy(), yd.copy()
    for _ in range(iterations):  # x = (xd - tangential(x)) / radial(x): converges for lens-like distortion
        r2 = x * x + y * y
        radial = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
        dx = 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        dy = p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        xn, yn = (xd - dx) / radial, (yd - dy) / radial
        change = max(np.abs(xn - x).max(initial=0.0), np.abs(yn - y).max(initial=0.0))
        x, y = xn, yn
        if change < 1e-11:  # ~1e-8 px: converged
            break
    return np.stack([x, y], axis=-1)


def iter_images(source: str | Path, *, step: int = 1, gray: bool = True) -> Iterator[tuple[str, np.ndarray]]:
    """(name, image) from a folder of images, one image file, or every `step`-th frame of a video."""
    import cv2

    source = Path(source)
    if not source.exists():
        raise MissingFileError("calibration images not found", path=source)
    flag = cv2.IMREAD_GRAYSCALE if gray else cv2.IMREAD_COLOR
    if source.is_dir() or source.suffix.lower() in IMAGE_SUFFIXES:
        files = sorted(p for p in source.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES) if source.is_dir() else [source]
        if not files:
            raise MissingFileError("no image files (.png/.jpg/...) in the folder", path=source)
        for p in files[::step]:
            img = cv2.imread(str(p), flag)
            if img is None:
                raise CalibrationError("cannot read image", path=p)
            yield p.name, img
        return
    cap = cv2.VideoCapture(str(source))
    if not cap.isOpened():
        raise CalibrationError("cannot open as a video or image", path=source)
    i = 0
    try:
        while True:
            ok, img = cap.read()
            if not ok:
                break
            if i % step == 0:
                yield f"frame{i:06d}", cv2.cvtColor(img, cv2.COLOR_BGR2GRAY) if gray else img
            i += 1
    finally:
        cap.release()


def detect_charuco(image: np.ndarray, spec: BoardSpec, detector=None) -> tuple[np.ndarray, np.ndarray]:
    """ChArUco corners in one image: (corners (M, 2) float64 pixels, ids (M,) int64); M = 0 if none."""
    import cv2

    det = detector if detector is not None else cv2.aruco.CharucoDetector(spec.board())
    corners, ids, _, _ = det.detectBoard(image)
    if ids is None or len(ids) == 0:
        return np.zeros((0, 2)), np.zeros((0,), dtype=np.int64)
    return np.asarray(corners, dtype=np.float64).reshape(-1, 2), np.asarray(ids, dtype=np.int64).ravel()


@dataclass(frozen=True)
class CalibrationResult:
    camera: CameraModel
    view_names: tuple[str, ...]       # views used
    view_rms_px: np.ndarray           # (V,) per-view RMS reprojection error
    skipped: tuple[str, ...]          # views with too few corners


def calibrate_intrinsics(images: Iterable[tuple[str, np.ndarray]], spec: BoardSpec, *, max_rms_px: float = 1.0,
                         min_views: int = 4, min_corners: int = 8, fix_k3: bool = False) -> CalibrationResult:
    """Calibrate K and distortion from ChArUco views. Refuses (CalibrationError) an RMS over `max_rms_px`."""
    import cv2

    board = spec.board()
    det = cv2.aruco.CharucoDetector(board)
    obj, img, names, skipped = [], [], [], []
    size = None
    for name, image in images:
        if image.ndim == 3:
            image = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
        if size is None:
            size = (image.shape[1], image.shape[0])
        elif (image.shape[1], image.shape[0]) != size:
            raise CalibrationError(f"view {name} is {image.shape[1]}x{image.shape[0]}, others {size[0]}x{size[1]}")
        corners, ids = detect_charuco(image, spec, det)
        if ids.size < min_corners:
            skipped.append(name)
            continue
        o, p = board.matchImagePoints(corners.reshape(-1, 1, 2).astype(np.float32), ids.reshape(-1, 1).astype(np.int32))
        if o is None or len(o) < min_corners or board.checkCharucoCornersCollinear(ids.reshape(-1, 1).astype(np.int32)):
            skipped.append(name)
            continue
        obj.append(np.asarray(o, dtype=np.float32).reshape(-1, 3))
        img.append(np.asarray(p, dtype=np.float32).reshape(-1, 2))
        names.append(name)
    if len(obj) < min_views:
        raise CalibrationError(f"board {spec} found in {len(obj)} view(s), need at least {min_views} "
                               f"({len(skipped)} without enough corners)",
                               hint="show the whole board at several angles and distances")
    flags = cv2.CALIB_FIX_K3 if fix_k3 else 0
    rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(obj, img, size, None, None, flags=flags)
    per_view = np.array([
        np.sqrt(np.mean(np.sum((cv2.projectPoints(o, r, t, K, dist)[0].reshape(-1, 2) - p) ** 2, axis=1)))
        for o, p, r, t in zip(obj, img, rvecs, tvecs)])
    cam = CameraModel(np.asarray(K, dtype=np.float64), np.asarray(dist, dtype=np.float64).ravel()[:5], size,
                      float(rms), len(obj), spec)
    if not rms <= max_rms_px:
        worst = names[int(np.argmax(per_view))]
        raise CalibrationError(f"RMS reprojection error {rms:.3f} px is over the {max_rms_px} px limit "
                               f"(worst view {worst}: {per_view.max():.2f} px)",
                               hint="drop blurry views, check the --board sizes, or raise --max-rms")
    log.info("calibrated from %d views: RMS %.3f px", len(obj), rms)
    return CalibrationResult(cam, tuple(names), per_view, tuple(skipped))


def solve_extrinsics(camera: CameraModel, image_points: np.ndarray, world_points: np.ndarray) -> CameraModel:
    """Pose the camera in the mocap world from >= 4 points seen by both (PnP, then LM refinement).

    image_points: (N, 2) pixels as observed (distorted); world_points: (N, 3) metres, mocap world Y up.
    Returns `camera` with R, t and `extrinsics` = {rms_px, max_px, residual_mm (RMS distance of each
    world point from its pixel's viewing ray), max_mm, n_points}.
    """
    import cv2

    uv = np.asarray(image_points, dtype=np.float64).reshape(-1, 2)
    X = np.asarray(world_points, dtype=np.float64).reshape(-1, 3)
    ok = np.isfinite(uv).all(1) & np.isfinite(X).all(1)
    uv, X = uv[ok], X[ok]
    if len(X) < 4:
        raise CalibrationError(f"need >= 4 points seen by camera and mocap for the pose, got {len(X)}")
    # A planar target far away has two poses of nearly equal residual (the classic flip ambiguity), and
    # each solver may land in either: try several, refine each, keep the best, report how distinct the
    # runner-up is (ambiguity_ratio = best RMS / second-best RMS of a pose > 1 cm away; near 1 = ambiguous).
    methods = [cv2.SOLVEPNP_SQPNP, cv2.SOLVEPNP_ITERATIVE]
    centred = X - X.mean(axis=0)
    if len(X) >= 4 and np.linalg.svd(centred, compute_uv=False)[-1] < 1e-6 * max(1.0, np.abs(centred).max()):
        methods.append(cv2.SOLVEPNP_IPPE)
    cands = []
    for m in methods:
        try:
            n, rvecs, tvecs, _ = cv2.solvePnPGeneric(X, uv, camera.K, camera.dist, flags=m)
        except cv2.error:
            continue
        for rv, tv in zip(rvecs[:n], tvecs[:n]):
            rv, tv = cv2.solvePnPRefineLM(X, uv, camera.K, camera.dist, rv.copy(), tv.copy())
            err = cv2.projectPoints(X, rv, tv, camera.K, camera.dist)[0].reshape(-1, 2) - uv
            if np.all((X @ cv2.Rodrigues(rv)[0].T + tv.ravel())[:, 2] > 0):
                cands.append((float(np.sqrt(np.mean(np.sum(err ** 2, axis=1)))), rv, tv))
    if not cands:
        raise CalibrationError("PnP found no camera pose with all points in front of the camera")
    cands.sort(key=lambda c: c[0])
    _, rvec, tvec = cands[0]
    centre = -cv2.Rodrigues(rvec)[0].T @ tvec.ravel()
    others = [c for c in cands[1:] if np.linalg.norm(-cv2.Rodrigues(c[1])[0].T @ c[2].ravel() - centre) > 0.01]
    ambiguity = cands[0][0] / others[0][0] if others and others[0][0] > 0 else 0.0
    R = cv2.Rodrigues(rvec)[0]
    t = tvec.ravel()
    proj = cv2.projectPoints(X, rvec, tvec, camera.K, camera.dist)[0].reshape(-1, 2)
    err_px = np.linalg.norm(proj - uv, axis=1)
    rays = undistort_normalized(uv, camera.K, camera.dist)
    d = np.concatenate([rays, np.ones((len(rays), 1))], axis=1)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    Xc = X @ R.T + t
    err_mm = np.linalg.norm(Xc - np.sum(Xc * d, axis=1, keepdims=True) * d, axis=1) * 1000.0
    extr = {"rms_px": float(np.sqrt(np.mean(err_px ** 2))), "max_px": float(err_px.max()),
            "residual_mm": float(np.sqrt(np.mean(err_mm ** 2))), "max_mm": float(err_mm.max()), "n_points": int(len(X)),
            "ambiguity_ratio": float(ambiguity)}
    if ambiguity > 0.8:
        log.warning("camera pose is ambiguous (another pose fits with %.0f%% of the residual): add points off "
                    "the plane (a wand, or the board at several places)", 100 * ambiguity)
    return replace(camera, R=R, t=t, extrinsics=extr)


def board_world_points(spec: BoardSpec, board_to_world: np.ndarray) -> np.ndarray:
    """(N, 3) world positions (metres) of the board's ChArUco corners given its pose (4x4, board -> world)."""
    T = np.asarray(board_to_world, dtype=np.float64)
    if T.shape != (4, 4):
        raise CalibrationError(f"board pose must be a 4x4 matrix, got shape {T.shape}")
    P = spec.corner_points()
    return P @ T[:3, :3].T + T[:3, 3]


def extrinsics_from_board(camera: CameraModel, image: np.ndarray | list, board_to_world: np.ndarray | list,
                          spec: BoardSpec | None = None) -> CameraModel:
    """Pose the camera from views of a ChArUco board whose pose in the mocap world is known (e.g. from
    markers on it): one image and its board_to_world (4, 4, metres), or lists of both. Several
    placements of the board spread the points in depth, which a single far-away plane does not."""
    spec = spec or camera.board
    if spec is None:
        raise CalibrationError("no board given and the camera file names none; pass the --board used")
    images = image if isinstance(image, (list, tuple)) else [image]
    poses = board_to_world if isinstance(board_to_world, (list, tuple)) else [board_to_world]
    if len(images) != len(poses):
        raise CalibrationError(f"{len(images)} board views but {len(poses)} board poses")
    uv, world = [], []
    for img, T in zip(images, poses):
        corners, ids = detect_charuco(img, spec)
        uv.append(corners)
        world.append(board_world_points(spec, T)[ids])
    n = sum(len(u) for u in uv)
    if n < 6:
        raise CalibrationError(f"board found with {n} corners in the extrinsics view(s), need >= 6")
    return solve_extrinsics(camera, np.concatenate(uv), np.concatenate(world))


__all__ = ["BoardSpec", "CAMERA_FORMAT", "CAMERA_VERSION", "CalibrationResult", "CameraModel", "board_world_points",
           "calibrate_intrinsics", "detect_charuco", "extrinsics_from_board", "iter_images", "solve_extrinsics",
           "undistort_normalized"]
