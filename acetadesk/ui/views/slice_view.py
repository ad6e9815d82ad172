"""One slice view (axial, coronal or sagittal): the CT with overlays, crosshair, tools and readouts.

Mouse: wheel scrolls slices (Shift: 5 at a time), Ctrl+wheel zooms, right-drag sets window/level,
middle-drag (or Shift+left-drag) pans, double-click fits the image. The left button does what the
active tool says: move the crosshair, measure, or the gesture of a segmentation tool (a click, a
stroke, a closed outline, a rectangle: `workspace.tools.Gesture`), which is handed to the controller
with its points in patient mm. All image work comes from the core (`imaging.slices`,
`segmentation.preview`, `surface.sections`); this widget only draws and forwards.
"""

from __future__ import annotations

import numpy as np
from PySide6.QtCore import QLineF, QPointF, QRectF, Qt, Signal
from PySide6.QtGui import QColor, QFont, QImage, QPainter, QPainterPath, QPen, QPolygonF
from PySide6.QtWidgets import QSizePolicy, QWidget

from acetadesk.imaging.slices import ORIENTATION_LABELS, window_to_uint8
from acetadesk.segmentation.preview import outline, rgba, threshold_slice
from acetadesk.workspace.tools import TOOLS, Gesture, GestureInput, Tool

OVERLAY_RGB: dict[str, tuple[int, int, int]] = {
    "mask": (0, 190, 255),
    "preview": (255, 210, 0),
    "outline": (40, 255, 60),
}
"""The slice overlays' colours (numpy RGBA images)."""
COLOURS: dict[str, QColor] = {
    "section": QColor(255, 40, 40),
    "crosshair": QColor(120, 200, 255, 150),
    "tool": QColor(255, 230, 90),
    "tool_removes": QColor(255, 120, 120),
    "text": QColor(235, 235, 235),
    "label": QColor(255, 200, 80),
    "uncovered": QColor(255, 40, 220, 190),  # outer bone 2-4 mm from the shell (magenta: a warning)
    "uncovered_far": QColor(255, 40, 220, 235),  # beyond 4 mm
}
"""The painter's colours (lines, tools, text)."""
VIEW_TITLES = {"axial": "Axial", "coronal": "Coronal", "sagittal": "Sagittal"}
BRUSH_STEP_FRACTION = 0.4  # dabs of a stroke lie this share of the radius apart


def _fragment_rgba(fragments, labels2d: np.ndarray, mask2d: np.ndarray, display) -> np.ndarray:
    """The slice's fragments in their colours (bone no fragment holds in the segmentation's)."""
    lut = np.zeros((256, 4), dtype=np.uint8)
    alpha = int(255 * min(1.0, display.mask_opacity + 0.2))
    for f in fragments.fragments:
        lut[f.label] = (*f.colour, alpha)
    out = lut[labels2d]
    rest = mask2d & (labels2d == 0)
    out[rest] = (*OVERLAY_RGB["mask"], int(255 * display.mask_opacity))
    return np.ascontiguousarray(out)


def _qimage(array: np.ndarray, fmt: QImage.Format) -> QImage:
    """A QImage owning a copy of a contiguous uint8 array (grey (h, w) or RGBA (h, w, 4))."""
    a = np.ascontiguousarray(array)
    h, w = a.shape[:2]
    return QImage(a.data, w, h, a.strides[0], fmt).copy()


class SliceView(QWidget):
    """The CT on one plane through the crosshair, with the session's overlays."""

    hovered = Signal(str)  # "HU ... at (x, y, z) mm" under the mouse, or ""

    def __init__(self, controller, view: str, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.c = controller
        self.view = view
        self.setObjectName(f"slice_{view}")
        self.setMouseTracking(True)
        self.setFocusPolicy(Qt.FocusPolicy.ClickFocus)
        self.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Expanding)
        self.setMinimumSize(160, 140)
        self.setAttribute(Qt.WidgetAttribute.WA_OpaquePaintEvent)
        self.setToolTip(
            f"{VIEW_TITLES[view]} slice. Wheel: scroll slices · Ctrl+wheel: zoom · "
            "right-drag: window/level · middle-drag: pan · double-click: fit"
        )
        self.zoom = 1.0
        self.pan = QPointF(0, 0)
        self._base: tuple[tuple, QImage] | None = None
        self._overlay: tuple[tuple, QImage | None] | None = None
        self._section: tuple[tuple, np.ndarray] | None = None
        self._body_lines: dict[int, tuple[tuple, np.ndarray]] = {}
        self._drag: str | None = None
        self._press = QPointF()
        self._press_wl = (0.0, 0.0)
        self._press_pan = QPointF()
        self._stroke: list[tuple[float, float]] = []  # (col, row) of a scissors, brush or crop drag
        self.measure: tuple[int, tuple[float, float], tuple[float, float]] | None = None
        self._mouse: QPointF | None = None
        for sig in (
            controller.volumeChanged,
            controller.maskChanged,
            controller.displayChanged,
            controller.cursorChanged,
            controller.sectionsChanged,
            controller.toolChanged,
            controller.fragmentsChanged,
        ):
            sig.connect(self.update)
        controller.volumeChanged.connect(self.reset_view)

    # --- geometry ------------------------------------------------------------------------------
    @property
    def geometry_(self):
        """The core's slice geometry of this view (None without a CT)."""
        return self.c.geometries.get(self.view) if self.c.volume is not None else None

    def _scale(self) -> tuple[float, float, float]:
        """(pixels per mm, x, y of the image's top-left corner) in widget coordinates."""
        g = self.geometry_
        wmm, hmm = g.width * g.pixel_mm[0], g.height * g.pixel_mm[1]
        s = min(self.width() / wmm, self.height() / hmm) * 0.96 * self.zoom
        return (
            s,
            self.width() / 2 - wmm * s / 2 + self.pan.x(),
            self.height() / 2 - hmm * s / 2 + self.pan.y(),
        )

    def to_widget(self, col, row):
        """Widget coordinates of image positions (arrays or floats)."""
        g = self.geometry_
        s, ox, oy = self._scale()
        return ox + (np.asarray(col) + 0.5) * g.pixel_mm[0] * s, oy + (np.asarray(row) + 0.5) * g.pixel_mm[
            1
        ] * s

    def to_image(self, pos: QPointF) -> tuple[float, float]:
        """Image (col, row) of a widget position."""
        g = self.geometry_
        s, ox, oy = self._scale()
        return (pos.x() - ox) / (g.pixel_mm[0] * s) - 0.5, (pos.y() - oy) / (g.pixel_mm[1] * s) - 0.5

    def mm_at(self, pos: QPointF) -> np.ndarray:
        """LPS mm of a widget position on the shown slice."""
        col, row = self.to_image(pos)
        return self.geometry_.mm(self.c.volume, self.c.slice_index(self.view), col, row)

    def reset_view(self) -> None:
        """Fit the whole slice in the view."""
        self.zoom, self.pan = 1.0, QPointF(0, 0)
        self.measure = None
        self.update()

    # --- layers --------------------------------------------------------------------------------
    def _base_image(self, index: int) -> QImage:
        d = self.c.display
        key = (id(self.c.volume), index, d.window, d.level)
        if self._base is None or self._base[0] != key:
            img = self.geometry_.extract(self.c.volume.array, index)
            self._base = (
                key,
                _qimage(window_to_uint8(img, d.window, d.level), QImage.Format.Format_Grayscale8),
            )
        return self._base[1]

    def _overlay_image(self, index: int) -> QImage | None:
        c, d = self.c, self.c.display
        lm = c.labelmap
        mode = "preview" if d.preview else ("outline" if d.show_outline else ("mask" if d.show_mask else ""))
        key = (
            id(c.volume),
            index,
            mode,
            lm.revision if lm is not None else -1,
            d.lower_hu if d.preview else None,
            d.upper_hu if d.preview else None,
            d.mask_opacity,
            id(c.ws.fragments.fragments),
        )
        if self._overlay is not None and self._overlay[0] == key:
            return self._overlay[1]
        g = self.geometry_
        image = None
        if mode == "preview":
            m = threshold_slice(g.extract(c.volume.array, index), d.lower_hu, d.upper_hu)
            image = _qimage(
                rgba(m, OVERLAY_RGB["preview"], int(255 * d.mask_opacity)), QImage.Format.Format_RGBA8888
            )
        elif lm is not None and mode:
            m = g.extract(lm.mask, index)
            if m.any():
                if mode == "outline":
                    image = _qimage(
                        rgba(outline(m), OVERLAY_RGB["outline"], 255), QImage.Format.Format_RGBA8888
                    )
                elif c.ws.fragments.fragments is not None:  # each fracture fragment in its colour
                    image = _qimage(
                        _fragment_rgba(
                            c.ws.fragments.fragments, g.extract(c.ws.fragments.fragments.labels, index), m, d
                        ),
                        QImage.Format.Format_RGBA8888,
                    )
                else:
                    image = _qimage(
                        rgba(m, OVERLAY_RGB["mask"], int(255 * d.mask_opacity)), QImage.Format.Format_RGBA8888
                    )
        self._overlay = (key, image)
        return image

    def section_lines(self, index: int) -> np.ndarray:
        """The shell's section on slice `index` as (N, 2, 2) image (col, row) segment ends."""
        sec = self.c.sections
        if sec is None:
            return np.zeros((0, 2, 2))
        key = (id(sec), index)
        if self._section is None or self._section[0] != key:
            origin, normal = self.geometry_.plane(self.c.volume, index)
            seg = sec.segments(origin, normal)
            scr = self.geometry_.screen_of_mm(self.c.volume, seg.reshape(-1, 3)).reshape(-1, 2, 3)
            self._section = (key, scr[..., 1:])
        return self._section[1]

    # --- painting ------------------------------------------------------------------------------
    def paintEvent(self, _event) -> None:
        p = QPainter(self)
        p.fillRect(self.rect(), QColor(0, 0, 0))
        c = self.c
        if c.volume is None:
            p.setPen(COLOURS["text"])
            p.drawText(
                self.rect(),
                Qt.AlignmentFlag.AlignCenter,
                f"{VIEW_TITLES[self.view]}\nOpen a CT (Ctrl+O) or drop a DICOM folder here",
            )
            return
        g = self.geometry_
        index = c.slice_index(self.view)
        s, ox, oy = self._scale()
        target = QRectF(ox, oy, g.width * g.pixel_mm[0] * s, g.height * g.pixel_mm[1] * s)
        p.setRenderHint(QPainter.RenderHint.SmoothPixmapTransform, True)
        p.drawImage(target, self._base_image(index))
        p.setRenderHint(QPainter.RenderHint.SmoothPixmapTransform, False)
        overlay = self._overlay_image(index)
        if overlay is not None:
            p.drawImage(target, overlay)
        p.setRenderHint(QPainter.RenderHint.Antialiasing, True)
        if c.display.show_section and c.sections is not None:
            self._draw_section(p, index)
            self._draw_uncovered(p, index)
        if c.display.show_crosshair:
            self._draw_crosshair(p)
        if c.tool == "crop" and c.crop_box is not None:  # the box the crop tool draws and applies
            self._draw_crop(p, index)
        self._draw_tool(p, index)
        self._draw_text(p, index)

    def body_section_lines(self, index: int) -> list[tuple[tuple[int, int, int], np.ndarray]]:
        """A shell made from fragments: each body's section on slice `index` with its colour."""
        from acetadesk.workspace.fragment_filter import bodies

        out = []
        for b in bodies(self.c.ws):
            sec = self.c.body_sections.get(b.label)
            if sec is None:
                continue
            key = (id(sec), index, self.view)
            cached = self._body_lines.get(b.label)
            if cached is None or cached[0] != key:
                origin, normal = self.geometry_.plane(self.c.volume, index)
                seg = sec.segments(origin, normal)
                scr = self.geometry_.screen_of_mm(self.c.volume, seg.reshape(-1, 3)).reshape(-1, 2, 3)
                cached = self._body_lines[b.label] = (key, scr[..., 1:])
            out.append((b.colour, cached[1]))
        return out

    def _draw_section(self, p: QPainter, index: int) -> None:
        coloured = self.body_section_lines(index) if self.c.body_sections else []
        lines: list[tuple[tuple[int, int, int] | None, np.ndarray]] = [*coloured] or [
            (None, self.section_lines(index))
        ]
        for colour, seg in lines:
            if not len(seg):
                continue
            x, y = self.to_widget(seg[..., 0], seg[..., 1])
            pen = QPen(COLOURS["section"] if colour is None else QColor(*colour), 1.6)
            p.setPen(pen)
            p.drawLines(
                [QLineF(a, b, cc, d) for a, b, cc, d in zip(x[:, 0], y[:, 0], x[:, 1], y[:, 1], strict=True)]
            )

    def uncovered_on_slice(self, index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(col, row, beyond 4 mm) of the uncovered outer bone voxels on slice `index` (the
        filter's coverage, `models['uncovered_voxels']`)."""
        pts = self.c.models.get("uncovered_voxels")
        if pts is None or not pts.n_points or self.c.shell_stale:
            return np.zeros(0), np.zeros(0), np.zeros(0, dtype=bool)
        key = (id(pts), id(self.c.volume))
        cached = getattr(self, "_uncovered", None)
        if cached is None or cached[0] != key:
            scr = self.geometry_.screen_of_mm(self.c.volume, np.asarray(pts.points))
            far = np.asarray(pts.point_data["beyond_4mm"], dtype=bool)
            cached = (key, np.rint(scr[:, 0]).astype(np.int64), scr[:, 1], scr[:, 2], far)
            self._uncovered = cached
        on = cached[1] == index
        return cached[2][on], cached[3][on], cached[4][on]

    def _draw_uncovered(self, p: QPainter, index: int) -> None:
        """The outer bone the shell does not cover, voxel by voxel, in the warning colour."""
        col, row, far = self.uncovered_on_slice(index)
        if not len(col):
            return
        x0, y0 = self.to_widget(col - 0.5, row - 0.5)
        x1, y1 = self.to_widget(col + 0.5, row + 0.5)
        p.setPen(Qt.PenStyle.NoPen)
        for beyond, colour in ((False, COLOURS["uncovered"]), (True, COLOURS["uncovered_far"])):
            sel = far == beyond
            p.setBrush(colour)
            for a, b, cc, d in zip(x0[sel], y0[sel], x1[sel], y1[sel], strict=True):
                p.drawRect(QRectF(a, b, max(cc - a, 1.0), max(d - b, 1.0)))
        p.setBrush(Qt.BrushStyle.NoBrush)

    def _draw_crosshair(self, p: QPainter) -> None:
        g = self.geometry_
        _, col, row = g.screen_of_mm(self.c.volume, self.c.cursor_mm)
        x, y = self.to_widget(col, row)
        pen = QPen(COLOURS["crosshair"], 1, Qt.PenStyle.DashLine)
        p.setPen(pen)
        gap = 8
        p.drawLine(QLineF(0, y, x - gap, y))
        p.drawLine(QLineF(x + gap, y, self.width(), y))
        p.drawLine(QLineF(x, 0, x, y - gap))
        p.drawLine(QLineF(x, y + gap, x, self.height()))

    def _draw_crop(self, p: QPainter, index: int) -> None:
        b = np.asarray(self.c.crop_box)
        corners = np.array([[b[i], b[2 + j], b[4 + k]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])
        scr = self.geometry_.screen_of_mm(self.c.volume, corners)
        x, y = self.to_widget(scr[:, 1], scr[:, 2])
        p.setPen(QPen(COLOURS["tool"], 1.5, Qt.PenStyle.DashLine))
        p.setBrush(Qt.BrushStyle.NoBrush)
        p.drawRect(QRectF(QPointF(x.min(), y.min()), QPointF(x.max(), y.max())))

    def _active(self) -> Tool | None:
        """The segmentation tool the mouse applies (None: navigate or measure)."""
        return TOOLS.get(self.c.tool)

    def _brush_radius_mm(self, t: Tool) -> float | None:
        """A stroke tool's ball radius, when it has one (the outline follows the mouse)."""
        value = self.c.tool_parameters.get(t.key, {}).get("radius_mm")
        return float(value) if value is not None else None

    def _draw_tool(self, p: QPainter, index: int) -> None:
        t = self._active()
        if t is not None:
            colour = COLOURS["tool_removes" if t.removes else "tool"]
            fill = QColor(colour)
            fill.setAlpha(60)
            if self._stroke and t.gesture is Gesture.OUTLINE:
                pts = np.asarray(self._stroke)
                x, y = self.to_widget(pts[:, 0], pts[:, 1])
                p.setPen(QPen(colour, 1.5))
                p.setBrush(fill)
                p.drawPolygon(QPolygonF([QPointF(a, b) for a, b in zip(x, y, strict=True)]))
            if self._stroke and t.gesture is Gesture.RECTANGLE:
                (c0, r0), (c1, r1) = self._stroke[0], self._stroke[-1]
                x, y = self.to_widget(np.array([c0, c1]), np.array([r0, r1]))
                p.setPen(QPen(colour, 1.5))
                p.setBrush(Qt.BrushStyle.NoBrush)
                p.drawRect(QRectF(QPointF(x.min(), y.min()), QPointF(x.max(), y.max())))
            radius = self._brush_radius_mm(t) if t.gesture is Gesture.STROKE else None
            if radius is not None and (self._mouse is not None or self._stroke):
                s, _, _ = self._scale()
                r = radius * s
                p.setPen(QPen(colour, 1.2))
                p.setBrush(Qt.BrushStyle.NoBrush)
                if self._stroke:
                    pts = np.asarray(self._stroke)
                    x, y = self.to_widget(pts[:, 0], pts[:, 1])
                    path = QPainterPath()
                    for a, b in zip(x, y, strict=True):
                        path.addEllipse(QPointF(a, b), r, r)
                    p.fillPath(path.simplified(), fill)
                if self._mouse is not None:
                    p.drawEllipse(self._mouse, r, r)
        if self.measure is not None and self.measure[0] == index:
            (c0, r0), (c1, r1) = self.measure[1], self.measure[2]
            x, y = self.to_widget(np.array([c0, c1]), np.array([r0, r1]))
            p.setPen(QPen(COLOURS["label"], 1.6))
            p.drawLine(QLineF(x[0], y[0], x[1], y[1]))
            for a, b in zip(x, y, strict=True):
                p.drawEllipse(QPointF(a, b), 3, 3)
            p.setFont(QFont(self.font().family(), 10, QFont.Weight.Bold))
            p.drawText(QPointF(x[1] + 8, y[1] - 6), f"{self.measured_mm():.1f} mm")

    def measured_mm(self) -> float:
        """Length of the measurement line on this view (0 without one)."""
        if self.measure is None:
            return 0.0
        index, a, b = self.measure
        g, vol = self.geometry_, self.c.volume
        return float(np.linalg.norm(g.mm(vol, index, *a) - g.mm(vol, index, *b)))

    def _draw_text(self, p: QPainter, index: int) -> None:
        g = self.geometry_
        p.setFont(QFont(self.font().family(), 10))
        p.setPen(COLOURS["text"])
        pos_mm = float(self.c.cursor_mm @ g.plane(self.c.volume, index)[1])
        p.drawText(QPointF(8, 18), f"{VIEW_TITLES[self.view]}  {index + 1}/{g.n_slices}  ({pos_mm:.1f} mm)")
        d = self.c.display
        p.drawText(QPointF(8, self.height() - 8), f"W {d.window:.0f}  L {d.level:.0f}")
        left, right, top, bottom = ORIENTATION_LABELS[self.view]
        p.setPen(COLOURS["label"])
        p.setFont(QFont(self.font().family(), 12, QFont.Weight.Bold))
        h, w = self.height(), self.width()
        p.drawText(QRectF(4, h / 2 - 10, 24, 20), Qt.AlignmentFlag.AlignCenter, left)
        p.drawText(QRectF(w - 28, h / 2 - 10, 24, 20), Qt.AlignmentFlag.AlignCenter, right)
        p.drawText(QRectF(w / 2 - 12, 22, 24, 20), Qt.AlignmentFlag.AlignCenter, top)
        p.drawText(QRectF(w / 2 - 12, h - 24, 24, 20), Qt.AlignmentFlag.AlignCenter, bottom)

    # --- mouse ---------------------------------------------------------------------------------
    def hover_text(self, pos: QPointF) -> str:
        """What the status bar says about the voxel under `pos`."""
        if self.c.volume is None:
            return ""
        col, row = self.to_image(pos)
        g = self.geometry_
        if not (-0.5 <= col < g.width - 0.5 and -0.5 <= row < g.height - 0.5):
            return ""
        index = self.c.slice_index(self.view)
        kji = g.voxel(index, col, row)
        hu = self.c.volume.array[kji]
        x, y, z = g.mm(self.c.volume, index, col, row)
        seg = ""
        if self.c.labelmap is not None and self.c.labelmap.mask[kji]:
            seg = " · segmented"
        return f"{hu:.0f} HU at ({x:.1f}, {y:.1f}, {z:.1f}) mm (LPS) · voxel {kji[::-1]}{seg}"

    def wheelEvent(self, e) -> None:
        if self.c.volume is None:
            return
        steps = int(np.sign(e.angleDelta().y()))
        if e.modifiers() & Qt.KeyboardModifier.ControlModifier:
            old = self.to_image(e.position())
            self.zoom = float(np.clip(self.zoom * (1.15 if steps > 0 else 1 / 1.15), 0.2, 40.0))
            new = self.to_widget(*old)
            self.pan += e.position() - QPointF(float(new[0]), float(new[1]))
            self.update()
        else:
            shift = e.modifiers() & Qt.KeyboardModifier.ShiftModifier
            self.c.step_slice(self.view, steps * (5 if shift else 1))

    def mouseDoubleClickEvent(self, _e) -> None:
        self.reset_view()

    def mousePressEvent(self, e) -> None:
        if self.c.volume is None:
            return
        self._press = e.position()
        button, mods = e.button(), e.modifiers()
        if button == Qt.MouseButton.RightButton:
            self._drag = "wl"
            self._press_wl = (self.c.display.window, self.c.display.level)
        elif button == Qt.MouseButton.MiddleButton or (
            button == Qt.MouseButton.LeftButton and mods & Qt.KeyboardModifier.ShiftModifier
        ):
            self._drag = "pan"
            self._press_pan = QPointF(self.pan)
        elif button == Qt.MouseButton.LeftButton:
            self._drag = self.c.tool
            self._left_press(e.position())

    def _left_press(self, pos: QPointF) -> None:
        tool, t = self.c.tool, self._active()
        col, row = self.to_image(pos)
        if tool == "navigate":
            self.c.set_cursor(self.mm_at(pos))
        elif tool == "measure":
            idx = self.c.slice_index(self.view)
            self.measure = (idx, (col, row), (col, row))
        elif t is not None and t.gesture is not Gesture.CLICK:
            self._stroke = [(col, row)]
        self.update()

    def mouseMoveEvent(self, e) -> None:
        pos = e.position()
        self._mouse = pos
        self.hovered.emit(self.hover_text(pos))
        if self._drag == "wl":
            d = pos - self._press
            w0, l0 = self._press_wl
            self.c.set_window(w0 + 4.0 * d.x(), l0 - 2.0 * d.y())
        elif self._drag == "pan":
            self.pan = self._press_pan + (pos - self._press)
            self.update()
        elif self._drag == "navigate":
            self.c.set_cursor(self.mm_at(pos))
        elif self._drag == "measure" and self.measure is not None:
            self.measure = (self.measure[0], self.measure[1], self.to_image(pos))
            self.update()
        elif self._drag in TOOLS and self._stroke:
            t = TOOLS[self._drag]
            col, row = self.to_image(pos)
            if t.gesture is Gesture.STROKE:  # dabs a share of the radius apart
                last, g = self._stroke[-1], self.geometry_
                dist_mm = np.hypot((col - last[0]) * g.pixel_mm[0], (row - last[1]) * g.pixel_mm[1])
                if dist_mm >= BRUSH_STEP_FRACTION * (self._brush_radius_mm(t) or 1.0):
                    self._stroke.append((col, row))
            else:
                self._stroke.append((col, row))
            self.update()
        elif (active := self._active()) is not None and active.gesture is Gesture.STROKE:
            self.update()  # the brush outline follows the mouse

    def mouseReleaseEvent(self, e) -> None:
        drag, self._drag = self._drag, None
        if drag is None or self.c.volume is None:
            return
        pos = e.position()
        stroke, self._stroke = self._stroke, []
        index = self.c.slice_index(self.view)
        moved = (pos - self._press).manhattanLength() > 3
        t = TOOLS.get(drag)
        if t is not None:
            gesture = self._gesture(t, stroke, pos, moved, index)
            if gesture is not None:
                self.c.gesture(t.name, gesture)
        self.update()

    def _gesture(
        self, t: Tool, stroke: list[tuple[float, float]], pos: QPointF, moved: bool, index: int
    ) -> GestureInput | None:
        """What the mouse did with a tool, in patient mm; None when it was not that tool's gesture."""
        g, vol = self.geometry_, self.c.volume
        direction = tuple(float(v) for v in g.view_direction(vol))
        points = [g.mm(vol, index, col, row) for col, row in stroke]
        if t.gesture is Gesture.CLICK:
            return None if moved else GestureInput([self.mm_at(pos).tolist()], view_direction=direction)
        if t.gesture is Gesture.STROKE:
            return GestureInput(points, view_direction=direction) if points else None
        if t.gesture is Gesture.OUTLINE:
            return GestureInput(points, view_direction=direction) if len(points) >= 3 else None
        if t.gesture is Gesture.RECTANGLE and len(points) >= 2 and moved:
            normal_axis = int(np.argmax(np.abs(g.plane(vol, index)[1])))
            return GestureInput([points[0], points[-1]], view_direction=direction, normal_axis=normal_axis)
        return None

    def leaveEvent(self, _e) -> None:
        self._mouse = None
        self.hovered.emit("")
        self.update()
