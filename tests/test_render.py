import numpy as np
import pytest

from beliefbot.localization import LocalizationError, PoseGrid
from beliefbot.localization.estimate import PoseEstimate
from beliefbot.localization.render import (BLUE, ESTIMATE, GREEN, MAX_ASPECT, PURPLE, RED, TRUE_POSE, belief_panel,
                                           belief_panel_transform, ellipse_axes, level_colors, likelihood_panel, panel_view,
                                           render_frame)
from beliefbot.localization.video import VideoWriter
from beliefbot.maps import Map, Pose, load_map
from beliefbot.maps.render import ORANGE, MapView

TUTORIAL = load_map("tutorial")
GRID = PoseGrid(TUTORIAL, 25, 25, 12)
WIDTH = 300


def pixel(view, x, y):
    col, row = view.to_px(np.array([[x, y]]))[0]
    return int(row), int(col)


def near_color(img, color, tol=40):
    return np.all(np.abs(img.astype(int) - np.array(color)) <= tol, axis=2)


def peaked_belief(idx, rng=None):
    b = np.full(GRID.shape, 1e-9) * GRID.free[:, :, None]
    b[idx] = 1.0
    return b / b.sum()


def test_level_colors_by_decade():
    values = np.array([[1.0, 0.5, 0.05], [0.005, 1e-4, 0.0]])
    free = np.array([[True, True, True], [True, True, False]])
    colors = level_colors(values, free)
    assert colors.dtype == np.uint8
    assert [tuple(c) for c in colors.reshape(-1, 3)] == [RED, RED, GREEN, BLUE, PURPLE, (0, 0, 0)]
    assert (level_colors(np.zeros((2, 2)), np.ones((2, 2), bool)) == PURPLE).all()


def test_panel_squares_are_colored_by_their_best_heading_and_blocked_ones_black():
    b = np.zeros(GRID.shape)
    cells = {(3, 15): (1.0, RED), (8, 3): (0.05, GREEN), (20, 18): (0.005, BLUE), (16, 8): (1e-5, PURPLE)}
    for (ix, iy), (value, _) in cells.items():
        assert GRID.free[ix, iy]
        b[ix, iy, 4] = value
        b[ix, iy, 7] = value / 3  # only the best heading counts
    img = belief_panel(GRID, b / b.sum(), width_px=WIDTH)
    view = MapView.fit(TUTORIAL, WIDTH)
    for (ix, iy), (_, color) in cells.items():
        if color == RED:
            continue  # the robot is drawn there
        assert tuple(img[pixel(view, GRID.xs[ix], GRID.ys[iy])]) == color
    blocked = np.argwhere(~GRID.free)
    ix, iy = blocked[len(blocked) // 2]
    r, c = pixel(view, GRID.xs[ix], GRID.ys[iy])
    assert (img[r - 1:r + 2, c - 1:c + 2] < 200).all()  # black, or a grey wall across it


@pytest.mark.parametrize("idx", [(5, 12, 0), (18, 20, 7), (20, 4, 3)])
def test_the_orange_robot_is_drawn_at_the_best_pose(idx):
    img = belief_panel(GRID, peaked_belief(idx), width_px=WIDTH)
    view = MapView.fit(TUTORIAL, WIDTH)
    assert img.shape == (view.size[1], view.size[0], 3)
    best = GRID.indices_to_pose(*idx)
    orange = np.argwhere(near_color(img, ORANGE))
    r, c = pixel(view, best.x, best.y)
    dist = np.hypot(orange[:, 0] - r, orange[:, 1] - c)
    radius_px = GRID.geometry.radius * view.px_per_m
    assert len(orange) > 20
    assert dist.max() <= radius_px + 3
    # the nose points along the heading
    nose = pixel(view, best.x + 0.8 * radius_px / view.px_per_m * np.cos(best.theta),
                 best.y + 0.8 * radius_px / view.px_per_m * np.sin(best.theta))
    assert near_color(img[nose[0] - 1:nose[0] + 2, nose[1] - 1:nose[1] + 2], ORANGE).any()


def test_the_odometry_line_and_the_true_pose():
    idx = (18, 20, 7)
    previous = Pose(1.0, 1.2, 0.5)
    delta = Pose(1.2, 0.3, 0.4)
    truth = Pose(3.2, 1.5, 1.0)
    img = belief_panel(GRID, peaked_belief(idx), previous_best=previous, delta=delta, true_pose=truth, width_px=WIDTH)
    view = MapView.fit(TUTORIAL, WIDTH)
    end = previous @ delta
    for t in (0.3, 0.5, 0.7):
        r, c = pixel(view, previous.x + t * (end.x - previous.x), previous.y + t * (end.y - previous.y))
        assert (img[r - 1:r + 2, c - 1:c + 2].max(axis=2) < 60).any()
    cyan = np.argwhere(near_color(img, TRUE_POSE))
    r, c = pixel(view, truth.x, truth.y)
    assert len(cyan) > 20
    assert np.hypot(cyan[:, 0] - r, cyan[:, 1] - c).max() <= GRID.geometry.radius * view.px_per_m + 3


def test_the_likelihood_panel_puts_its_robot_where_the_reading_fits_best(rng):
    lik = rng.random(GRID.shape) * 1e-3
    lik[9, 14, 2] = 1.0
    img = likelihood_panel(GRID, lik, width_px=WIDTH)
    view = MapView.fit(TUTORIAL, WIDTH)
    best = GRID.indices_to_pose(9, 14, 2)
    orange = np.argwhere(near_color(img, ORANGE))
    r, c = pixel(view, best.x, best.y)
    assert len(orange) > 20 and np.hypot(orange[:, 0] - r, orange[:, 1] - c).max() <= 0.25 * view.px_per_m + 3


def test_frames_have_one_size_for_a_map_and_make_a_video(rng, tmp_path):
    frames = [
        render_frame(GRID, peaked_belief((5, 12, 0)), rng.random(GRID.shape), width_px=WIDTH),
        render_frame(GRID, peaked_belief((18, 20, 7)), rng.random(GRID.shape), update=12345, step=61725,
                     previous_best=Pose(1, 1, 0), delta=Pose(0.5, 0, 0), true_pose=Pose(3, 3, 1), width_px=WIDTH),
    ]
    assert frames[0].shape == frames[1].shape and frames[0].dtype == np.uint8
    view = MapView.fit(TUTORIAL, WIDTH)
    h, w = view.size[1], view.size[0]
    assert frames[0].shape[0] > h and frames[0].shape[1] > 2 * w
    # the left panel is the belief panel, under the title line
    left = belief_panel(GRID, peaked_belief((5, 12, 0)), width_px=WIDTH)
    top = next(r for r in range(frames[0].shape[0]) if np.array_equal(frames[0][r:r + h, :w], left))
    assert 0 < top < frames[0].shape[0] - h
    with VideoWriter(tmp_path / "belief.mp4") as video:
        for f in frames:
            video.write(f)
    assert (tmp_path / "belief.mp4").stat().st_size > 1000


def test_a_belief_of_the_wrong_shape_is_refused():
    with pytest.raises(LocalizationError, match=r"belief of shape \(25, 25\)"):
        belief_panel(GRID, np.zeros((25, 25)))


def rotated_cov(sx, sy, angle):
    c, s = np.cos(angle), np.sin(angle)
    r = np.array([[c, -s], [s, c]])
    cov = np.zeros((3, 3))
    cov[:2, :2] = r @ np.diag([sx ** 2, sy ** 2]) @ r.T
    cov[2, 2] = 0.01
    return cov


def test_the_estimate_is_drawn_inside_its_two_sigma_ellipse():
    angle = np.radians(30)
    major, minor, direction = ellipse_axes(rotated_cov(0.3, 0.1, angle)[:2, :2])
    assert (major, minor) == pytest.approx((0.6, 0.2))
    assert np.tan(direction) == pytest.approx(np.tan(angle))
    est = PoseEstimate(Pose(2.0, 2.2, 0.0), rotated_cov(0.3, 0.1, angle), 0.9)
    img = belief_panel(GRID, peaked_belief((20, 4, 3)), estimate=est, width_px=WIDTH)
    view = MapView.fit(TUTORIAL, WIDTH)
    magenta = np.argwhere(near_color(img, ESTIMATE, tol=30))
    r, c = pixel(view, 2.0, 2.2)
    assert near_color(img[r - 1:r + 2, c - 1:c + 2], ESTIMATE, tol=30).any()  # the dot
    d = np.hypot(magenta[:, 0] - r, magenta[:, 1] - c)
    assert d.max() == pytest.approx(0.6 * view.px_per_m, abs=3)  # the ends of the major axis
    far = magenta[np.argmax(d)]
    # the major axis lies along 30 degrees (rows run down: -dy), the minor half-axis is 0.2 m
    assert np.degrees(np.arctan2(-(far[0] - r), far[1] - c)) % 180 == pytest.approx(30, abs=4)
    assert d[d > 5].min() == pytest.approx(0.2 * view.px_per_m, abs=2)


def test_a_tall_map_keeps_its_aspect_and_its_titles():
    tall = Map("tall", (0.0, 0.0, 4.0, 7.0), Pose(1.0, 1.0, 0.0))
    grid = PoseGrid(tall, 16, 28, 8)
    b = np.ones(grid.shape) / grid.size
    frame = render_frame(grid, b, np.ones(grid.shape), update=3, step=16, width_px=WIDTH)
    view = panel_view(tall, WIDTH)
    w, h = view.size
    assert w == WIDTH and h == pytest.approx(10 + 10 + 7.0 * (WIDTH - 20) / 4.0, abs=1)
    # the two panels and the gap fill the frame's width; each title is inked inside its own panel
    assert frame.shape[1] == 2 * w + 10
    title = frame[:frame.shape[0] - h - 56]
    ink = (title < 100).all(axis=2)
    for x0 in (0, w + 10):
        assert ink[:, x0:x0 + w].any()
    assert not ink[:, w:w + 10].any()  # nothing runs over the gap
    # the right panel's long title fits its width: wrapped onto two lines
    rows = np.nonzero(ink[:, w + 10:].any(axis=1))[0]
    assert rows.max() - rows.min() > 20
    # a very tall map is fitted to MAX_ASPECT times the width instead
    tower = Map("tower", (0.0, 0.0, 2.0, 20.0), Pose(1.0, 1.0, 0.0))
    w, h = panel_view(tower, WIDTH).size
    assert h == pytest.approx(MAX_ASPECT * WIDTH, abs=1) and w < WIDTH


def test_a_building_gets_a_zoomed_panel_around_the_estimate():
    office = load_map("office")
    grid = PoseGrid(office, 32, 52, 8)
    b = np.full(grid.shape, 1e-12)
    b[20, 30, 2] = 1.0
    b /= b.sum()
    best = grid.indices_to_pose(20, 30, 2)
    est = PoseEstimate(best, rotated_cov(0.2, 0.2, 0.0), 1.0)
    frame = render_frame(grid, b, b, estimate=est, width_px=WIDTH)
    w, h = panel_view(office, WIDTH).size
    assert frame.shape[1] == 2 * w + 10 + 10 + WIDTH
    zoom = frame[:, 2 * w + 20:]
    magenta = np.argwhere(near_color(zoom, ESTIMATE, tol=30))
    # the estimate sits at the zoom panel's centre, its ellipse at 0.4 m drawn at the zoom's scale
    px_per_m = (WIDTH - 20) / 6.0
    top = frame.shape[0] - 56 - h
    centre = (top + WIDTH / 2, WIDTH / 2)
    d = np.hypot(magenta[:, 0] - centre[0], magenta[:, 1] - centre[1])
    assert d.min() < 3 and d.max() == pytest.approx(0.4 * px_per_m, abs=3)


@pytest.mark.parametrize("world", ["tutorial", "tall", "office"])
def test_the_belief_panel_transform_puts_world_points_where_the_frame_draws_them(world):
    # the estimate's dot is drawn by the renderer's own layout; the transform must find it
    # from the map alone, on a wide room, a tall one and a building (three panels)
    the_map = (Map("tall", (0.0, 0.0, 4.0, 7.0), Pose(1.0, 1.0, 0.0)) if world == "tall"
               else load_map(world))
    grid = PoseGrid(the_map, 16, 16, 4)
    b = np.ones(grid.shape) / grid.size
    transform = belief_panel_transform(the_map, WIDTH)
    xmin, ymin, xmax, ymax = the_map.bounds
    for fx, fy in ((0.3, 0.4), (0.8, 0.7), (0.5, 0.15)):
        x, y = xmin + fx * (xmax - xmin), ymin + fy * (ymax - ymin)
        est = PoseEstimate(Pose(x, y, 0.0), np.diag([1e-6, 1e-6, 1e-6]), 1.0)
        frame = render_frame(grid, b, b, estimate=est, update=7, step=35, width_px=WIDTH)
        col, row = transform.to_px(np.array([[x, y]]))[0]
        # the dot: magenta pixels near the point, in the left panel only
        magenta = np.argwhere(near_color(frame[:, :WIDTH], ESTIMATE, tol=30))
        near = magenta[np.hypot(magenta[:, 1] + 0.5 - col, magenta[:, 0] + 0.5 - row) < 8]
        assert len(near) >= 9
        assert near[:, 1].mean() + 0.5 == pytest.approx(col, abs=1.0)
        assert near[:, 0].mean() + 0.5 == pytest.approx(row, abs=1.0)
        np.testing.assert_allclose(transform.to_world(np.array([[col, row]])), [[x, y]], atol=1e-9)


@pytest.mark.parametrize("world", ["tutorial", "office"])
def test_the_particle_panel_transform_finds_a_particle_the_frame_draws(world, rng):
    from beliefbot.localization.mcl import MclConfig, ParticleFilter
    from beliefbot.localization.particles_render import particles_panel_transform, render_particle_frame

    the_map = load_map(world)
    xmin, ymin, xmax, ymax = the_map.bounds
    heavy = (xmin + 0.2 * (xmax - xmin), ymin + 0.2 * (ymax - ymin))
    light = (xmin + 0.8 * (xmax - xmin), ymin + 0.8 * (ymax - ymin))
    pf = ParticleFilter(the_map, rng=rng, config=MclConfig(50, 50))
    pf.set_particles(np.r_[heavy[0], light[0]], np.r_[heavy[1], light[1]], np.r_[0.0, 0.0], np.r_[1.0, 1e-5])
    frame = render_particle_frame(pf, update=3, step=15)
    transform = particles_panel_transform(the_map)
    col, row = np.floor(transform.to_px(np.array([light]))[0]).astype(int)
    # the light particle: a purple dot, in the left panel where the transform says
    assert tuple(frame[row, col]) == PURPLE and col < 400
