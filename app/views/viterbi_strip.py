"""The strip under the Viterbi debugger's heatmaps: what weighed the audio, and what live mode shed.

Two per-frame quantities on one time axis (linked to the heatmaps'):

- the *confidence in the audio* (``trace.confidence``, 0-1, a cyan curve): the weight of the acoustic
  evidence against the phonetic prior in S^d (:mod:`vsynth.synthesis.prior`); absent when there is no
  prior term (live mode, ``prior_weight`` 0);
- the *path certainty* (``trace.certainty``, 0-1, a magenta curve, the path's colour): the posterior of the
  path's state at each frame, where MLPG follows the state posteriors (``posterior_temperature``); low where it
  blends several states; absent when MLPG followed the path alone;
- a live run's *shed frames* (``trace.shed``, levels 1-3 of :data:`vsynth.live.shed.SHED_STEPS`), as
  bars along the strip's bottom: yellow not rendered, orange coarse search, red no search.
"""

from __future__ import annotations

import numpy as np
import pyqtgraph as pg

from app.view_data import runs

__all__ = ["CERTAINTY_COLOUR", "CONFIDENCE_COLOUR", "SHED_COLOURS", "EvidenceStrip"]

CONFIDENCE_COLOUR = "#4cc9f0"  # the confidence in the audio (weight of the acoustic evidence in S^d)
CERTAINTY_COLOUR = "#ff44cc"  # the path certainty: the posterior of the (magenta) path's state
SHED_COLOURS = {1: "#f0e442", 2: "#e69f00", 3: "#d55e00"}  # live mode's shed levels (vsynth.live.shed)
_HEIGHT_PX = 48
_SHED_TOP = 0.18  # the shed bars' height on the strip's 0-1 scale


class EvidenceStrip:
    """A plot in row ``row`` of ``layout`` (a pyqtgraph GraphicsLayout), x-linked to ``link``."""

    def __init__(self, layout, *, row: int, link):
        p = layout.addPlot(row=row, col=0)
        p.setMenuEnabled(False)
        p.hideButtons()
        p.setMouseEnabled(x=False, y=False)
        p.setMaximumHeight(_HEIGHT_PX)
        p.setLabel("left", "conf.")  # 0-1, as its two ticks say
        p.getAxis("left").setWidth(34)
        p.getAxis("left").setTicks([[(0.0, "0"), (1.0, "1")]])
        p.getAxis("bottom").setStyle(showValues=False)  # the S^D plot above carries the time axis
        p.getAxis("bottom").setHeight(4)
        p.setYRange(0.0, 1.0, padding=0.05)
        p.setXLink(link)
        self.plot = p
        p.setTitle(" ", size="7pt")
        p.layout.setRowFixedHeight(0, 12)  # its title one small line high
        self.curve = pg.PlotDataItem(pen=pg.mkPen(CONFIDENCE_COLOUR, width=1.5))
        p.addItem(self.curve)
        self.certainty_curve = pg.PlotDataItem(pen=pg.mkPen(CERTAINTY_COLOUR, width=1.0))
        p.addItem(self.certainty_curve)
        self.shed_bars = pg.BarGraphItem(x0=[], x1=[], y0=[], y1=[])
        p.addItem(self.shed_bars)
        self.set(None, None, 60.0)

    def set(self, confidence, shed, fps: float, certainty=None) -> str:
        """Show one trace's ``confidence`` [L], ``shed`` levels [L] and path ``certainty`` [L] (each may be None);
        returns the shed summary ("" when nothing was shed), which the caller puts in S^D's title."""
        c = np.zeros(0, np.float32) if confidence is None else np.asarray(confidence, np.float32)
        self.curve.setData((np.arange(len(c)) + 0.5) / fps, c)
        prior = len(c) and not np.allclose(c, 1.0)
        title = ("confidence in the audio (acoustic evidence vs the phonetic prior"
                 + (f"; mean {float(c.mean()):.2f})" if prior else ": no prior term)"))
        g = np.zeros(0, np.float32) if certainty is None else np.asarray(certainty, np.float32)
        if len(g) and not np.allclose(g, 1.0):  # MLPG followed the state posteriors: both, in as few words
            self.certainty_curve.setData((np.arange(len(g)) + 0.5) / fps, g)
            title = ((f"confidence in the audio, mean {float(c.mean()):.2f}" if prior else "no prior term")
                     + f" · path certainty, mean {float(g.mean()):.2f}")
        else:
            self.certainty_curve.setData([], [])
        levels = np.zeros(0, np.int64) if shed is None else np.asarray(shed, np.int64)
        summary = ""
        if levels.any():
            from vsynth.live.shed import SHED_STEPS

            a, b, v = runs(levels)
            keep = v > 0
            a, b, v = a[keep], b[keep], v[keep]
            self.shed_bars.setOpts(x0=a / fps, x1=b / fps, y0=np.zeros(len(a)), y1=np.full(len(a), _SHED_TOP),
                                   brushes=[pg.mkBrush(SHED_COLOURS.get(int(x), "#ffffff")) for x in v],
                                   pen=pg.mkPen(None))
            summary = ", ".join(f"{int((levels >= st.level).sum())} {st.name}" for st in SHED_STEPS)
            title += f"; live frames shed: {summary}"
        else:
            self.shed_bars.setOpts(x0=[], x1=[], y0=[], y1=[])
        self.plot.setTitle(title, size="7pt", color="#c8ccd4")
        return summary

    def shed_runs(self) -> int:
        return len(self.shed_bars.opts["x0"])
