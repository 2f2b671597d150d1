"""Evaluation plots as PNGs: aligned trajectories (Fig. 5), error vs time (Fig. 6), yaw (Fig. 4).

matplotlib is imported only when a plot is drawn, and only its object-oriented API with the
Agg canvas is used: no ``pyplot``, no global backend switch, no window, safe in worker
processes. Every ``plot_*`` function writes one PNG and returns its path; the ``*_figure``
function of the same name returns the figure instead (to add to it, or to check it). Every
colour and line style comes from :mod:`gpsvwo.evaluation.palette` (one colour per method in
every figure; the GPS grey, the ground truth black).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, TypeAlias

import numpy as np
from numpy.typing import ArrayLike

from gpsvwo.evaluation.metrics import AteResult, ErrorSeries
from gpsvwo.evaluation.palette import GPS_COLOR, OUTAGE_COLOR, style
from gpsvwo.types import Trajectory

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

PathLike = str | os.PathLike[str]
YawCurve: TypeAlias = tuple[ArrayLike, ArrayLike] | tuple[ArrayLike, ArrayLike, ArrayLike]

__all__ = ["distance_error_figure", "error_ylim", "extrinsic_yaw_figure", "plot_ate",
           "plot_distance_error", "plot_extrinsic_yaw", "plot_trajectories",
           "trajectories_figure"]

_DPI = 120


def _figure(width_in: float, height_in: float) -> Figure:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig: Figure, path: PathLike, dpi: int) -> Path:
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi, format="png")
    return out


def _as_trajectory(t: Trajectory | AteResult) -> Trajectory:
    return t.aligned if isinstance(t, AteResult) else t


def _xy_axes(ax: Axes, reference: Trajectory | None,
             estimates: Mapping[str, Trajectory | AteResult],
             gps_xy: ArrayLike | None) -> None:
    if gps_xy is not None:
        g = np.asarray(gps_xy, dtype=np.float64).reshape(-1, 2)
        ax.scatter(g[:, 0], g[:, 1], s=4, c=GPS_COLOR, alpha=0.6, label="GPS",
                   linewidths=0)
    if reference is not None and len(reference):
        ax.plot(reference.p_A_B[:, 0], reference.p_A_B[:, 1], label="ground truth",
                **style("ground truth").kwargs())
    for name, est in estimates.items():
        tr = _as_trajectory(est)
        ax.plot(tr.p_A_B[:, 0], tr.p_A_B[:, 1], label=name, **style(name).kwargs())
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, lw=0.3)
    ax.legend(loc="best", fontsize="small")


def plot_trajectories(path: PathLike, reference: Trajectory | None,
                      estimates: Mapping[str, Trajectory | AteResult], *,
                      gps_xy: ArrayLike | None = None, title: str | None = None,
                      dpi: int = _DPI) -> Path:
    """Top view (east-north) of the ground truth and aligned estimates (paper Fig. 5).

    Args:
        path: output PNG.
        reference: the ground truth in E (drawn black), or None.
        estimates: label -> trajectory in E, or an :class:`AteResult` (its aligned estimate
            is drawn).
        gps_xy: optional (K, 2) GPS positions in E, m, drawn as dots.
        title: figure title.
        dpi: resolution.

    Returns:
        the PNG path.
    """
    return _save(trajectories_figure(reference, estimates, gps_xy=gps_xy, title=title),
                 path, dpi)


def trajectories_figure(reference: Trajectory | None,
                        estimates: Mapping[str, Trajectory | AteResult], *,
                        gps_xy: ArrayLike | None = None, title: str | None = None) -> Figure:
    """The figure :func:`plot_trajectories` saves (a matplotlib ``Figure`` on an Agg canvas)."""
    fig = _figure(7.0, 6.0)
    ax = fig.add_subplot(1, 1, 1)
    _xy_axes(ax, reference, estimates, gps_xy)
    if title:
        ax.set_title(title)
    return fig


def _shade(ax: Axes, outages: Sequence[tuple[int, int]], t0_ns: int, label: str) -> None:
    for k, (a, b) in enumerate(outages):
        ax.axvspan((a - t0_ns) * 1e-9, (b - t0_ns) * 1e-9, color=OUTAGE_COLOR, zorder=0,
                   label=label if k == 0 else None)


def _series(s: ErrorSeries | AteResult, t0_ns: int) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(s, AteResult):
        return (s.stamps_ns - t0_ns) * 1e-9, s.errors
    return (s.stamps_ns - t0_ns) * 1e-9, s.error_m


def break_gaps(t: ArrayLike, y: ArrayLike, *, min_gap_s: float = 2.0,
               median_factor: float = 10.0) -> tuple[np.ndarray, np.ndarray]:
    """``(t, y)`` with a NaN inserted in every gap, so that a plotted line breaks there.

    A gap is a step longer than both ``min_gap_s`` and ``median_factor`` times the median
    step: an outage of the GPS is then drawn as no data, not as a straight ramp from the
    last fix before it to the first one after.
    """
    t = np.asarray(t, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if t.size < 3:
        return t, y
    dt = np.diff(t)
    limit = max(min_gap_s, median_factor * float(np.median(dt)))
    cut = np.flatnonzero(dt > limit) + 1
    if not cut.size:
        return t, y
    return (np.insert(t, cut, (t[cut - 1] + t[cut]) / 2), np.insert(y, cut, np.nan))


def error_ylim(method_errors: Sequence[ArrayLike], gps_errors: ArrayLike | None = None, *,
               margin: float = 1.15) -> float | None:
    """Top of the error axis that shows every method whole and clips only GPS spikes, m.

    ``margin × max(largest method error, median GPS error)``: every method's curve fits,
    and so does the GPS's typical level, while a multipath jump of tens of metres runs off
    the top (the plot then says so). None (matplotlib's own limits) without a method.
    """
    tops = [float(np.nanmax(e)) for e in (np.asarray(x, dtype=np.float64) for x in
                                          method_errors) if e.size and np.any(np.isfinite(e))]
    if not tops:
        return None
    top = max(tops)
    if gps_errors is not None:
        g = np.asarray(gps_errors, dtype=np.float64)
        g = g[np.isfinite(g)]
        if g.size:
            top = max(top, float(np.median(g)))
    return margin * top if top > 0 else None


def plot_distance_error(path: PathLike, series: Mapping[str, ErrorSeries | AteResult], *,
                        outages: Sequence[tuple[int, int]] = (), t0_ns: int | None = None,
                        title: str | None = None, log_y: bool = False,
                        dpi: int = _DPI) -> Path:
    """Position error over time with GPS outages shaded (paper Fig. 6).

    The error axis ends at :func:`error_ylim` (linear axis): every method's curve is whole;
    GPS errors above it (multipath jumps) are clipped, and the GPS's legend entry says at
    what value and how large the largest was.

    Args:
        path: output PNG.
        series: label -> :class:`ErrorSeries` (see
            :func:`gpsvwo.evaluation.metrics.distance_error_series`) or :class:`AteResult`;
            the label ``"GPS"`` is the consumer GPS, every other one a method.
        outages: ``(t_begin_ns, t_end_ns)`` intervals to shade, e.g. from
            :func:`gpsvwo.evaluation.metrics.gps_outages` with ``min_duration_s=20``.
        t0_ns: time origin of the x axis (default: the earliest ``t0_ns``/first stamp).
        title: figure title.
        log_y: logarithmic error axis (nothing clipped).
        dpi: resolution.

    Returns:
        the PNG path.
    """
    return _save(distance_error_figure(series, outages=outages, t0_ns=t0_ns, title=title,
                                       log_y=log_y), path, dpi)


def distance_error_figure(series: Mapping[str, ErrorSeries | AteResult], *,
                          outages: Sequence[tuple[int, int]] = (), t0_ns: int | None = None,
                          title: str | None = None, log_y: bool = False) -> Figure:
    """The figure :func:`plot_distance_error` saves (a matplotlib ``Figure``)."""
    if t0_ns is None:
        starts = [int(s.t0_ns) if isinstance(s, ErrorSeries) else int(s.stamps_ns[0])
                  for s in series.values() if len(s.stamps_ns)]
        t0_ns = min(starts) if starts else 0
    data = {name: _series(s, t0_ns) for name, s in series.items()}
    gps = data.get("GPS")
    top = None if log_y else error_ylim([e for n, (_, e) in data.items() if n != "GPS"],
                                        None if gps is None else gps[1])
    fig = _figure(8.0, 3.6)
    ax = fig.add_subplot(1, 1, 1)
    _shade(ax, outages, t0_ns, "GPS outage")
    for name, (t, e) in data.items():
        label = name
        if name == "GPS" and top is not None and e.size and np.nanmax(e) > top:
            label = f"GPS (clipped at {top:.1f} m; max {np.nanmax(e):.1f} m)"
        t, e = break_gaps(t, e)
        ax.plot(t, e, label=label, **style(name).kwargs())
    ax.set_xlabel("time [s]")
    ax.set_ylabel("position error [m]")
    if log_y:
        ax.set_yscale("log")
    elif top is not None:
        ax.set_ylim(0.0, top)
    ax.grid(True, lw=0.3)
    ax.legend(loc="best", fontsize="small")
    if title:
        ax.set_title(title)
    return fig


def plot_extrinsic_yaw(path: PathLike, curves: Mapping[str, YawCurve], *,
                       t0_ns: int | None = None, truth_rad: float | None = None,
                       outages: Sequence[tuple[int, int]] = (), title: str | None = None,
                       dpi: int = _DPI) -> Path:
    """Extrinsic yaw minus its initial value over time (paper Fig. 4).

    Args:
        path: output PNG.
        curves: label -> ``(stamps_ns (K,), yaw_rad (K,))`` or
            ``(stamps_ns, yaw_rad, sigma_rad)``; each curve is drawn as
            ``yaw - yaw[0]`` in degrees, with a ±1-sigma band when sigma is given (NaN
            sigmas draw no band).
        t0_ns: time origin (default: the earliest first stamp).
        truth_rad: when known (simulation), the true yaw minus the initial estimate of
            the first curve is drawn as a dashed line.
        outages: intervals to shade, as :func:`plot_distance_error`.
        title: figure title.
        dpi: resolution.

    Returns:
        the PNG path.
    """
    return _save(extrinsic_yaw_figure(curves, t0_ns=t0_ns, truth_rad=truth_rad,
                                      outages=outages, title=title), path, dpi)


def extrinsic_yaw_figure(curves: Mapping[str, YawCurve], *, t0_ns: int | None = None,
                         truth_rad: float | None = None,
                         outages: Sequence[tuple[int, int]] = (),
                         title: str | None = None) -> Figure:
    """The figure :func:`plot_extrinsic_yaw` saves (a matplotlib ``Figure``)."""
    data: list[tuple[str, np.ndarray, np.ndarray, np.ndarray | None]] = []
    for name, c in curves.items():
        t = np.asarray(c[0], dtype=np.int64).reshape(-1)
        y = np.asarray(c[1], dtype=np.float64).reshape(-1)
        sig = np.asarray(c[2], dtype=np.float64).reshape(-1) if len(c) > 2 else None
        if t.shape != y.shape or (sig is not None and sig.shape != y.shape):
            raise ValueError(f"curve {name!r}: stamps, yaw and sigma must have one shape")
        data.append((name, t, y, sig))
    if t0_ns is None:
        starts = [int(t[0]) for _, t, _, _ in data if t.size]
        t0_ns = min(starts) if starts else 0
    fig = _figure(8.0, 3.6)
    ax = fig.add_subplot(1, 1, 1)
    _shade(ax, outages, t0_ns, "GPS outage")
    for name, t, y, sig in data:
        if not t.size:
            continue
        ts = (t - t0_ns) * 1e-9
        d = np.degrees(np.unwrap(y) - y[0])
        (line,) = ax.plot(ts, d, label=name, **style(name).kwargs())
        if sig is not None and np.any(np.isfinite(sig)):
            s = np.degrees(sig)
            ax.fill_between(ts, d - s, d + s, color=line.get_color(), alpha=0.2, lw=0)
    if truth_rad is not None and data and data[0][2].size:
        gt = style("ground truth")
        ax.axhline(np.degrees(truth_rad - data[0][2][0]), color=gt.color, ls=":", lw=0.8,
                   label="true - initial")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("yaw - initial yaw [deg]")
    ax.grid(True, lw=0.3)
    ax.legend(loc="best", fontsize="small")
    if title:
        ax.set_title(title)
    return fig


def plot_ate(path: PathLike, result: AteResult, *, label: str = "estimate",
             title: str | None = None, dpi: int = _DPI) -> Path:
    """Two panels for one evaluation: the aligned trajectory over the ground truth, and the
    position error over time (what ``gpsvwo eval --plot`` writes).

    Args:
        path: output PNG.
        result: an ATE result.
        label: legend label of the estimate.
        title: figure title (default: the alignment and the RMSE).
        dpi: resolution.

    Returns:
        the PNG path.
    """
    fig = _figure(12.0, 5.0)
    ax1 = fig.add_subplot(1, 2, 1)
    _xy_axes(ax1, result.reference, {label: result}, None)
    ax2 = fig.add_subplot(1, 2, 2)
    t0 = int(result.stamps_ns[0]) if result.matched else 0
    t, e = _series(result, t0)
    ax2.plot(t, e, **style(label).kwargs())
    ax2.axhline(result.rmse, color="k", ls="--", lw=0.8, label=f"RMSE {result.rmse:.3f} m")
    ax2.set_xlabel("time [s]")
    ax2.set_ylabel("position error [m]")
    ax2.grid(True, lw=0.3)
    ax2.legend(loc="best", fontsize="small")
    fig.suptitle(title or f"ATE ({result.mode.value} alignment): RMSE {result.rmse:.3f} m, "
                 f"{result.matched} poses")
    return _save(fig, path, dpi)

