import math

import cv2
import numpy as np
import pytest
from numpy.testing import assert_allclose

from beliefbot.behaviors.plots import (png_bytes, rates_figure, sweep_figures, trace_bands, trace_figure,
                                       update_time_figure, update_times, wilson_interval)
from beliefbot.behaviors.records import Record
from beliefbot.behaviors.scoring import RunSummary


def record(label, seed, errors, *, converged=None, kidnap=None, to_recover=None, grid=None, status="ok"):
    trace = tuple({"update": i, "error_m": e, "mass_near_truth": 1.0 - e / 4} for i, e in enumerate(errors))
    summary = RunSummary(len(errors), converged, kidnap, None if to_recover is None else kidnap + to_recover,
                         to_recover, errors[-1], 0.0, float(np.mean(errors)), 0) if status == "ok" else None
    return Record(f"{label}-{seed}", label, 0, seed, {} if grid is None else {"grid": grid}, {}, status,
                  None if status == "ok" else "Boom", summary, trace if status == "ok" else ())


@pytest.mark.parametrize("k, n", [(0, 10), (3, 10), (10, 10), (19, 20), (1, 1), (7, 40)])
def test_wilson_interval_is_where_the_score_test_stops_rejecting(k, n):
    z = 1.959963984540054
    p = np.linspace(0.0, 1.0, 200_001)
    accepted = p[np.abs(k / n - p) <= z * np.sqrt(p * (1 - p) / n)]
    lo, hi = wilson_interval(k, n)
    assert_allclose([lo, hi], [accepted.min(), accepted.max()], atol=1e-5)


def test_wilson_interval_of_no_successes_by_hand():
    # with k = 0 the upper bound is z^2 / (n + z^2)
    assert math.isclose(wilson_interval(0, 10)[1], 1.959963984540054 ** 2 / (10 + 1.959963984540054 ** 2))
    assert wilson_interval(0, 0) == (0.0, 1.0)


def test_trace_bands_are_percentiles_over_the_runs_that_reached_each_update():
    runs = [record("a", 0, [1.0, 2.0, 3.0]), record("a", 1, [3.0, 4.0]), record("a", 2, [2.0, 0.0, 5.0, 7.0])]
    x, lo, mid, hi = trace_bands(runs, "error_m")
    assert_allclose(x, [0, 1, 2, 3])
    assert_allclose(mid, [2.0, 2.0, 4.0, 7.0])
    # 25th and 75th percentiles, linear between order statistics: of (1, 2, 3), 1.5 and 2.5
    assert_allclose([lo[0], hi[0]], [1.5, 2.5])
    assert_allclose([lo[2], hi[2]], [3.5, 4.5])


def test_a_trace_figure_draws_each_condition_s_median_in_a_panel_of_its_own():
    records = [record("a", 0, [1.0, 0.5]), record("a", 1, [3.0, 0.1]), record("b", 0, [2.0, 2.0]),
               record("b", 1, [0.0], status="failed")]
    fig = trace_figure(records, "error_m", ylabel="error [m]")
    panels = [ax for ax in fig.axes if ax.get_visible()]
    assert [ax.get_title() for ax in panels] == ["a", "b"]
    for ax, own, other in zip(panels, ([2.0, 0.3], [2.0, 2.0]), ([2.0, 2.0], [2.0, 0.3])):
        lines = {line.get_label(): line.get_ydata() for line in ax.get_lines()}
        assert_allclose(lines[ax.get_title()], own)
        assert_allclose(lines["_other"], other)
    mass = trace_figure(records, "mass_near_truth", ylabel="mass", ylim=(0.0, 1.0))
    assert_allclose(mass.axes[0].get_lines()[-1].get_ydata(), [0.5, 1 - 0.3 / 4])
    image = cv2.imdecode(np.frombuffer(png_bytes(fig), np.uint8), cv2.IMREAD_COLOR)
    assert image.shape == (310, 740, 3)  # two panels side by side, 100 dpi


def test_the_rates_figure_shows_each_share_with_its_wilson_interval():
    records = ([record("a", s, [0.1], converged=2, kidnap=1, to_recover=3) for s in range(3)]
               + [record("a", 3, [0.1], kidnap=1)]
               + [record("b", s, [2.0]) for s in range(2)])
    fig = rates_figure(records, converge_by=30, recover_within=40)
    ax, = fig.axes
    converge, recover = ax.containers
    x = converge.lines[0].get_xdata()
    assert_allclose(x, [0.75, 0.0])
    segments = converge.lines[2][0].get_segments()
    assert_allclose([segments[0][0][0], segments[0][1][0]], wilson_interval(3, 4))
    assert_allclose([segments[1][0][0], segments[1][1][0]], wilson_interval(0, 2))
    # only condition a was kidnapped
    assert_allclose(recover.lines[0].get_xdata(), [0.75])


def test_update_times_come_from_each_run_s_last_completed_attempt():
    records = [record("g", 0, [1.0], grid=[10, 10, 10]), record("g", 1, [1.0], grid=[20, 20, 20]),
               record("x", 0, [1.0], status="failed")]
    timings = [{"run": "g-0", "status": "died"}, {"run": "g-0", "status": "ok", "filter_update_s": 9.0},
               {"run": "g-0", "status": "ok", "filter_update_s": 0.5},
               {"run": "g-0", "status": "ok", "filter_update_s": None},
               {"run": "g-1", "status": "ok", "filter_update_s": 1.5},
               {"run": "x-0", "status": "failed", "filter_update_s": None}]
    assert update_times(records, timings) == {"g": [(1000, 0.5), (8000, 1.5)]}
    ax, = update_time_figure(records, timings).axes
    assert_allclose(ax.get_lines()[0].get_xydata(), [[1000, 500.0], [8000, 1500.0]])


def test_sweep_figures_are_png_files_the_same_each_time():
    records = [record("a", s, [1.0, 0.2], converged=1) for s in range(3)]
    first = sweep_figures(records, [], converge_by=30, recover_within=40)
    assert set(first) == {"error", "mass", "rates"}  # no timings, no update-time figure
    assert first == sweep_figures(records, [], converge_by=30, recover_within=40)
    assert all(png.startswith(b"\x89PNG") for png in first.values())
    assert sweep_figures([record("a", 0, [1.0], status="failed")], [], converge_by=30, recover_within=40) == {}


@pytest.mark.parametrize("n", range(1, 41))
def test_all_or_none_of_the_runs_give_an_interval_that_holds_the_share_exactly(n):
    # rounding left 10 of 10 at 0.9999999999999999 and 0 of 7 at 2.8e-17, and matplotlib refuses
    # an error bar of negative length
    assert wilson_interval(n, n)[1] == 1.0 and wilson_interval(0, n)[0] == 0.0


def test_the_rates_figure_of_ten_runs_that_all_converged():
    records = [record("a", s, [0.1], converged=2, kidnap=1, to_recover=3) for s in range(10)]
    fig = rates_figure(records, converge_by=30, recover_within=40)
    converge, _ = fig.axes[0].containers
    assert_allclose(converge.lines[0].get_xdata(), [1.0])
