"""Provenance of a results file: the commit, the command, the config's hash, the machine, the date.

Every writer of a committed result (``gpsvwo bench``'s ``results.json`` and the scripts under
``benchmarks/``) stores :func:`provenance` under the key :data:`PROVENANCE_KEY`::

    "provenance": {"commit": "0a1b2c3…", "dirty": false, "dirty_files": [],
                   "command": "python benchmarks/appendix_riccati.py",
                   "config_sha256": "5d41…", "machine": {...}, "date": "2027-01-02T10:00:00Z",
                   "cpu_s": 12.3, "wall_s": 8.1}

- ``commit``: ``git rev-parse HEAD`` of the checkout the code was imported from (``None``
  outside a git checkout, e.g. an installed package); ``dirty``: whether that checkout had
  changes outside the results folders (:data:`RESULT_PATHS`, which a run writes itself), and
  ``dirty_files`` the first of them.
- ``command``: the command line as typed from the repository root (``python SCRIPT ...``,
  ``gpsvwo bench ...``).
- ``config_sha256``: :func:`config_sha256` of the effective configuration the writer passes
  (a config dataclass, or a mapping of them and of plain values, e.g. a script's arguments
  and the root :class:`gpsvwo.run_config.Config` its runs start from).
- ``machine``: :func:`machine` (CPU count, architecture, platform, Python and the numerical
  libraries' versions, the load average at the time of writing).
- ``cpu_s``, ``wall_s``: :func:`process_times` when the record is written, i.e. what the run
  cost (not required: ``None`` where the platform does not tell).

:func:`missing_fields` says which of :data:`FIELDS` a record lacks, which is what
``python -m benchmarks`` and the tests check. Cheap to import (standard library only).
"""

from __future__ import annotations

import datetime
import hashlib
import importlib.metadata
import json
import os
import platform
import shlex
import subprocess
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from gpsvwo.outputs import plain

__all__ = ["FIELDS", "PROVENANCE_KEY", "RESULT_PATHS", "command_line", "config_sha256",
           "git_state", "machine", "missing_fields", "process_times", "provenance", "repo_root"]

#: The key a results file stores its provenance under.
PROVENANCE_KEY = "provenance"
#: The fields a complete provenance has (``commit`` must be a commit, not ``None``).
FIELDS: tuple[str, ...] = ("commit", "dirty", "command", "config_sha256", "machine", "date")
#: Paths (from the repository root) a benchmark writes: changes there do not make the
#: checkout dirty for :func:`git_state`.
RESULT_PATHS: tuple[str, ...] = ("benchmarks/results", "docs/results.md")
#: The distributions whose versions :func:`machine` records, by the name it records them as.
_LIBRARIES: dict[str, tuple[str, ...]] = {
    "numpy": ("numpy",), "scipy": ("scipy",), "gtsam": ("gtsam",),
    "opencv": ("opencv-python-headless", "opencv-python", "opencv-contrib-python",
               "opencv-contrib-python-headless"),
}


def repo_root() -> Path | None:
    """The git checkout this package was imported from, or ``None`` (an installed package)."""
    root = Path(__file__).resolve().parents[1]
    return root if (root / ".git").exists() else None


def git_state(root: Path | None = None, max_files: int = 20) -> dict[str, Any]:
    """``{"commit", "dirty", "dirty_files"}`` of the checkout ``root`` (default :func:`repo_root`).

    ``dirty`` counts tracked changes and untracked files outside :data:`RESULT_PATHS`;
    ``dirty_files`` lists at most ``max_files`` of them. Outside a git checkout, or without
    git, every value is ``None``.
    """
    root = repo_root() if root is None else root
    none: dict[str, Any] = {"commit": None, "dirty": None, "dirty_files": None}
    if root is None:
        return none
    excludes = [f":(exclude){p}" for p in RESULT_PATHS]
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, text=True,
                              capture_output=True, check=True).stdout.strip()
        status = subprocess.run(["git", "status", "--porcelain", "--", ".", *excludes],
                                cwd=root, text=True, capture_output=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return none
    files = [ln[3:] for ln in status.splitlines() if ln.strip()]
    return {"commit": head or None, "dirty": bool(files), "dirty_files": files[:max_files]}


def command_line(argv: Sequence[str] | None = None, root: Path | None = None) -> str:
    """``argv`` (default ``sys.argv``) as the command typed at the repository root.

    A script is ``python PATH`` with ``PATH`` relative to the checkout when it lies inside it;
    the ``gpsvwo`` entry point (or ``python -m gpsvwo``) is ``gpsvwo``.
    """
    args = [str(a) for a in (sys.argv if argv is None else argv)]
    if not args:
        return ""
    first = Path(args[0])
    root = repo_root() if root is None else root
    if first.name == "gpsvwo" or (first.name == "__main__.py" and first.parent.name == "gpsvwo"):
        head = ["gpsvwo"]
    else:
        shown = str(first)
        if root is not None and first.is_absolute():
            try:
                shown = str(first.resolve().relative_to(root))
            except ValueError:
                pass
        head = ["python", shown] if first.suffix == ".py" else [shown]
    return shlex.join([*head, *args[1:]])


def config_sha256(config: Any) -> str:
    """sha256 of the canonical JSON of ``config`` (sorted keys, no spaces).

    ``config`` is a config dataclass (e.g. :class:`gpsvwo.run_config.Config`), a mapping of
    such and of plain values, or ``None``; the hash is the same for equal configurations,
    whatever their key order.
    """
    text = json.dumps(plain(config, nonfinite="keep"), sort_keys=True, separators=(",", ":"),
                      ensure_ascii=False, allow_nan=True)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _version(dists: Sequence[str]) -> str | None:
    for d in dists:
        try:
            return importlib.metadata.version(d)
        except importlib.metadata.PackageNotFoundError:
            continue
    return None


def machine() -> dict[str, Any]:
    """CPU count, architecture, platform, Python and the numerical libraries' versions.

    The OpenCV version is the imported ``cv2``'s when it has been imported (a build of
    one's own need not be a distribution), else the installed distribution's.
    """
    info: dict[str, Any] = {"cpus": os.cpu_count(), "arch": platform.machine(),
                            "platform": platform.platform(), "python": platform.python_version()}
    for name, dists in _LIBRARIES.items():
        info[name] = _version(dists)
    cv2 = sys.modules.get("cv2")
    if cv2 is not None and getattr(cv2, "__version__", None):
        info["opencv"] = str(cv2.__version__)
    try:
        info["load_average"] = [round(v, 2) for v in os.getloadavg()]
    except OSError:
        info["load_average"] = None
    return info


def process_times() -> dict[str, float | None]:
    """CPU seconds of this process and of its finished children, and wall seconds since it
    started (``None`` where the platform does not tell: ``resource`` and ``/proc`` are POSIX
    and Linux)."""
    out: dict[str, float | None] = {"cpu_s": None, "wall_s": None}
    try:
        import resource

        me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(
            resource.RUSAGE_CHILDREN)
        out["cpu_s"] = round(me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime, 2)
    except (ImportError, OSError):
        pass
    try:
        stat = Path("/proc/self/stat").read_text().rsplit(")", 1)[1].split()
        start_s = int(stat[19]) / os.sysconf("SC_CLK_TCK")  # field 22: starttime
        uptime_s = float(Path("/proc/uptime").read_text().split()[0])
        out["wall_s"] = round(max(uptime_s - start_s, 0.0), 2)
    except (OSError, ValueError, IndexError, AttributeError):
        pass
    return out


def provenance(config: Any = None, argv: Sequence[str] | None = None,
               root: Path | None = None) -> dict[str, Any]:
    """The provenance record of a results file written now (see the module's docstring).

    Args:
        config: the effective configuration (hashed by :func:`config_sha256`).
        argv: the command line (default ``sys.argv``).
        root: the git checkout (default :func:`repo_root`).
    """
    root = repo_root() if root is None else root
    git = git_state(root)
    return {"commit": git["commit"], "dirty": git["dirty"], "dirty_files": git["dirty_files"],
            "command": command_line(argv, root), "config_sha256": config_sha256(config),
            "machine": machine(),
            "date": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
            **process_times()}


def missing_fields(record: Any) -> list[str]:
    """The :data:`FIELDS` that ``record[PROVENANCE_KEY]`` lacks (all of them without one).

    A field counts as missing when it is absent or ``None`` (``dirty: False`` is present).
    """
    prov = record.get(PROVENANCE_KEY) if isinstance(record, Mapping) else None
    if not isinstance(prov, Mapping):
        return list(FIELDS)
    return [f for f in FIELDS if prov.get(f) is None]
