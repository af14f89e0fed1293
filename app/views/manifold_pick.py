"""Picking on the manifold view: a left press and release without a drag (read from the render
window interactor itself; pyvista puts the release observer on the interactor style) picks a
centroid (selects its state) or a corpus frame (plays its sentence from there)."""

from __future__ import annotations

__all__ = ["PickingMixin"]


class PickingMixin:
    """Picking for :class:`app.views.manifold.ManifoldView` (needs ``plotter``, ``overlay``,
    ``actors``, ``meshes``, ``session``)."""

    def _event_position(self) -> tuple[int, int]:
        x, y = self.plotter.iren.interactor.GetEventPosition()
        return int(x), int(y)

    def _on_press(self, _obj, _ev) -> None:
        self._press = self._event_position()

    def _on_release(self, _obj, _ev) -> None:
        if self._press is None:
            return
        x, y = self._event_position()
        px, py = self._press
        self._press = None
        if abs(x - px) + abs(y - py) <= 3:
            self.pick_display(x, y)

    def pick_display(self, x: int, y: int) -> bool:
        """Pick at display (VTK) pixel ``(x, y)``: a centroid selects its state, a point seeks its frame."""
        import vtk

        if self.session.model is None:
            return False
        for name, renderer in (("centroids", self.overlay), ("points", self.plotter.renderer)):
            a = self.actors.get(name)
            if a is None or not a.GetVisibility():
                continue
            picker = vtk.vtkPointPicker()
            picker.SetTolerance(0.006 if name == "centroids" else 0.008)
            picker.PickFromListOn()
            picker.AddPickList(a)
            if picker.Pick(x, y, 0, renderer) and picker.GetPointId() >= 0:
                pid = int(picker.GetPointId())
                if name == "centroids":
                    self.session.select_state(pid)
                else:
                    self.pick_frame(pid)
                return True
        return False

    def pick_frame(self, frame: int) -> None:
        """What picking corpus frame ``frame`` does: seek there and select its state."""
        s = self.session
        if s.model is None:
            return
        s.select_state(int(s.model.states.labels_[frame]))
        if s.corpus is not None and s.corpus.n_frames == s.model.n_frames:
            s.seek_corpus_frame(frame)
        else:
            s.selected_frame = int(frame)

    def display_position(self, index: int, name: str = "points") -> tuple[int, int]:
        """Display pixel of point ``index`` of ``points`` (corpus frames) or ``centroids`` (states), for
        tests and scripted clicks."""
        r = self.plotter.renderer
        p = self.meshes[name].points[index]
        r.SetWorldPoint(float(p[0]), float(p[1]), float(p[2]), 1.0)
        r.WorldToDisplay()
        x, y, _ = r.GetDisplayPoint()
        return int(round(x)), int(round(y))
