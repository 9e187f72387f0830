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
    """Renders one mesh topology many times (one plotter reused: VTK start-up costs ~1 s).

    faces: (F, 3) int triangles. Call `render(vertices, points, view, focus)` per frame.
    """

    faces: np.ndarray
    window_size: tuple[int, int] = (480, 640)  # (width, height)
    mesh_color: str = "#d9b99b"
    background: str = "white"
    _plotter: object = field(default=None, init=False, repr=False)
    _mesh: object = field(default=None, init=False, repr=False)

    def _setup(self, vertices: np.ndarray) -> None:
        ensure_offscreen()
        import pyvista as pv

        faces = np.asarray(self.faces, dtype=np.int64)
        cells = np.hstack([np.full((faces.shape[0], 1), 3, dtype=np.int64), faces]).ravel()
        self._mesh = pv.PolyData(np.asarray(vertices, dtype=np.float32), cells)
        self._plotter = pv.Plotter(off_screen=True, window_size=list(self.window_size))
        self._plotter.set_background(self.background)
        self._plotter.add_mesh(self._mesh, color=self.mesh_color, smooth_shading=True, specular=0.2)
        self._plotter.enable_lightkit()

    def render(
        self,
        vertices: np.ndarray,
        points: Sequence[PointSet] = (),
        view: View = FRONT,
        focus: np.ndarray | None = None,
    ) -> np.ndarray:
        """One image (H, W, 3) uint8 of the mesh at `vertices` (V, 3) with `points` drawn over it."""
        import pyvista as pv

        vertices = np.asarray(vertices, dtype=np.float32)
        if self._plotter is None:
            self._setup(vertices)
        else:
            self._mesh.points = vertices
        p = self._plotter
        for name in [a for a in p.actors if str(a).startswith("pts")]:
            p.remove_actor(name)
        for i, ps in enumerate(points):
            xyz = np.asarray(ps.xyz, dtype=np.float32).reshape(-1, 3)
            xyz = xyz[np.all(np.isfinite(xyz), axis=1)]
            if len(xyz) == 0:
                continue
            if ps.style == "cross":
                glyph = _cross_glyphs(xyz, ps.size)
                p.add_mesh(glyph, color=ps.color, line_width=3, name=f"pts{i}")
            else:
                glyph = pv.PolyData(xyz).glyph(geom=pv.Sphere(radius=ps.size, theta_resolution=10, phi_resolution=10),
                                               scale=False, orient=False)
                p.add_mesh(glyph, color=ps.color, name=f"pts{i}")
        c = np.asarray(focus if focus is not None else vertices.mean(axis=0), dtype=np.float64)
        d = np.asarray(view.direction, dtype=np.float64)
        d = d / np.linalg.norm(d)
        p.camera_position = [tuple(c + d * view.distance), tuple(c), view.up]
        if view.parallel:
            p.enable_parallel_projection()
        else:
            p.disable_parallel_projection()
        p.render()
        return np.asarray(p.screenshot(return_img=True))[..., :3].copy()

    def close(self) -> None:
        if self._plotter is not None:
            self._plotter.close()
            self._plotter = None

    def __enter__(self) -> "OffscreenRenderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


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
