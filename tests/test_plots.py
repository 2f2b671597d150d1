"""The figures' palette, the distance-error plot's y-range and the figure titles."""

from __future__ import annotations

import numpy as np
import pytest

from gpsvwo.bench import BACKEND_COLUMNS, VARIANTS, figure_title
from gpsvwo.bench.plots import method_label
from gpsvwo.evaluation.metrics import ErrorSeries
from gpsvwo.evaluation.palette import GPS_COLOR, GROUND_TRUTH_COLOR, OUTAGE_COLOR, style
from gpsvwo.types import Trajectory

T0 = 1_500_000_000_000_000_000
METHODS = [method_label(b, v) for v in VARIANTS for b in BACKEND_COLUMNS]


def _series(err: np.ndarray, rate_hz: float = 5.0) -> ErrorSeries:
    t = np.arange(err.size) / rate_hz
    return ErrorSeries(T0 + (t * 1e9).astype(np.int64), t, np.asarray(err, float), T0)


def _line_colors(fig) -> dict[str, str]:
    from matplotlib.colors import to_hex

    ax = fig.axes[0]
    return {ln.get_label(): to_hex(ln.get_color()) for ln in ax.get_lines()}


def _traj(n: int = 50, shift: float = 0.0) -> Trajectory:
    t = T0 + np.arange(n, dtype=np.int64) * 200_000_000
    p = np.c_[np.arange(n, dtype=float) + shift, np.zeros(n), np.zeros(n)]
    return Trajectory(t, p, np.tile([1.0, 0, 0, 0], (n, 1)), "E", "O")


def test_every_method_has_its_own_colour_and_style_and_gps_none_of_theirs():
    styles = {m: style(m) for m in METHODS}
    assert len({(s.color, s.linestyle) for s in styles.values()}) == len(METHODS)
    # one colour per variant, whichever back-end; the back-end is the line style
    for v in VARIANTS:
        assert len({styles[method_label(b, v)].color for b in BACKEND_COLUMNS}) == 1
    for b in BACKEND_COLUMNS:
        assert len({styles[method_label(b, v)].linestyle for v in VARIANTS}) == 1
    gps = style("GPS").color
    assert gps == GPS_COLOR
    assert all(s.color not in (gps, GROUND_TRUTH_COLOR, OUTAGE_COLOR) for s in styles.values())
    assert style("ground truth").color == GROUND_TRUTH_COLOR != gps
    # a label outside the scheme is stable and avoids GPS's and the truth's colours
    assert style("estimate") == style("estimate")
    assert style("estimate").color not in (gps, GROUND_TRUTH_COLOR)
    assert style("gps-vwo-fixed (smoother)") == style("GPS-VWO-fixed (smoother)")


def test_a_method_has_the_same_colour_in_two_different_figures():
    from gpsvwo.evaluation.plots import (
        distance_error_figure,
        extrinsic_yaw_figure,
        trajectories_figure,
    )

    ref = _traj()
    est = {m: _traj(shift=0.1 * k) for k, m in enumerate(METHODS)}
    f5 = _line_colors(trajectories_figure(ref, est, gps_xy=ref.p_A_B[:, :2]))
    f6 = _line_colors(distance_error_figure(
        {"GPS": _series(np.full(50, 3.0)), **{m: _series(np.full(50, 0.1 * k))
                                                for k, m in enumerate(METHODS)}}))
    st = ref.stamps_ns
    f4 = _line_colors(extrinsic_yaw_figure({m: (st, np.zeros(st.size)) for m in METHODS}))
    for m in METHODS:
        assert f5[m] == f6[m] == f4[m] == style(m).color, m
    assert f5["ground truth"] == GROUND_TRUTH_COLOR
    assert f6["GPS"] == GPS_COLOR and GPS_COLOR not in {f6[m] for m in METHODS}


def test_the_error_axis_shows_the_methods_and_clips_the_gps_spikes():
    from gpsvwo.evaluation.plots import distance_error_figure, error_ylim

    rng = np.random.default_rng(0)
    gps = 3.0 + rng.random(300)
    gps[100:130] = 45.0                                  # a 6 s multipath jump
    methods = {"GPS-VWO (msckf)": 0.5 + rng.random(300),
               "VWO (msckf)": np.linspace(0.0, 2.2, 300)}
    top = error_ylim(list(methods.values()), gps)
    assert top is not None
    assert max(float(e.max()) for e in methods.values()) < top < 45.0
    assert top >= float(np.median(gps))                  # the GPS's own level is in view
    fig = distance_error_figure({"GPS": _series(gps), **{k: _series(v)
                                                          for k, v in methods.items()}})
    ax = fig.axes[0]
    assert ax.get_ylim() == pytest.approx((0.0, top))
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any(s.startswith("GPS (clipped at") and "max 45.0 m" in s for s in labels)
    # nothing to clip: the GPS keeps its plain label
    fig = distance_error_figure({"GPS": _series(np.full(10, 1.0)),
                                  "VWO": _series(np.full(10, 2.0))})
    assert "GPS" in [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert error_ylim([], gps) is None


def test_figure_titles_say_shaded_only_with_outages():
    assert "shaded" not in figure_title("city", "distance error (Fig. 6)", [])
    assert "shaded" not in figure_title("city", "distance error (Fig. 6)", ())
    title = figure_title("outage", "distance error (Fig. 6)", [(T0, T0 + 30 * 10**9)])
    assert title.endswith("GPS outages >= 20 s shaded")


def test_outage_legend_only_with_outages():
    from gpsvwo.evaluation.plots import distance_error_figure

    s = {"VWO": _series(np.ones(600))}
    none = distance_error_figure(s, outages=[])
    assert "GPS outage" not in [t.get_text() for t in none.axes[0].get_legend().get_texts()]
    one = distance_error_figure(s, outages=[(T0 + 10 * 10**9, T0 + 40 * 10**9)])
    assert "GPS outage" in [t.get_text() for t in one.axes[0].get_legend().get_texts()]
