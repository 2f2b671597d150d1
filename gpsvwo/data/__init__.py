"""Data shipped with the package: a small KAIST-format sample (see README.md here)."""

from __future__ import annotations

from pathlib import Path

#: Folder name of the shipped KAIST-format sample.
SAMPLE_NAME = "sample_plaza1"


def sample_dataset_path() -> Path:
    """Path of the KAIST-format sample folder installed with gpsvwo."""
    return Path(__file__).resolve().parent / SAMPLE_NAME
