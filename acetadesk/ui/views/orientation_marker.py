"""Patient-orientation letters on the 3D view, as a radiology viewer shows them, and the kept side.

At the middle of each edge of the view a large letter says which way of the patient lies there
(R/L, A/P, S/I; two letters when the view is oblique), following the camera as it turns. After a
separation the kept side is named in large letters at the bottom ("patient's LEFT hemipelvis
kept") and its edge letter is drawn in the same colour, so that the side can be read off the
picture itself, not only from the tiny axes triad.
"""

from __future__ import annotations

import numpy as np

AXIS_LETTERS = (("L", "R"), ("P", "A"), ("S", "I"))
"""LPS: +x is the patient's left, +y posterior, +z superior; the letter for + and for -."""
SECOND_LETTER_SHARE = 0.38
"""A second letter is added when the edge's direction leans this much (about 22 degrees) to it."""
EDGE_FONT_PX = 34
KEPT_FONT_PX = 26
EDGE_COLOUR = (0.85, 0.88, 0.92)
KEPT_COLOUR = (1.0, 0.84, 0.25)


def direction_letters(vector) -> str:
    """The patient direction of a unit vector in LPS mm: 'L', 'RA', 'S'..."""
    v = np.asarray(vector, dtype=float)
    v = v / (np.linalg.norm(v) + 1e-12)
    order = np.argsort(-np.abs(v))
    letters = ""
    for rank, axis in enumerate(order[:2]):
        if rank == 1 and abs(v[axis]) < SECOND_LETTER_SHARE:
            break
        plus, minus = AXIS_LETTERS[axis]
        letters += plus if v[axis] > 0 else minus
    return letters


def edge_letters(view_direction, view_up) -> dict[str, str]:
    """Letters for the right, left, top and bottom edges of a view looking along `view_direction`
    (from the camera to its focal point) with `view_up` up."""
    d = np.asarray(view_direction, dtype=float)
    up = np.asarray(view_up, dtype=float)
    d = d / (np.linalg.norm(d) + 1e-12)
    up = up - (up @ d) * d
    up = up / (np.linalg.norm(up) + 1e-12)
    right = np.cross(d, up)  # screen right, for a camera looking along d with up up
    return {
        "right": direction_letters(right),
        "left": direction_letters(-right),
        "top": direction_letters(up),
        "bottom": direction_letters(-up),
    }


def kept_caption(side: str | None) -> str:
    """The large caption of the kept side ('' when nothing was separated)."""
    return f"patient's {side.upper()} hemipelvis kept" if side else ""


class OrientationMarker:
    """Four edge letters and the kept-side caption as VTK 2D text on a renderer."""

    def __init__(self, renderer) -> None:
        import vtk

        self.renderer = renderer
        self.kept_side: str | None = None
        self.actors: dict[str, vtk.vtkTextActor] = {}
        places = {
            "right": (
                (0.985, 0.5),
                2,
                1,
            ),  # position (normalised viewport), horizontal, vertical justification
            "left": ((0.015, 0.5), 0, 1),
            "top": ((0.5, 0.975), 1, 2),
            "bottom": ((0.5, 0.075), 1, 0),
            "kept": ((0.5, 0.015), 1, 0),
        }
        for name, ((x, y), horizontal, vertical) in places.items():
            actor = vtk.vtkTextActor()
            prop = actor.GetTextProperty()
            prop.SetFontSize(KEPT_FONT_PX if name == "kept" else EDGE_FONT_PX)
            prop.SetBold(True)
            prop.SetColor(*(KEPT_COLOUR if name == "kept" else EDGE_COLOUR))
            prop.SetShadow(True)
            prop.SetJustification(horizontal)
            prop.SetVerticalJustification(vertical)
            actor.GetPositionCoordinate().SetCoordinateSystemToNormalizedViewport()
            actor.GetPositionCoordinate().SetValue(x, y)
            actor.SetPickable(False)
            renderer.AddViewProp(actor)
            self.actors[name] = actor
        self.update()

    def set_visible(self, shown: bool) -> None:
        """Show the letters (patient space) or hide them (the printer's bed)."""
        for actor in self.actors.values():
            actor.SetVisibility(shown)

    def set_kept_side(self, side: str | None) -> None:
        """Name the kept hemipelvis ('left'/'right') or nothing."""
        self.kept_side = side
        self.update()

    def texts(self) -> dict[str, str]:
        """What each text shows now (for tests)."""
        return {name: actor.GetInput() or "" for name, actor in self.actors.items()}

    def update(self, *_args) -> None:
        """Follow the camera (a camera observer calls this before each render)."""
        cam = self.renderer.GetActiveCamera()
        direction = np.asarray(cam.GetFocalPoint()) - np.asarray(cam.GetPosition())
        if not np.any(direction):
            return
        letters = edge_letters(direction, cam.GetViewUp())
        kept_letter = {"left": "L", "right": "R"}.get(self.kept_side or "", "")
        for edge, text in letters.items():
            actor = self.actors[edge]
            if actor.GetInput() != text:
                actor.SetInput(text)
            colour = KEPT_COLOUR if kept_letter and text.startswith(kept_letter) else EDGE_COLOUR
            actor.GetTextProperty().SetColor(*colour)
        caption = kept_caption(self.kept_side)
        if self.actors["kept"].GetInput() != caption:
            self.actors["kept"].SetInput(caption)
