"""The visual front-end: camera model wrapper, KLT tracker, simulated tracker, feature database."""

from __future__ import annotations

from gpsvwo.frontend.vision.camera import CameraModel
from gpsvwo.frontend.vision.database import FeatureDatabase, Track
from gpsvwo.frontend.vision.klt import KltConfig, KltStats, KltTracker
from gpsvwo.frontend.vision.sim_tracker import SimTracker
from gpsvwo.frontend.vision.summary import TrackingReport, TrackingSummary

__all__ = ["CameraModel", "FeatureDatabase", "KltConfig", "KltStats", "KltTracker",
           "SimTracker", "Track", "TrackingReport", "TrackingSummary"]
