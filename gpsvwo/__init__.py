"""gpsvwo: GPS-aided visual-wheel odometry (an MSCKF and a GTSAM smoother, one front-end).

Importing this package is cheap: it pulls in neither the pipeline nor gtsam nor OpenCV.
"""

from __future__ import annotations

__version__ = "0.1.0"

__all__ = ["__version__"]
