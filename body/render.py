"""Off-screen rendering of body meshes with markers (pyvista/VTK over EGL), for reports and synthetic data.

VTK falls back to EGL with the system Mesa libraries when there is no display, but only when told to
(`VTK_DEFAULT_OPENGL_WINDOW=vtkEGLRenderWindow`); if neither EGL nor OSMesa can be loaded VTK segfaults
instead of raising, so `ensure_offscreen()` checks for libEGL first and raises a clear error.
Images are (H, W, 3) uint8 RGB. Coordinates are metres, Y up (the project's world frame).
"""
from __future__ import annotations

import ctypes
import os
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from core.errors import SportscapError


class RenderingUnavailableError(SportscapError):
    """Off-screen rendering cannot start on this machine (no EGL/OpenGL libraries)."""


_READY = False


def ensure_offscreen() -> None:
    """Configure VTK for off-screen EGL rendering once; raise RenderingUnavailableError if EGL is missing."""
    global _READY
    if _READY:
        return
    if not os.environ.get("DISPLAY"):
        os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    os.environ.setdefault("PYVISTA_OFF_SCREEN", "true")
    try:
        ctypes.CDLL("libEGL.so.1")
    except OSError as exc:
        raise RenderingUnavailableError(
            f"cannot load libEGL.so.1 for off-screen rendering ({exc})",
            hint="install EGL with Mesa: apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri",
        ) from None
    _READY = True


@dataclass(frozen=True)
class View:
    """A camera looking at `focus` from direction `direction` (world, Y up) at `distance` metres."""

    direction: tuple[float, float, float] = (0.0, 0.0, 1.0)  # from the focus toward the camera
    distance: float = 4.0
    up: tuple[float, float, float] = (0.0, 1.0, 0.0)
    parallel: bool = False  # orthographic projection when True


FRONT = View(direction=(0.0, 0.15, 1.0))
SIDE = View(direction=(1.0, 0.15, 0.0))
BACK = View(direction=(0.0, 0.15, -1.0))


@dataclass(frozen=True)
class PointSet:
    """Points drawn over the mesh: (N, 3) metres; NaN rows are skipped. style: 'sphere' or 'cross'."""

    xyz: np.ndarray
    color: str | tuple[float, float, float] = "red"
    size: float = 0.012  # metres (sphere radius / cross half-length)
    style: str = "sphere"


@dataclass
class OffscreenRenderer:
    """Renders one mesh topology many times with one VTK scene (VTK start-up costs ~1 s).

    faces: (F, 3) int triangles. Call `render(vertices, points, view, focus)` per frame: it moves the mesh
    and the point actors already in the scene and renders exactly once (adding or removing an actor makes
    pyvista render the whole scene again, which cost 4 renders per image). Vertex normals for smooth
    shading come from one sparse product instead of VTK's normals filter. `resize(w, h)` changes the
    image size and keeps the scene, so one renderer can serve several reports.
    """

    faces: np.ndarray
    window_size: tuple[int, int] = (480, 640)  # (width, height)
    mesh_color: str = "#d9b99b"
    background: str = "white"
    multi_samples: int = 0  # MSAA samples: 4 smooths edges for ~50 % more time per image (FXAA is not in EGL builds)
    _plotter: object = field(default=None, init=False, repr=False)
    _mesh: object = field(default=None, init=False, repr=False)
    _points: list = field(default_factory=list, init=False, repr=False)  # [(PolyData, actor)] per PointSet slot
    _incidence: object = field(default=None, init=False, repr=False)    # (V, F) sparse vertex-face incidence
    _corners: tuple = field(default=(), init=False, repr=False)          # the faces' 3 corner index columns
    renders: int = field(default=0, init=False)                          # VTK renders so far (one per image)

    def _setup(self, vertices: np.ndarray) -> None:
        ensure_offscreen()
        import pyvista as pv
        import scipy.sparse as sp

        faces = np.asarray(self.faces, dtype=np.int64)
        V = len(vertices)
        self._incidence = sp.csr_matrix((np.ones(faces.size, np.float32),
                                         (faces.ravel(), np.repeat(np.arange(len(faces)), 3))), shape=(V, len(faces)))
        self._corners = tuple(np.ascontiguousarray(faces[:, k]) for k in range(3))
        cells = np.hstack([np.full((faces.shape[0], 1), 3, dtype=np.int64), faces]).ravel()
        self._mesh = pv.PolyData(np.asarray(vertices, dtype=np.float32), cells)
        self._set_normals()
        theme = pv.themes.DocumentTheme()
        theme.multi_samples = self.multi_samples
        self._plotter = pv.Plotter(off_screen=True, window_size=list(self.window_size), theme=theme)
        self._plotter.set_background(self.background)
        actor = self._plotter.add_mesh(self._mesh, color=self.mesh_color, specular=0.2, render=False)
        actor.prop.interpolation = "gouraud"  # shade with the point normals set in _set_normals
        self._plotter.enable_lightkit()
        self._plotter.ren_win.AddObserver("StartEvent", self._count)

    def _count(self, *_args) -> None:
        self.renders += 1

    def _set_normals(self) -> None:
        pts = np.asarray(self._mesh.points, dtype=np.float32)
        f0, f1, f2 = self._corners
        p0 = pts[f0]
        fn = np.cross(pts[f1] - p0, pts[f2] - p0)  # area-weighted face normals
        vn = self._incidence @ fn
        vn /= np.maximum(np.sqrt(np.einsum("ij,ij->i", vn, vn))[:, None], 1e-12)
        self._mesh.point_data.set_array(vn, "Normals")
        self._mesh.point_data.active_normals_name = "Normals"

    def resize(self, width: int, height: int) -> None:
        """Render later images at (width, height), keeping the scene."""
        self.window_size = (int(width), int(height))
        if self._plotter is not None:  # not pyvista's window_size setter: it renders the scene once more
            self._plotter.render_window.SetSize(int(width), int(height))
            self._plotter._window_size_unset = False

    def _update_points(self, points: Sequence[PointSet]) -> None:
        import pyvista as pv

        for i, ps in enumerate(points):
            xyz = np.asarray(ps.xyz, dtype=np.float32).reshape(-1, 3)
            xyz = xyz[np.all(np.isfinite(xyz), axis=1)]
            if i == len(self._points):
                poly = pv.PolyData()
                self._points.append((poly, None))
            poly, actor = self._points[i]
            if len(xyz) == 0:
                if actor is not None:
                    actor.visibility = False
                continue
            poly.copy_from(_cross_glyphs(xyz, ps.size) if ps.style == "cross" else _sphere_glyphs(xyz, ps.size),
                           deep=False)
            if actor is None:
                actor = self._plotter.add_mesh(poly, color=ps.color, line_width=3, render=False,
                                               reset_camera=False)
                self._points[i] = (poly, actor)
            actor.prop.color = ps.color
            actor.visibility = True
        for _, actor in self._points[len(points):]:
            if actor is not None:
                actor.visibility = False

    def render(
        self,
        vertices: np.ndarray,
        points: Sequence[PointSet] = (),
        view: View = FRONT,
        focus: np.ndarray | None = None,
    ) -> np.ndarray:
        """One image (H, W, 3) uint8 of the mesh at `vertices` (V, 3) with `points` drawn over it."""
        vertices = np.asarray(vertices, dtype=np.float32)
        if self._plotter is None:
            self._setup(vertices)
        else:
            self._mesh.points = vertices
            self._set_normals()
        p = self._plotter
        self._update_points(points)
        c = np.asarray(focus if focus is not None else vertices.mean(axis=0), dtype=np.float64)
        d = np.asarray(view.direction, dtype=np.float64)
        d = d / np.linalg.norm(d)
        cam = p.camera
        cam.position, cam.focal_point, cam.up = tuple(c + d * view.distance), tuple(c), view.up
        cam.parallel_projection = bool(view.parallel)
        p.renderer.ResetCameraClippingRange()
        p.render()
        return np.asarray(p.screenshot(return_img=True))[..., :3].copy()

    def close(self) -> None:
        if self._plotter is not None:
            self._plotter.close()
            self._plotter = None
            self._points = []

    def __enter__(self) -> "OffscreenRenderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


_SPHERE: dict[str, np.ndarray] = {}


def _sphere_glyphs(xyz: np.ndarray, radius: float):
    """A small sphere (8 x 8 facets) at each point, as one PolyData built with numpy (no VTK glyph filter)."""
    import pyvista as pv

    if not _SPHERE:
        s = pv.Sphere(radius=1.0, theta_resolution=8, phi_resolution=8)
        _SPHERE["points"] = np.asarray(s.points, dtype=np.float32)
        _SPHERE["faces"] = np.asarray(s.regular_faces, dtype=np.int64)
    tp, tf = _SPHERE["points"], _SPHERE["faces"]
    pts = (xyz[:, None, :] + radius * tp[None]).reshape(-1, 3)
    faces = (tf[None] + len(tp) * np.arange(len(xyz))[:, None, None]).reshape(-1, 3)
    cells = np.hstack([np.full((len(faces), 1), 3, dtype=np.int64), faces]).ravel()
    return pv.PolyData(pts, cells)


def _cross_glyphs(xyz: np.ndarray, half: float):
    """Three axis-aligned line segments per point (a 3D cross), as one PolyData."""
    import pyvista as pv

    offsets = np.eye(3, dtype=np.float32) * half
    starts = (xyz[:, None, :] - offsets[None]).reshape(-1, 3)
    ends = (xyz[:, None, :] + offsets[None]).reshape(-1, 3)
    pts = np.empty((2 * len(starts), 3), dtype=np.float32)
    pts[0::2], pts[1::2] = starts, ends
    n = len(starts)
    lines = np.column_stack([np.full(n, 2), np.arange(0, 2 * n, 2), np.arange(1, 2 * n, 2)]).ravel()
    return pv.PolyData(pts, lines=lines)
