"""The one palette of every gpsvwo figure: a colour per method, a line style per back-end.

Every figure that :mod:`gpsvwo.evaluation.plots` draws (so every plot of ``gpsvwo bench``,
``gpsvwo demo`` and ``gpsvwo eval --plot``) takes its colours from :func:`style`, so that a
method has the same colour in every figure of every run:

* the ground truth is black, the consumer GPS grey (no method is drawn grey or black);
* each variant has one colour: ``VWO`` blue, ``GPS-VWO-fixed`` green, ``GPS-VWO`` red;
* the back-end is the line style: ``msckf`` solid, ``smoother`` dashed, any other dotted;
* a label outside this scheme gets a colour of its own from :data:`OTHER_COLORS`, picked
  by a checksum of the label, so that it too is the same in every figure.

Labels are the bench's: ``"GPS"``, ``"ground truth"``, ``"VWO"`` or ``"GPS-VWO (smoother)"``
(``VARIANT (BACKEND)``); the variant's CLI names (``gps-vwo-fixed``) work too. No
matplotlib is imported here.
"""

from __future__ import annotations

import re
import zlib
from dataclasses import dataclass

__all__ = ["BACKEND_LINESTYLES", "GPS_COLOR", "GROUND_TRUTH_COLOR", "LineStyle",
           "OTHER_COLORS", "OUTAGE_COLOR", "VARIANT_COLORS", "style"]

GROUND_TRUTH_COLOR = "#000000"
#: The consumer GPS: grey, a colour no method uses.
GPS_COLOR = "#8c8c8c"
#: Shading of the GPS outages (pale yellow, as the paper's Fig. 6).
OUTAGE_COLOR = "#fbe7a1"
#: One colour per variant (matplotlib's tab:blue, tab:green, tab:red).
VARIANT_COLORS: dict[str, str] = {"VWO": "#1f77b4", "GPS-VWO-fixed": "#2ca02c",
                                  "GPS-VWO": "#d62728"}
#: One line style per back-end; any other back-end is dotted.
BACKEND_LINESTYLES: dict[str, str] = {"msckf": "-", "smoother": "--"}
#: Colours for any other label (tab:purple, brown, pink, cyan, olive, orange).
OTHER_COLORS: tuple[str, ...] = ("#9467bd", "#8c564b", "#e377c2", "#17becf", "#bcbd22",
                                 "#ff7f0e")

_SLUGS = {"vwo": "VWO", "gps-vwo-fixed": "GPS-VWO-fixed", "gps-vwo": "GPS-VWO"}
_LABEL = re.compile(r"^(?P<method>.*?)(?:\s*\((?P<backend>[^()]+)\))?$")


@dataclass(frozen=True)
class LineStyle:
    """How one label is drawn.

    Attributes:
        color: matplotlib colour (hex).
        linestyle: matplotlib line style (``-``, ``--``, ``:``).
        linewidth: line width, points.
    """

    color: str
    linestyle: str = "-"
    linewidth: float = 1.0

    def kwargs(self) -> dict[str, object]:
        """``color``, ``linestyle`` and ``linewidth`` for ``Axes.plot``."""
        return {"color": self.color, "linestyle": self.linestyle, "linewidth": self.linewidth}


def style(label: str) -> LineStyle:
    """The colour, line style and width of ``label`` in every figure (see the module)."""
    text = label.strip()
    if text.lower() == "ground truth":
        return LineStyle(GROUND_TRUTH_COLOR, "-", 1.6)
    if text == "GPS" or text.startswith(("GPS ", "GPS(")):
        return LineStyle(GPS_COLOR, "-", 0.8)
    m = _LABEL.match(text)
    method = m.group("method").strip() if m else text
    backend = (m.group("backend") or "").strip() if m else ""
    method = _SLUGS.get(method, method)
    if method in VARIANT_COLORS:
        ls = BACKEND_LINESTYLES.get(backend, ":") if backend else "-"
        return LineStyle(VARIANT_COLORS[method], ls, 1.1)
    return LineStyle(OTHER_COLORS[zlib.crc32(text.encode("utf-8")) % len(OTHER_COLORS)], "-",
                     1.0)
