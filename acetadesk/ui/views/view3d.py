"""The 3D view: the segmentation, the shell over it, the printer bed, and 3D scissors.

One pyvistaqt `QtInteractor` for the whole window (each one is an OpenGL context; the Print step
reuses it for the bed). It renders only when something changed (no auto-update timer), and
`close()` must be called before the window goes (a leaked plotter crashes the next one).

Long because: one VTK scene on one plotter (the case, the shell, each fragment's body, the bed, the
coverage patch, the scissors overlay), whose actors are added and removed together by scene; the
Validate step's views live in `validate_view`, the Reduce scene is drawn by its panel.
"""

from __future__ import annotations

from typing import Any, cast

import numpy as np
import pyvista as pv
from PySide6.QtCore import QTimer, Signal
from PySide6.QtWidgets import QLabel, QVBoxLayout, QWidget

from acetadesk.ui.views.orientation_marker import OrientationMarker
from acetadesk.workspace.fragment_filter import bodies as shell_bodies
from acetadesk.workspace.tools import TOOLS, Gesture

BONE = (0.93, 0.89, 0.78)
SHELL = (0.86, 0.36, 0.24)
STALE = (0.55, 0.55, 0.55)
CLICK_SLOP_PX = 4  # a press and release closer than this is a click, not a drag
CT_BONE = (0.74, 0.72, 0.67)  # the unsegmented CT: greyer than the segmentation
BED = (0.35, 0.45, 0.6)
REMOVED_OPACITY = 0.25  # a separation's removed parts: visible, clearly not the model
TEMPLATE = (0.88, 0.88, 0.86)  # the mirror template: translucent white, no fragment's colour
FRAGMENT_COLOURS = (
    (0.9, 0.62, 0.0),
    (0.34, 0.71, 0.91),
    (0.0, 0.62, 0.45),
    (0.8, 0.47, 0.65),
    (0.94, 0.89, 0.26),
    (0.0, 0.45, 0.7),
    (0.84, 0.37, 0.0),
)  # Okabe-Ito, by label
DEVIATION_MM = 4.0  # the deviation colour map's top
BEFORE = (0.95, 0.3, 0.3)  # the fragments where the CT has them, a faint red ghost under the reduced ones
UNCOVERED = (1.0, 0.16, 0.86)  # bone the shell does not cover (the filter's coverage): magenta
CASE_ACTORS = ("segmentation", "shell", "ct_preview", "placed", "bed", "build", "validated", "uncovered")


def _shading(mesh) -> dict:
    """Smooth shading from the normals the core computed (computing them here would stall the window)."""
    if "Normals" in mesh.point_data:
        return {"smooth_shading": False, "interpolation": "gouraud"}
    return {"smooth_shading": True}


HINT_CLEAR_PX = 30
"""Room left beside the top edge letter, centred at the top (half its 34 px bold glyph and a margin)."""
MIN_HINT_PX = 160
"""The hint's narrowest width (a tiny view wraps it to this, letter or not)."""


class View3D(QWidget):
    """Segmentation and shell in patient space (LPS mm), or the shell on the printer's bed."""

    scissorsDrawn = Signal(object, object, object)  # polygon (N,3) mm, view direction, eye or None
    piecePicked = Signal(object, object)  # a click on the segmentation: point (mm), line of sight

    def __init__(self, controller, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        from pyvistaqt import QtInteractor

        self.c = controller
        self.setObjectName("view3d")
        layout = QVBoxLayout(self)
        layout.setContentsMargins(0, 0, 0, 0)
        self.plotter: Any = cast(Any, QtInteractor(self, auto_update=False, multi_samples=0))  # untyped
        self.plotter.setAcceptDrops(False)  # drops go to the window (it opens CTs and cases)
        self.plotter.set_background("#1b1f24")
        layout.addWidget(self.plotter.interactor)
        self.hint = QLabel(self)
        self.hint.setStyleSheet("color: #bbb; background: transparent; padding: 4px;")
        self.hint.setWordWrap(True)
        self.hint.move(6, 4)
        self._show_hint("3D view: drag to rotate, wheel to zoom, Shift+drag to pan")
        self.setToolTip("3D view. Left-drag: rotate · wheel: zoom · Shift+drag: pan · R: reset camera")
        self.plotter.add_axes(xlabel="L", ylabel="P", zlabel="S", line_width=2)
        self.orientation = OrientationMarker(self.plotter.renderer)
        self.plotter.renderer.AddObserver("StartEvent", self.orientation.update)
        self.scene = "case"
        self._closed = False
        self._draw: list[tuple[int, int]] | None = None
        self._observers: list[int] = []
        self._saved_style = None
        self._actor2d = None
        self._camera_set = False
        # one deferred refresh for a burst of changes, in an event-loop turn of its own: the slice
        # views repaint first, and the render (the costly part) does not add to their stall
        self._refresh_timer = QTimer(self, singleShot=True, interval=0)
        self._refresh_timer.timeout.connect(self.refresh_case)
        controller.surfaceChanged.connect(self._refresh_timer.start)
        controller.fragmentsChanged.connect(self._refresh_timer.start)
        controller.modelsChanged.connect(self._refresh_timer.start)
        controller.partsChanged.connect(self._refresh_timer.start)
        self._part_actors: list[str] = []
        controller.volumeChanged.connect(self._new_volume)
        # the crop box as a box to drag in 3D while the crop tool is on, the same box as on the slices
        self._box_widget = None
        self._box_shown: tuple[float, ...] | None = None
        controller.toolChanged.connect(lambda _tool: self.refresh_crop_box())
        controller.displayChanged.connect(self.refresh_crop_box)
        # keep/remove a piece by clicking it here too: a click (not a drag, which turns the view)
        # with the keep or remove tool; the observers do not stop the camera's own handling
        self._pressed_at: tuple[int, int] | None = None
        iren = self.plotter.iren.interactor
        iren.AddObserver("LeftButtonPressEvent", self._pick_press, 1.0)
        # the rotating style grabs the focus on a press: only a passive observer hears the release
        release = iren.AddObserver("LeftButtonReleaseEvent", self._pick_release, 1.0)
        iren.GetCommand(release).PassiveObserverOn()

    # --- scenes --------------------------------------------------------------------------------
    def _new_volume(self) -> None:
        self._camera_set = False
        self.refresh_case()

    def refresh_case(self) -> None:
        """Show the segmentation (semi-transparent once a shell exists) and the shell."""
        if self._closed or self.scene != "case":
            return
        p = self.plotter
        shell = self.c.models.get("display")
        seg = self.c.surface_preview
        p.remove_actor("segmentation", render=False)
        p.remove_actor("shell", render=False)
        p.remove_actor("ct_preview", render=False)
        for name in ("bed", "build", "placed", "validated", *self._part_actors):
            p.remove_actor(name, render=False)
        self._part_actors = self._show_removed_parts() if shell is None else []
        sep = self.c.ws.separation
        kept = sep.result.side if sep is not None and sep.active(self.c.labelmap) else None
        self.orientation.set_visible(True)
        self.orientation.set_kept_side(kept)
        fragments = self.c.ws.fragments.fragments if shell is None else None
        if fragments is not None and self.c.fragment_surfaces:  # each fracture fragment in its colour
            for f in fragments.fragments:
                mesh = self.c.fragment_surfaces.get(f.label)
                if mesh is None or not mesh.n_points:
                    continue
                name = f"fragment_{f.label}"
                p.add_mesh(
                    mesh,
                    color=tuple(v / 255 for v in f.colour),
                    name=name,
                    smooth_shading=True,
                    reset_camera=False,
                    render=False,
                )
                self._part_actors.append(name)
        coloured = bool(fragments is not None and self.c.fragment_surfaces)
        if seg is not None and seg.n_points and not coloured:
            p.add_mesh(
                seg,
                color=BONE,
                opacity=0.3 if shell is not None else 1.0,
                name="segmentation",
                smooth_shading=True,
                reset_camera=False,
                render=False,
            )
        ct = self.c.ct_preview
        showing_ct = (seg is None or not seg.n_points) and shell is None and ct is not None and not coloured
        if showing_ct:
            # Before any segmentation: the CT's bone as it is (femoral head, sacrum and all), greyer
            # than the segmentation, so that it is not taken for it.
            p.add_mesh(
                ct, color=CT_BONE, name="ct_preview", smooth_shading=True, reset_camera=False, render=False
            )
        lm = self.c.labelmap
        pending = lm is not None and lm.voxel_count > 0  # segmented; its 3D view is being made
        self._set_hint(
            (
                f"3D view: the CT at {self.c.ct_preview_hu:g} HU and above "
                + ("(the segmentation follows)" if pending else "(not yet segmented)")
            )
            if showing_ct
            else ""
        )
        bodies = shell_bodies(self.c.ws) if shell is not None else []
        for b in bodies:  # a shell made from fragments: each body in its fragment's colour
            name = f"body_{b.label}"
            p.add_mesh(
                b.mesh,
                color=STALE if self.c.shell_stale else tuple(v / 255 for v in b.colour),
                name=name,
                smooth_shading=True,
                reset_camera=False,
                render=False,
            )
            self._part_actors.append(name)
        if shell is not None and shell.n_points and not bodies:
            p.add_mesh(
                shell,
                color=STALE if self.c.shell_stale else SHELL,
                name="shell",
                smooth_shading=True,
                reset_camera=False,
                render=False,
            )
        self._show_uncovered(shell is not None and not self.c.shell_stale)
        shown = (id(seg), id(shell))
        new_model = shell is not None and shown[1] != getattr(self, "_shown", (None, None))[1]
        if (not self._camera_set and (seg is not None or shell is not None or showing_ct)) or new_model:
            self._place_camera(None, (0.0, -1.0, 0.0), (0.0, 0.0, 1.0))  # a new CT or shell: frame it
            self._camera_set = True
        self._shown = shown
        p.render()

    def _show_uncovered(self, with_shell: bool) -> None:
        """The part of the segmentation the shell does not cover (the filter's coverage), over it in
        the warning colour; gone with the shell, and once the segmentation changed (stale)."""
        self.plotter.remove_actor("uncovered", render=False)
        patch = self.c.models.get("uncovered")
        if not with_shell or patch is None or not patch.n_points:
            return
        self.plotter.add_mesh(
            patch,
            color=UNCOVERED,
            name="uncovered",
            smooth_shading=True,
            reset_camera=False,
            render=False,
        )

    def _show_removed_parts(self) -> list[str]:
        """What the separation removed (and was not taken back): faint, each in its own colour,
        drawn as a see-through skin so that it never reads as part of the model."""
        from acetadesk.workspace.separation import PART_COLOURS

        sep = self.c.ws.separation
        names = []
        for part, taken in self.c.ws.removed_parts():
            mesh = sep.surfaces.get(part.name) if sep is not None else None
            if taken or mesh is None or not mesh.n_points:
                continue
            name = f"removed_{part.label}"
            self.plotter.add_mesh(
                mesh,
                color=PART_COLOURS.get(part.label, STALE),
                opacity=REMOVED_OPACITY,
                name=name,
                smooth_shading=True,
                reset_camera=False,
                render=False,
            )
            names.append(name)
        return names

    def _set_hint(self, what: str) -> None:
        """The line at the top left: what the view shows (when it needs saying) and how to move it."""
        how = "drag to rotate, wheel to zoom, Shift+drag to pan"
        self._show_hint(f"{what}\n{how}" if what else f"3D view: {how}")

    def _show_hint(self, text: str) -> None:
        """Set the hint, wrapped to the left half of the view less the top edge letter's room (the
        orientation marker's letter sits at the top centre)."""
        self.hint.setText(text)
        self._fit_hint()

    def _fit_hint(self) -> None:
        self.hint.setFixedWidth(max(MIN_HINT_PX, self.width() // 2 - self.hint.x() - HINT_CLEAR_PX))
        self.hint.adjustSize()

    def resizeEvent(self, event) -> None:
        """Keep the hint clear of the top edge letter."""
        super().resizeEvent(event)
        self._fit_hint()

    def _place_camera(self, focal, direction, up) -> None:
        """Aim the camera from `direction` (towards the viewer) and fit the scene, without rendering.

        The raw VTK camera and renderer calls are used: pyvista's camera properties render on every
        change, a few hundred milliseconds each with software OpenGL.
        """
        ren = self.plotter.renderer
        ren.ResetCamera()
        cam = ren.GetActiveCamera()
        fp = np.asarray(focal if focal is not None else cam.GetFocalPoint(), dtype=float)
        dist = float(np.linalg.norm(np.asarray(cam.GetPosition()) - np.asarray(cam.GetFocalPoint())))
        d = np.asarray(direction, dtype=float)
        cam.SetFocalPoint(*fp)
        cam.SetPosition(*(fp + dist * d / np.linalg.norm(d)))
        cam.SetViewUp(*up)
        ren.ResetCamera()
        ren.ResetCameraClippingRange()
        ren.camera_set = True  # or pyvista resets it to its isometric view at the next render

    def show_bed(self, placed_mesh, build_mm: tuple[float, float, float], fits: bool) -> None:
        """The model as placed on the printer's bed, inside the build volume (red when it overflows)."""
        if self._closed:
            return
        self.scene = "bed"
        self.orientation.set_visible(False)
        self.refresh_crop_box()  # the crop box belongs to the case scene only
        p = self.plotter
        # the case's actors in patient space go (the coverage patch and fragment bodies included)
        for name in (
            "segmentation",
            "shell",
            "validated",
            "placed",
            "bed",
            "build",
            "uncovered",
            *self._part_actors,
        ):
            p.remove_actor(name, render=False)
        w, d, h = build_mm
        p.add_mesh(
            pv.Box((0, w, 0, d, 0, h)),
            style="wireframe",
            color=(0.7, 0.7, 0.7),
            line_width=1,
            name="build",
            reset_camera=False,
            render=False,
        )
        p.add_mesh(
            pv.Plane(center=(w / 2, d / 2, -0.2), i_size=w, j_size=d),
            color=BED,
            opacity=0.8,
            name="bed",
            reset_camera=False,
            render=False,
        )
        if placed_mesh is not None:
            p.add_mesh(
                placed_mesh,
                color=SHELL if fits else (0.9, 0.1, 0.1),
                name="placed",
                **_shading(placed_mesh),
                reset_camera=False,
                render=False,
            )
        self._place_camera((w / 2, d / 2, h / 3), (1.1, -1.6, 1.1), (0.0, 0.0, 1.0))  # front right, above
        p.render()

    def show_validation(self, planned_with_distance, clim: tuple[float, float]) -> None:
        """The planned shell coloured by the distance to the print."""
        if self._closed:
            return
        self.scene = "validate"
        self.orientation.set_kept_side(None)
        self.refresh_crop_box()  # the crop box belongs to the case scene only
        p = self.plotter
        for name in (
            "segmentation",
            "shell",
            "placed",
            "bed",
            "build",
            "validated",
            "uncovered",
            *self._part_actors,
        ):
            p.remove_actor(name, render=False)
        p.add_mesh(
            planned_with_distance,
            scalars="distance_mm",
            cmap="coolwarm",
            clim=clim,
            name="validated",
            scalar_bar_args={"title": "distance (mm)"},
            reset_camera=True,
            render=False,
        )
        p.render()

    def show_reduction(self, template, solid, ghosts, deviation: bool, frame: tuple | None) -> None:
        """The Reduce step: the mirror template (translucent), the fragments `solid` ((label, mesh)
        with 'deviation_mm'), coloured by fragment or by their distance to the template, and
        `ghosts` (the other position, faint); `frame`: a direction to look from, fitting the scene."""
        if self._closed:
            return
        self.scene = "reduce"
        self.refresh_crop_box()
        p = self.plotter
        for name in (*CASE_ACTORS, *self._part_actors, *getattr(self, "_reduce_actors", [])):
            p.remove_actor(name, render=False)
        if p.scalar_bars:
            p.remove_scalar_bar()
        self._part_actors, actors = [], []
        if not deviation:  # the colours say the distance to the template: it would only veil them
            p.add_mesh(
                template,
                color=TEMPLATE,
                opacity=0.22,
                name="template",
                smooth_shading=True,
                reset_camera=False,
                render=False,
            )
            actors.append("template")
            for label, mesh in ghosts:
                name = f"ghost_{label}"
                p.add_mesh(
                    mesh,
                    color=BEFORE,
                    opacity=0.35,
                    name=name,
                    smooth_shading=True,
                    reset_camera=False,
                    render=False,
                )
                actors.append(name)
        for label, mesh in solid:
            name = f"fragment_{label}"
            style = (
                {
                    "scalars": "deviation_mm",
                    "cmap": "viridis",
                    "clim": (0.0, DEVIATION_MM),
                    "scalar_bar_args": {
                        "title": "distance to the template (mm)",
                        "title_font_size": 14,
                        "label_font_size": 12,
                        "n_labels": 5,
                        "fmt": "%.0f",
                    },
                }
                if deviation
                else {"color": FRAGMENT_COLOURS[(label - 1) % 7]}
            )
            p.add_mesh(mesh, name=name, smooth_shading=True, reset_camera=False, render=False, **style)
            actors.append(name)
        self._reduce_actors = actors
        self._set_hint(
            "3D view: the fragments coloured by their distance to the mirror template"
            if deviation
            else "3D view: the mirror template translucent white"
            + (", the CT's positions in faint red" if ghosts else "")
        )
        if frame is not None:
            self._place_camera(None, frame, (0.0, 0.0, 1.0))
            self.plotter.renderer.GetActiveCamera().Zoom(1.15)
        p.render()

    def show_case(self) -> None:
        """Back to the segmentation and shell."""
        for name in getattr(self, "_reduce_actors", []):
            self.plotter.remove_actor(name, render=False)
        self._reduce_actors = []
        self.scene = "case"
        self.refresh_crop_box()  # the crop box belongs to the case scene only
        self.plotter.remove_scalar_bar() if self.plotter.scalar_bars else None
        self._camera_set = False
        self.refresh_case()

    # --- 3D scissors ---------------------------------------------------------------------------
    @property
    def drawing(self) -> bool:
        """True while the user draws a scissors outline in 3D."""
        return self._draw is not None

    def start_scissors(self) -> None:
        """Draw a closed outline with the left button; on release it cuts along the view."""
        import vtk

        if self._closed or self._draw is not None:
            return
        iren = self.plotter.iren.interactor
        self._saved_style = iren.GetInteractorStyle()
        iren.SetInteractorStyle(vtk.vtkInteractorStyleUser())
        self._draw = []
        self._observers = [
            iren.AddObserver(ev, cb, 10.0)
            for ev, cb in (
                ("LeftButtonPressEvent", self._press),
                ("MouseMoveEvent", self._move),
                ("LeftButtonReleaseEvent", self._release),
            )
        ]
        self._show_hint("Scissors: draw a closed outline (Esc: stop)")

    def stop_scissors(self) -> None:
        """Leave the drawing mode."""
        if self._draw is None:
            return
        iren = self.plotter.iren.interactor
        for obs in self._observers:
            iren.RemoveObserver(obs)
        self._observers = []
        if self._saved_style is not None:
            iren.SetInteractorStyle(self._saved_style)
        self._draw = None
        self._drawing_active = False
        self._update_outline([])
        self._show_hint("3D view: drag to rotate, wheel to zoom, Shift+drag to pan")

    # --- the crop box in 3D -------------------------------------------------------------------------
    def refresh_crop_box(self) -> None:
        """Show the crop box as a draggable box while the crop tool is on; follow edits elsewhere."""
        if self._closed:
            return
        c = self.c
        want = c.tool == "crop" and c.crop_box is not None and self.scene == "case"
        if not want:
            if self._box_widget is not None:
                self.plotter.clear_box_widgets()
                self._box_widget, self._box_shown = None, None
                self.plotter.render()
            return
        box = tuple(float(v) for v in c.crop_box)
        if self._box_widget is None:
            self._box_widget = self.plotter.add_box_widget(
                self._box_moved,
                bounds=box,
                factor=1.0,
                rotation_enabled=False,
                color="#ffcc33",
                pass_widget=True,
                interaction_event="end",
            )
        elif box != self._box_shown:
            self._box_widget.PlaceWidget(box)
        self._box_shown = box
        self.plotter.render()

    def crop_box_widget_bounds(self) -> tuple[float, ...] | None:
        """The 3D box's bounds in LPS mm (None when it is not shown)."""
        if self._box_widget is None:
            return None
        import vtk

        poly = vtk.vtkPolyData()
        self._box_widget.GetPolyData(poly)
        return tuple(float(v) for v in poly.GetBounds())

    def _box_moved(self, _box, _widget) -> None:
        bounds = self.crop_box_widget_bounds()
        if bounds is not None:
            self._box_shown = bounds
            # after VTK's event dispatch: the slices repaint, the 3D view renders
            QTimer.singleShot(0, lambda: self.c.set_crop_box(bounds))

    def _pick_press(self, iren, _event) -> None:
        self._pressed_at = tuple(iren.GetEventPosition())

    def _pick_release(self, iren, _event) -> None:
        import vtk

        start, self._pressed_at = self._pressed_at, None
        if start is None or self._draw is not None or self.scene != "case":
            return
        t = TOOLS.get(self.c.tool)
        if t is None or not (t.in_3d and t.gesture is Gesture.CLICK):
            return
        x, y = iren.GetEventPosition()
        if abs(x - start[0]) + abs(y - start[1]) > CLICK_SLOP_PX:
            return  # a drag: the view was turned
        actor = self.plotter.actors.get("segmentation")
        if actor is None:
            return
        picker = vtk.vtkCellPicker()
        picker.SetTolerance(0.0005)
        picker.PickFromListOn()
        picker.AddPickList(actor)
        if not picker.Pick(x, y, 0, self.plotter.renderer):
            return
        point = np.asarray(picker.GetPickPosition(), dtype=float)
        cam = self.plotter.camera
        pos, fp = np.asarray(cam.position, dtype=float), np.asarray(cam.focal_point, dtype=float)
        direction = fp - pos if cam.GetParallelProjection() else point - pos
        # after VTK's event dispatch: the edit re-renders, which must not happen inside an observer
        QTimer.singleShot(0, lambda: self.piecePicked.emit(point, direction))

    def _press(self, iren, _event) -> None:
        self._draw = [iren.GetEventPosition()]
        self._drawing_active = True

    def _move(self, iren, _event) -> None:
        if self._draw is not None and getattr(self, "_drawing_active", False):
            self._draw.append(iren.GetEventPosition())
            self._update_outline(self._draw)

    def _release(self, iren, _event) -> None:
        pts = list(self._draw or [])
        self._drawing_active = False
        self.stop_scissors()
        if len(pts) >= 3:
            self.cut_with_outline(np.asarray(pts, dtype=float))

    def cut_with_outline(self, display_xy: np.ndarray) -> None:
        """Turn an outline in display pixels into a polygon on the focal plane and cut along the view."""
        ren = self.plotter.renderer
        cam = self.plotter.camera
        fp = np.asarray(cam.focal_point, dtype=float)
        ren.SetWorldPoint(*fp, 1.0)
        ren.WorldToDisplay()
        depth = ren.GetDisplayPoint()[2]
        poly = []
        for x, y in display_xy:
            ren.SetDisplayPoint(float(x), float(y), depth)
            ren.DisplayToWorld()
            w = np.asarray(ren.GetWorldPoint(), dtype=float)
            poly.append(w[:3] / w[3])
        pos = np.asarray(cam.position, dtype=float)
        direction = (fp - pos) / np.linalg.norm(fp - pos)
        eye = None if cam.GetParallelProjection() else pos
        self.scissorsDrawn.emit(np.asarray(poly), direction, eye)

    def _update_outline(self, pts) -> None:
        import vtk

        if self._actor2d is None:
            self._poly2d = vtk.vtkPolyData()
            mapper = vtk.vtkPolyDataMapper2D()
            mapper.SetInputData(self._poly2d)
            actor = vtk.vtkActor2D()
            actor.SetMapper(mapper)
            actor.GetProperty().SetColor(1.0, 0.9, 0.35)
            actor.GetProperty().SetLineWidth(2)
            self.plotter.renderer.AddViewProp(actor)
            self._actor2d = actor
        points = vtk.vtkPoints()
        lines = vtk.vtkCellArray()
        for x, y in pts:
            points.InsertNextPoint(float(x), float(y), 0.0)
        if len(pts) >= 2:
            lines.InsertNextCell(len(pts) + 1)
            for i in range(len(pts)):
                lines.InsertCellPoint(i)
            lines.InsertCellPoint(0)
        self._poly2d.SetPoints(points)
        self._poly2d.SetLines(lines)
        self._poly2d.Modified()
        self.plotter.render()

    # --- lifetime ------------------------------------------------------------------------------
    def screenshot(self, path: str) -> None:
        """Save what the 3D view shows."""
        self.plotter.screenshot(path)

    def close_plotter(self) -> None:
        """Close the plotter (the window closes); safe to call twice."""
        if not self._closed:
            self._closed = True
            self.stop_scissors()
            if self._box_widget is not None:
                self.plotter.clear_box_widgets()
                self._box_widget = None
            self.plotter.close()
