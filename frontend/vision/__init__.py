"""The visual front-end: camera model wrapper, KLT tracker, simulated tracker, feature database."""

from __future__ import annotations

from frontend.vision.camera import CameraModel
from frontend.vision.database import FeatureDatabase, Track
from frontend.vision.klt import KltConfig, KltStats, KltTracker
from frontend.vision.sim_tracker import SimTracker
from frontend.vision.summary import TrackingReport, TrackingSummary

__all__ = ["CameraModel", "FeatureDatabase", "KltConfig", "KltStats", "KltTracker",
           "SimTracker", "Track", "TrackingReport", "TrackingSummary"]
