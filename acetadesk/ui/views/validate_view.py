"""The Validate step's 3D views: the planned shell and the printed model side by side, or registered.

One pyvistaqt `QtInteractor` with two renderers (one OpenGL context), made when the step is first
shown. Two modes:
- "pick": planned shell on the left, printed model on the right, each with its own camera. A click
  (press and release without moving) on a model places a landmark there; pressing on a landmark
  and dragging moves it over the surface; Del deletes the selected one. Left-drag elsewhere
  rotates as usual.
- "overlay" (after a registration): the planned shell coloured by the distance to the print, with a
  colour bar, on the left; the planned shell and the registered print overlaid on the right; one
  camera for both.

This widget only shows things and reports clicks (`picked`, `grabbed`, `dragged`, `released`,
`deleteRequested`); the landmarks themselves live in `acetadesk.validation.landmark_set`, edited by
the Validate panel. The print is shown registered through an actor matrix (no mesh is transformed
here). `close_plotter()` must be called before the window goes.

Long because: one VTK interactor whose two renderers, markers, picking and drags share one state
(the mode, the cameras, the pressed landmark); split, each half would reach into the other's.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import pyvista as pv
from PySide6.QtCore import Qt, QTimer, Signal
from PySide6.QtGui import QKeySequence, QShortcut
from PySide6.QtWidgets import QButtonGroup, QHBoxLayout, QLabel, QPushButton, QVBoxLayout, QWidget

if TYPE_CHECKING:
    import vtk

PLANNED = (0.93, 0.89, 0.78)
PRINTED = (0.45, 0.62, 0.92)
BACKGROUND = "#1b1f24"
SIDES = ("planned", "printed")
GRAB_PX = 12.0  # a press this close to a landmark's centre grabs it
CLICK_PX = 3.0  # a press and release this close together is a click, not a rotation
HINT_PICK = (
    "Click a point on the planned shell (left), then the same point on the print (right): pair N "
    "has one colour. Drag a landmark to move it, Del deletes the selected one; drag elsewhere "
    "rotates."
)
HINT_OVERLAY = (
    "Left: the planned shell coloured by its distance to the print. Right: the planned shell (bone) "
    "and the registered print (blue) overlaid; one camera for both."
)


def _shading(mesh) -> dict:
    if "Normals" in mesh.point_data:
        return {"smooth_shading": False, "interpolation": "gouraud"}
    return {"smooth_shading": True}


class ValidateViews(QWidget):
    """Two 3D views for placing landmark pairs and looking at the registered result."""

    picked = Signal(str, object)  # side, point (3,) mm on that model: a click on its surface
    grabbed = Signal(str, int)  # side, pair index: a press on a landmark (select it)
    dragged = Signal(str, int, object)  # side, pair index, point: the landmark dragged over the surface
    released = Signal(str, int)  # the drag ended
    deleteRequested = Signal()  # Del or Backspace in the views
    modeChanged = Signal(str)

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.setObjectName("validate_views")
        self.plotter: Any = None  # pyvistaqt's QtInteractor (untyped), made by `ensure_plotter`
        self.mode = "pick"
        self._closed = False
        self.models: dict[str, pv.PolyData | None] = {"planned": None, "printed": None}
        self._model_actors: dict[str, object] = {}
        self._locators: dict[str, object] = {}
        self._landmarks: dict[str, list[tuple[int, np.ndarray, tuple]]] = {"planned": [], "printed": []}
        self._selected: tuple[str, int] | None = None
        self._marker_actors: list[tuple[Any, list[Any]]] = []  # (renderer, its marker actors)
        self.markers: list[dict] = []  # what is drawn: view, pair index, position, colour, label
        self._result: dict | None = None  # distance mesh, clim, matrix
        self._press: tuple[float, float, str] | None = None
        self._drag: tuple[str, int] | None = None
        self._tags: dict[str, int] = {}
        self._picker: vtk.vtkCellPicker | None = None
        self._camera_set = {"planned": False, "printed": False}
        self._untouched: set[str] = set()  # framed views the user has not turned or zoomed yet
        self._reframe_timer = QTimer(self, singleShot=True, interval=0)
        self._reframe_timer.timeout.connect(self._reframe_untouched)

        lay = QVBoxLayout(self)
        lay.setContentsMargins(0, 0, 0, 0)
        lay.setSpacing(2)
        bar = QHBoxLayout()
        bar.setContentsMargins(6, 4, 6, 0)
        self.pick_button = QPushButton("Landmarks")
        self.pick_button.setObjectName("validate_mode_pick")
        self.pick_button.setToolTip("Planned shell and print side by side: place landmark pairs")
        self.overlay_button = QPushButton("Registered overlay")
        self.overlay_button.setObjectName("validate_mode_overlay")
        self.overlay_button.setToolTip("The print registered onto the plan, and the distance colouring")
        self.overlay_button.setEnabled(False)
        self._modes = QButtonGroup(self)
        for b, m in ((self.pick_button, "pick"), (self.overlay_button, "overlay")):
            b.setCheckable(True)
            self._modes.addButton(b)
            b.clicked.connect(lambda _=False, m=m: self.set_mode(m))
            bar.addWidget(b)
        self.pick_button.setChecked(True)
        self.reset_button = QPushButton("Reset views")
        self.reset_button.setToolTip("Frame both models again")
        self.reset_button.clicked.connect(self.reset_cameras)
        bar.addWidget(self.reset_button)
        bar.addStretch(1)
        lay.addLayout(bar)
        self.hint = QLabel(HINT_PICK)
        self.hint.setObjectName("validate_views_hint")
        self.hint.setWordWrap(True)
        self.hint.setStyleSheet("color: #444; padding: 0 6px;")
        lay.addWidget(self.hint)
        self._body = QVBoxLayout()
        self._body.setContentsMargins(0, 0, 0, 0)
        lay.addLayout(self._body, 1)
        self._placeholder = QLabel("")
        self._body.addWidget(self._placeholder, 1)
        for key in (QKeySequence.StandardKey.Delete, QKeySequence(Qt.Key.Key_Backspace)):
            sc = QShortcut(QKeySequence(key), self)
            sc.setContext(Qt.ShortcutContext.WidgetWithChildrenShortcut)
            sc.activated.connect(self.deleteRequested.emit)

    # --- plotter lifetime ---------------------------------------------------------------------------
    def ensure_plotter(self) -> bool:
        """Make the plotter (first time the step is shown); False once closed."""
        if self._closed:
            return False
        if self.plotter is not None:
            return True
        import vtk
        from pyvistaqt import QtInteractor

        self.plotter = QtInteractor(
            self,
            shape=(1, 2),
            auto_update=False,
            multi_samples=0,
            border=True,
            border_color="#555566",
            border_width=2,
        )
        self.plotter.setAcceptDrops(False)
        self.plotter.setObjectName("validate_plotter")
        for i in range(2):
            self.plotter.subplot(0, i)
            self.plotter.set_background(BACKGROUND)
        self._placeholder.setParent(None)
        self._body.addWidget(self.plotter.interactor, 1)
        self._picker = vtk.vtkCellPicker()
        self._picker.SetTolerance(0.0005)
        iren = self.plotter.iren.interactor
        for ev, cb in (
            ("LeftButtonPressEvent", self._on_press),
            ("MouseMoveEvent", self._on_move),
            ("LeftButtonReleaseEvent", self._on_release),
        ):
            self._tags[ev] = iren.AddObserver(ev, cb, 10.0)
            if ev != "LeftButtonPressEvent":
                # a rotating interactor style grabs the focus: passive observers still hear the
                # moves and the release (the press is ours to abort when it grabs a landmark)
                iren.GetCommand(self._tags[ev]).PassiveObserverOn()
        for ev in (
            "MouseWheelForwardEvent",
            "MouseWheelBackwardEvent",
            "MiddleButtonPressEvent",
            "RightButtonPressEvent",
        ):
            iren.GetCommand(iren.AddObserver(ev, self._on_touch, 10.0)).PassiveObserverOn()
        iren.AddObserver("KeyPressEvent", self._on_key, 10.0)
        self._rebuild()
        return True

    def showEvent(self, e) -> None:
        super().showEvent(e)
        self.ensure_plotter()

    def resizeEvent(self, e) -> None:
        super().resizeEvent(e)
        self._reframe_timer.start()  # a view the user has not moved yet keeps its model framed

    def _reframe_untouched(self) -> None:
        if self.plotter is None or self._closed or not self._untouched:
            return
        for side in list(self._untouched):
            self._frame(self.renderer(side))
        self.plotter.render()

    def _on_key(self, iren, _event) -> None:
        if iren.GetKeySym() in ("Delete", "BackSpace"):
            self._later(self.deleteRequested)

    def _on_touch(self, iren, _event) -> None:
        x, y = iren.GetEventPosition()
        side = self._side_at(x, y)
        if side is not None:
            self._untouched.discard(side)
            if self.mode == "overlay":  # one camera for both
                self._untouched.clear()

    def close_plotter(self) -> None:
        """Close the plotter (the window closes); safe to call twice."""
        if not self._closed:
            self._closed = True
            if self.plotter is not None:
                self.plotter.close()

    def _view(self) -> Any:
        """The plotter; the drawing and picking methods run only after `ensure_plotter` made it."""
        if self.plotter is None:
            raise RuntimeError("the validation views are drawn before their plotter exists")
        return self.plotter

    def renderer(self, side: str) -> Any:
        """The renderer of `side` (planned: left, printed: right)."""
        return self._view().renderers[SIDES.index(side)]

    # --- content ------------------------------------------------------------------------------------
    def set_model(self, side: str, mesh: pv.PolyData | None) -> None:
        """Show a model (planned shell or printed surface, in its own coordinates)."""
        self.models[side] = mesh
        self._locators.pop(side, None)
        self._camera_set[side] = False
        self._rebuild()

    def show_landmarks(
        self,
        landmarks: dict[str, list[tuple[int, np.ndarray, tuple]]],
        selected: tuple[str, int] | None = None,
    ) -> None:
        """Landmarks per side: {side: [(pair index, point, rgb), ...]}, and the selected (side, index)."""
        self._landmarks = {s: list(landmarks.get(s, [])) for s in SIDES}
        self._selected = selected
        if self.plotter is not None and not self._closed:
            self._draw_markers()
            self.plotter.render()

    def show_result(self, planned_with_distance: pv.PolyData, clim: tuple[float, float], matrix) -> None:
        """After a registration: the distance colouring and the overlay; switches to the overlay."""
        self._result = {"mesh": planned_with_distance, "clim": clim, "matrix": np.asarray(matrix, float)}
        self.overlay_button.setEnabled(True)
        self.set_mode("overlay")

    def clear_result(self) -> None:
        """Forget the registration (the print or the plan changed)."""
        self._result = None
        self.overlay_button.setEnabled(False)
        if self.mode == "overlay":
            self.set_mode("pick")

    def set_mode(self, mode: str) -> None:
        """'pick' (side by side, own cameras) or 'overlay' (registered, one camera)."""
        if mode == "overlay" and self._result is None:
            mode = "pick"
        changed = mode != self.mode
        self.mode = mode
        (self.overlay_button if mode == "overlay" else self.pick_button).setChecked(True)
        self.hint.setText(HINT_OVERLAY if mode == "overlay" else HINT_PICK)
        self._drag = self._press = None
        if changed:
            self._camera_set = {"planned": False, "printed": False}
        self._rebuild()
        if changed:
            self.modeChanged.emit(mode)

    def reset_cameras(self) -> None:
        """Frame the models again."""
        self._camera_set = {"planned": False, "printed": False}
        self._rebuild()

    # --- drawing ------------------------------------------------------------------------------------
    def _marker_radius(self) -> float:
        mesh = self.models["planned"] if self.models["planned"] is not None else self.models["printed"]
        if mesh is None or mesh.n_points == 0:
            return 1.0
        return max(0.4, 0.012 * float(mesh.length))

    def _rebuild(self) -> None:
        """Redraw both renderers for the current mode from the stored state."""
        if self.plotter is None or self._closed:
            return
        p = self.plotter
        self._clear_markers()
        for i in range(2):
            p.subplot(0, i)
            ren = p.renderer
            for name in list(ren.actors):
                if name.startswith("vv_"):
                    ren.remove_actor(name, render=False)
        for title in list(p.scalar_bars.keys()):  # (iterating ScalarBars itself fails)
            p.remove_scalar_bar(title, render=False)
        self._model_actors = {}
        if self.mode == "overlay" and self._result is not None:
            self._draw_overlay()
        else:
            self._draw_pick()
        self._draw_markers()
        p.render()

    def _text(self, text: str, at=(0.015, 0.975), name: str = "vv_title", centred: bool = False) -> None:
        """A text in the current view, at the top left by default (fixed size, whatever the view's)."""
        import vtk

        actor = vtk.vtkTextActor()
        actor.SetInput(text)
        tp = actor.GetTextProperty()
        tp.SetFontSize(14)
        tp.SetColor(0.87, 0.87, 0.87)
        tp.SetVerticalJustificationToTop()
        if centred:
            tp.SetJustificationToCentered()
        coord = actor.GetPositionCoordinate()
        coord.SetCoordinateSystemToNormalizedViewport()
        coord.SetValue(*at)
        actor.PickableOff()
        self.plotter.renderer.add_actor(actor, name=name, reset_camera=False, pickable=False, render=False)

    def _draw_pick(self) -> None:
        p = self.plotter
        for i, side in enumerate(SIDES):
            p.subplot(0, i)
            mesh = self.models[side]
            if mesh is None or mesh.n_points == 0:
                self._text(
                    "Printed model: load its CT or surface scan (panel on the right)"
                    if side == "printed"
                    else "No planned shell"
                )
                continue
            self._text("Planned shell" if side == "planned" else "Printed model (its own position)")
            actor = p.add_mesh(
                mesh,
                color=PLANNED if side == "planned" else PRINTED,
                name="vv_model",
                reset_camera=False,
                render=False,
                pickable=True,
                **_shading(mesh),
            )
            self._model_actors[side] = actor
            if not self._camera_set[side]:
                self._frame(p.renderer)
                self._camera_set[side] = True
                self._untouched.add(side)
        self._unlink()

    def _draw_overlay(self) -> None:
        p, res = self._view(), self._result
        if res is None:
            return
        lo, hi = res["clim"]
        p.subplot(0, 0)
        self._text("Planned shell: distance to the print")
        p.add_mesh(
            res["mesh"],
            scalars="distance_mm",
            cmap="coolwarm",
            clim=(lo, hi),
            name="vv_distance",
            reset_camera=False,
            render=False,
            pickable=False,
            scalar_bar_args={
                "title": "distance to the print (mm)",
                "vertical": False,
                "n_labels": 5,
                "fmt": "%.1f",
                "position_x": 0.15,
                "position_y": 0.015,
                "width": 0.7,
                "height": 0.08,
                "title_font_size": 14,
                "label_font_size": 12,
                "color": "#dddddd",
            },
            **_shading(res["mesh"]),
        )
        bar = p.scalar_bars["distance to the print (mm)"]
        bar.SetTextPositionToPrecedeScalarBar()  # the numbers under the bar
        bar.SetTitle("")  # its own title would overlap the numbers: a text of our own above the bar
        self._text("distance to the print (mm)", (0.5, 0.115), "vv_bar_title", centred=True)
        p.subplot(0, 1)
        self._text("Registered: planned (bone) and print (blue)")
        if self.models["planned"] is not None:
            p.add_mesh(
                self.models["planned"],
                color=PLANNED,
                name="vv_overlay_planned",
                reset_camera=False,
                render=False,
                pickable=False,
                **_shading(self.models["planned"]),
            )
        if self.models["printed"] is not None:
            actor = p.add_mesh(
                self.models["printed"],
                color=PRINTED,
                opacity=0.6,
                name="vv_overlay_printed",
                reset_camera=False,
                render=False,
                pickable=False,
                **_shading(self.models["printed"]),
            )
            actor.user_matrix = res["matrix"]
            # where the two surfaces coincide the print wins the depth test (no z-fighting speckle)
            actor.mapper.SetResolveCoincidentTopologyToPolygonOffset()
            actor.mapper.SetRelativeCoincidentTopologyPolygonOffsetParameters(-2.0, -2.0)
        self._link()
        if not self._camera_set["planned"]:
            p.subplot(0, 0)
            self._frame(p.renderer)
            self._camera_set = {"planned": True, "printed": True}
            self._untouched = {"planned"}

    def _link(self) -> None:
        r0, r1 = self._view().renderers[0], self._view().renderers[1]
        if r1.camera is not r0.camera:
            r1.camera = r0.camera

    def _unlink(self) -> None:
        r0, r1 = self._view().renderers[0], self._view().renderers[1]
        if r1.camera is r0.camera:
            r1.camera = pv.Camera()
            self._camera_set["printed"] = False
            if self.models["printed"] is not None:
                self._frame(r1)
                self._camera_set["printed"] = True
                self._untouched.add("printed")

    @staticmethod
    def _frame(ren) -> None:
        """Look from the front (anterior, -y in LPS), head up, and fit; raw VTK (no extra render)."""
        ren.ResetCamera()
        cam = ren.GetActiveCamera()
        fp = np.asarray(cam.GetFocalPoint(), dtype=float)
        dist = float(np.linalg.norm(np.asarray(cam.GetPosition()) - fp))
        cam.SetPosition(*(fp + dist * np.array([0.0, -1.0, 0.0])))
        cam.SetViewUp(0.0, 0.0, 1.0)
        ren.ResetCamera()
        ren.ResetCameraClippingRange()
        ren.camera_set = True

    def _clear_markers(self) -> None:
        for ren, actors in self._marker_actors:
            for a in actors:
                ren.RemoveActor(a)
        self._marker_actors = []
        self.markers = []

    def _draw_markers(self) -> None:
        """Numbered spheres in the pair colours (the registered print's points in the overlay)."""
        import vtk

        if self.plotter is None:
            return
        self._clear_markers()
        r = self._marker_radius()
        sphere = pv.Sphere(radius=r, theta_resolution=16, phi_resolution=16)
        if self.mode == "overlay" and self._result is not None:
            m = self._result["matrix"]
            mapped = [(i, p @ m[:3, :3].T + m[:3, 3], c) for i, p, c in self._landmarks["printed"]]
            jobs = [
                (0, self._landmarks["planned"], 1.0, True),
                (1, self._landmarks["planned"], 1.0, True),
                (1, mapped, 0.6, False),
            ]
        else:
            jobs = [(0, self._landmarks["planned"], 1.0, True), (1, self._landmarks["printed"], 1.0, True)]
        for k, items, scale, labelled in jobs:
            ren = self.plotter.renderers[k]
            side = SIDES[k]
            for i, point, colour in items:
                selected = self.mode == "pick" and self._selected == (side, i) and labelled
                mapper = vtk.vtkPolyDataMapper()
                mapper.SetInputData(sphere)
                ball = vtk.vtkActor()
                ball.SetMapper(mapper)
                ball.SetPosition(*point)
                ball.SetScale(scale * (1.6 if selected else 1.0))
                prop = ball.GetProperty()
                prop.SetColor(*colour)
                prop.SetAmbient(0.3)
                if not labelled:
                    prop.SetOpacity(0.85)
                ball.PickableOff()
                ren.AddActor(ball)
                actors = [ball]
                if labelled:
                    text = vtk.vtkBillboardTextActor3D()
                    text.SetInput(str(i + 1))
                    text.SetPosition(*point)
                    text.SetDisplayOffset(int(r) + 6, int(r) + 6)
                    tp = text.GetTextProperty()
                    tp.SetFontSize(18)
                    tp.BoldOn()
                    tp.SetColor(1.0, 1.0, 1.0)
                    tp.SetBackgroundColor(*colour)
                    tp.SetBackgroundOpacity(0.95)
                    tp.SetFrame(1)
                    tp.SetFrameColor(*((1.0, 1.0, 1.0) if selected else colour))
                    tp.SetFrameWidth(2 if selected else 1)
                    text.ForceOpaqueOn()
                    text.PickableOff()
                    ren.AddActor(text)
                    actors.append(text)
                self._marker_actors.append((ren, actors))
                self.markers.append(
                    {
                        "view": side,
                        "index": i,
                        "position": np.asarray(point, float),
                        "colour": tuple(colour),
                        "label": str(i + 1) if labelled else "",
                        "selected": selected,
                        "registered": not labelled,
                    }
                )

    # --- picking ------------------------------------------------------------------------------------
    def _side_at(self, x: float, y: float) -> str | None:
        iren = self._view().iren.interactor
        ren = iren.FindPokedRenderer(int(x), int(y))
        for side in SIDES:
            if ren is self.renderer(side):
                return side
        return None

    def pick_surface(self, side: str, x: float, y: float) -> np.ndarray | None:
        """The point of `side`'s model under display position (x, y) (VTK pixels), or None."""
        import vtk

        actor = self._model_actors.get(side)
        mesh = self.models[side]
        if actor is None or mesh is None:
            return None
        if side not in self._locators:
            loc = vtk.vtkStaticCellLocator()
            loc.SetDataSet(mesh)
            loc.BuildLocator()
            self._locators[side] = loc
        pk = self._picker
        if pk is None:  # no plotter yet: nothing is drawn to pick
            return None
        pk.RemoveAllLocators()
        pk.AddLocator(self._locators[side])
        pk.InitializePickList()
        pk.AddPickList(actor)
        pk.PickFromListOn()
        if not pk.Pick(float(x), float(y), 0.0, self.renderer(side)) or pk.GetCellId() < 0:
            return None
        return np.asarray(pk.GetPickPosition(), dtype=float)

    def display_position(self, side: str, point) -> tuple[float, float, float]:
        """Display (VTK pixel) position and depth of a point of `side`'s view."""
        ren = self.renderer(side)
        ren.SetWorldPoint(*[float(v) for v in point], 1.0)
        ren.WorldToDisplay()
        x, y, z = ren.GetDisplayPoint()
        return float(x), float(y), float(z)

    def widget_position(self, side: str, point) -> tuple[int, int]:
        """Where a point of `side`'s view is on the plotter widget (Qt pixels, origin top left)."""
        x, y, _ = self.display_position(side, point)
        view = self._view()
        ratio = view.devicePixelRatioF() or 1.0
        return round(x / ratio), round((view.height() * ratio - y - 1) / ratio)

    def landmark_at(self, side: str, x: float, y: float) -> int | None:
        """The pair index of the visible landmark of `side` under (x, y), if any."""
        best, best_d = None, GRAB_PX
        hit = None
        for i, point, _c in self._landmarks[side]:
            dx, dy, dz = self.display_position(side, point)
            d = float(np.hypot(dx - x, dy - y))
            if d > best_d:
                continue
            if hit is None:
                hit = self.pick_surface(side, x, y)
                hit = np.full(3, np.nan) if hit is None else hit
            if np.isfinite(hit).all():  # a surface in front of the landmark hides it
                hz = self.display_position(side, hit)[2]
                if hz < dz - 1e-3 and np.linalg.norm(hit - point) > 3 * self._marker_radius():
                    continue
            best, best_d = i, d
        return best

    def _abort(self, event: str) -> None:
        self._view().iren.interactor.GetCommand(self._tags[event]).AbortFlagOn()

    @staticmethod
    def _later(signal, *args) -> None:
        """Emit after VTK's event dispatch (the receivers render; not from inside an observer)."""
        QTimer.singleShot(0, lambda: signal.emit(*args))

    def _on_press(self, iren, _event) -> None:
        self._press = None
        if self.mode != "pick":
            return
        x, y = iren.GetEventPosition()
        side = self._side_at(x, y)
        if side is None:
            return
        self._on_touch(iren, _event)
        i = self.landmark_at(side, x, y)
        if i is not None:
            self._drag = (side, i)
            self._later(self.grabbed, side, i)
            self._abort("LeftButtonPressEvent")  # no rotation while a landmark is dragged
            return
        self._press = (float(x), float(y), side)

    def _on_move(self, iren, _event) -> None:
        if self._drag is None:
            return
        side, i = self._drag
        x, y = iren.GetEventPosition()
        point = self.pick_surface(side, x, y)
        if point is not None:
            self._later(self.dragged, side, i, point)

    def _on_release(self, iren, _event) -> None:
        x, y = iren.GetEventPosition()
        if self._drag is not None:
            side, i = self._drag
            self._drag = None
            self._later(self.released, side, i)
            return
        press, self._press = self._press, None
        if press is None or np.hypot(x - press[0], y - press[1]) > CLICK_PX:
            return
        point = self.pick_surface(press[2], x, y)
        if point is not None:
            self._later(self.picked, press[2], point)
