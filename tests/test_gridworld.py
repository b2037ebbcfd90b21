import io

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from beliefbot.localization import StateEstimator
from beliefbot.localization.discrete.estimator import ImpossibleObservation, ModelError, UnknownValueError
from beliefbot.localization.discrete.gridworld import (
    ACTIONS, BLUE, COLOR_BGR, COLORS, GREEN, PERFECT_SENSOR, RED, RED_BLUE_INDISTINGUISHABLE,
    RED_BLUE_SWAPPED, WHITE, GridWorldError, World, east_wind_motion, named_world, noisy_motion,
    noisy_sensor, parse_moves, perfect_motion, render_world, torus_motion, w51na, w51ns, w51pp)


def quiet(factory, seed=0):
    return factory(seed, verbose=False)


# -- hand-computed steps ---------------------------------------------------------------------

def test_w51pp_two_steps_east_by_hand():
    # squares: white white GREEN white white; the robot starts at (0, 0), the belief uniform.
    world = quiet(w51pp)
    assert_allclose(world.belief[:, 0], [0.2] * 5)
    step = world.east()
    assert (step.square, step.observed) == ((1, 0), "white")
    assert_allclose(step.predicted[:, 0], [0, 0.2, 0.2, 0.2, 0.4])  # (4, 0) keeps its own 0.2
    assert_allclose(step.belief[:, 0], [0, 0.25, 0, 0.25, 0.5])     # green ruled out, / 0.8
    step = world.east()
    assert (step.square, step.observed) == ((2, 0), "green")
    assert_allclose(step.predicted[:, 0], [0, 0, 0.25, 0, 0.75])
    assert_allclose(step.belief[:, 0], [0, 0, 1, 0, 0])
    assert world.robot == (2, 0)
    world.reset()
    assert_allclose(world.belief[:, 0], [0.2] * 5)


def test_w51pp_west_into_the_wall_and_stay():
    world = quiet(w51pp)
    step = world.west()  # into the west wall: the robot stays at (0, 0)
    assert step.square == (0, 0)
    assert_allclose(step.predicted[:, 0], [0.4, 0.2, 0.2, 0.2, 0])
    assert_allclose(step.belief[:, 0], [0.5, 0.25, 0, 0.25, 0])
    step = world.stay()
    assert_allclose(step.predicted[:, 0], [0.5, 0.25, 0, 0.25, 0])
    assert_allclose(step.belief[:, 0], [0.5, 0.25, 0, 0.25, 0])


def test_w51ns_noisy_sensor_step_by_hand():
    # After east from uniform: [0, .2, .2, .2, .4]; the sensor sees the true color with 0.8, any
    # other with 0.05. Seeing white: weights [0, .16, .01, .16, .32] / .65; seeing green:
    # [0, .01, .16, .01, .02] / .2; black, red or blue: 0.05 everywhere, so nothing changes.
    expected = {"white": [0, 0.16 / 0.65, 0.01 / 0.65, 0.16 / 0.65, 0.32 / 0.65],
                "green": [0, 0.05, 0.8, 0.05, 0.1]}
    seen = set()
    for seed in range(200):
        step = quiet(w51ns, seed).east()
        assert step.square == (1, 0)
        assert_allclose(step.predicted[:, 0], [0, 0.2, 0.2, 0.2, 0.4])
        assert_allclose(step.belief[:, 0], expected.get(step.observed, [0, 0.2, 0.2, 0.2, 0.4]))
        seen.add(step.observed)
    assert {"white", "green"} <= seen  # green has probability 0.05 a seed


def test_w51na_noisy_motion_step_by_hand():
    # From uniform, east: each square sends 0.2 * 0.9 to its intended square (0.8, plus north and
    # south clipped back) and 0.2 * 0.05 to either side of it (clipped at x = 4):
    # x0 .01, x1 .18+.01, x2 .01+.18+.01, x3 .01+.18+.01+.01, x4 .01+.19+.19.
    predicted = [0.01, 0.19, 0.20, 0.21, 0.39]
    seen = set()
    for seed in range(200):
        step = quiet(w51na, seed).east()
        assert_allclose(step.predicted[:, 0], predicted)
        if step.observed == "green":
            assert step.square == (2, 0)
            assert_allclose(step.belief[:, 0], [0, 0, 1, 0, 0])
        else:
            assert step.observed == "white" and step.square in ((0, 0), (1, 0))
            assert_allclose(step.belief[:, 0], [0.0125, 0.2375, 0, 0.2625, 0.4875])
        seen.add(step.square)
    assert seen == {(0, 0), (1, 0), (2, 0)}  # 0.9, 0.05 and 0.05 from (0, 0)


def test_the_belief_is_the_generic_estimator_built_from_the_same_models():
    """A 3x2 world with every color, an east wind and a noisy sensor, against an estimator built
    independently from the motion and sensor callables."""
    sensor = noisy_sensor(0.3)
    world = World(3, 2, [(0, 1)], [(1, 1)], [(2, 0)], [(2, 1)], (1, 0), sensor, east_wind_motion, seed=5,
                  verbose=False)
    assert isinstance(world.estimator, StateEstimator)
    color = {(0, 1): 1, (1, 1): 2, (2, 0): 3, (2, 1): 4}
    states = [(x, y) for x in range(3) for y in range(2)]

    def transition(sj, a, si):
        return sum(p for nxt, p in east_wind_motion(sj, ACTIONS[a], (3, 2)) if nxt == si)

    reference = StateEstimator(states, tuple(ACTIONS), COLORS, transition,
                               lambda s, o: sensor[color.get(s, WHITE)][COLORS.index(o)])
    for move in ["north", "east", "stay", "west", "south", "east", "east"]:
        step = world.move(move)
        reference.update_action(move)
        reference.update_observation(step.observed)
        assert_allclose(world.belief.ravel(), reference.probabilities, atol=1e-12)
        assert_allclose(world.belief[step.square], reference.belief[step.square])


# -- the true robot --------------------------------------------------------------------------

def test_same_seed_same_run_and_the_generator_can_be_injected():
    def run(seed):
        world = quiet(w51na, seed)
        return [(s.square, s.observed) for s in (world.move(m) for m in ["east", "west", "stay"] * 5)]

    assert run(7) == run(7)
    assert run(7) == run(np.random.default_rng(7))
    assert run(7) != run(8)


def test_the_truth_is_drawn_from_the_models():
    """2000 stays with a 0.3 chance of slipping east (around a torus), and a sensor right 0.8 of the time."""
    def slip(square, action, size):
        return [(square, 0.7), (((square[0] + 1) % size[0], square[1]), 0.3)]

    world = World(4, 1, [], [(1, 0)], [(2, 0)], [(3, 0)], (0, 0), noisy_sensor(0.2), slip, seed=11,
                  verbose=False)
    slips = correct = 0
    for _ in range(2000):
        before = world.robot
        step = world.stay()
        slips += step.square != before
        correct += COLORS.index(step.observed) == world.colors[step.square]
    assert slips / 2000 == pytest.approx(0.3, abs=0.04)     # 4 sigma is 0.041
    assert correct / 2000 == pytest.approx(0.8, abs=0.036)  # 4 sigma is 0.036


def test_a_wrong_belief_raises_or_restarts_as_asked():
    # told it is certainly at (1, 0), the belief moves east onto the green square while the
    # robot, really at (0, 0), reaches a white one: impossible under a perfect sensor.
    world = quiet(w51pp)
    world.estimator.set_certain((1, 0))
    with pytest.raises(ImpossibleObservation, match="'white' has probability 0"):
        world.east()
    world = w51pp(0, verbose=False, on_impossible="reset")
    world.estimator.set_certain((1, 0))
    step = world.east()
    assert (step.square, step.observed) == ((1, 0), "white")
    assert_allclose(step.belief[:, 0], [0, 1, 0, 0, 0])  # back to the prior set last, then white
    assert world.estimator.restarts == 1


def test_printing_goes_to_the_given_stream_and_verbose_silences_it():
    out = io.StringIO()
    world = w51pp(0, stream=out)
    world.east()
    text = out.getvalue()
    assert text.startswith("east: the robot is now at (1, 0); belief after the move:\n")
    assert "y=0 | 0.000 0.200 0.200 0.200 0.400" in text
    assert "it sees white; belief after the observation:\n" in text
    assert "y=0 | 0.000 0.250 0.000 0.250 0.500" in text
    world.verbose = False
    world.east()
    assert out.getvalue() == text


def test_two_dimensional_layout_prints_north_up():
    world = World(2, 2, [], [(0, 1)], [], [(1, 0)], (0, 0), PERFECT_SENSOR, perfect_motion, verbose=False)
    assert world.describe().splitlines() == [
        "2x2 world, robot at (0, 0):",
        "        x=0   x=1",
        "y=1 |   red white",
        "y=0 | white  blue"]


# -- models ----------------------------------------------------------------------------------

def test_motion_models():
    size = (5, 3)
    assert perfect_motion((4, 1), ACTIONS["east"], size) == [((4, 1), 1.0)]
    assert perfect_motion((2, 0), ACTIONS["south"], size) == [((2, 0), 1.0)]
    assert perfect_motion((2, 1), ACTIONS["north"], size) == [((2, 2), 1.0)]
    assert torus_motion((4, 1), ACTIONS["east"], size) == [((0, 1), 1.0)]
    assert torus_motion((2, 0), ACTIONS["south"], size) == [((2, 2), 1.0)]
    assert east_wind_motion((1, 1), ACTIONS["north"], size) == [((1, 2), 0.9), ((2, 2), 0.1)]
    assert east_wind_motion((3, 1), ACTIONS["east"], size) == [((4, 1), 0.9), ((4, 1), 0.1)]
    assert sorted(noisy_motion((2, 1), ACTIONS["stay"], size)) == [
        ((1, 1), 0.05), ((2, 0), 0.05), ((2, 1), 0.8), ((2, 2), 0.05), ((3, 1), 0.05)]


def test_sensor_models():
    assert_array_equal(PERFECT_SENSOR, np.eye(5))
    assert RED_BLUE_SWAPPED[RED, BLUE] == 1 and RED_BLUE_SWAPPED[BLUE, RED] == 1
    assert RED_BLUE_SWAPPED[GREEN, GREEN] == 1
    assert RED_BLUE_INDISTINGUISHABLE[RED, BLUE] == RED_BLUE_INDISTINGUISHABLE[BLUE, BLUE] == 0.5
    m = noisy_sensor(0.2)
    assert_allclose(np.diag(m), 0.8)
    assert_allclose(m[WHITE], [0.8, 0.05, 0.05, 0.05, 0.05])
    for table in (PERFECT_SENSOR, RED_BLUE_SWAPPED, RED_BLUE_INDISTINGUISHABLE, m):
        assert_allclose(table.sum(axis=1), 1.0)
        assert not table.flags.writeable


def test_swapped_sensor_reports_blue_on_red():
    world = World(3, 1, [], [(1, 0)], [], [(2, 0)], (0, 0), RED_BLUE_SWAPPED, perfect_motion, verbose=False)
    step = world.east()
    assert (step.square, step.observed) == ((1, 0), "blue")
    assert_allclose(step.belief[:, 0], [0, 1, 0])  # under this model blue is seen only on red


# -- pictures --------------------------------------------------------------------------------

def test_render_draws_borders_belief_and_robot():
    colors = np.array([[WHITE, RED], [GREEN, BLUE]], dtype=np.int8)  # [x, y]
    belief = np.array([[0.1, 0.2], [0.0, 0.7]])
    cell, strip = 64, 21
    img = render_world(colors, belief, (1, 0), caption="after east", cell_px=cell)
    assert img.shape == (strip + 2 * cell, 2 * cell, 3) and img.dtype == np.uint8

    def corner(x, y, inset):  # a pixel `inset` in from the square's top-left corner
        return img[strip + (1 - y) * cell + inset, x * cell + inset]

    border = cell // 8
    for x in range(2):
        for y in range(2):
            assert tuple(corner(x, y, 3)) == COLOR_BGR[colors[x, y]]
            gray = round(255 * belief[x, y] / 0.7)
            assert_array_equal(corner(x, y, border + 3), [gray] * 3)
    orange = np.all(img == (0, 140, 255), axis=2)
    rows, cols = np.nonzero(orange)
    assert len(rows) and set(cols // cell) == {1} and set((rows - strip) // cell) == {1}  # (1, 0): bottom right
    assert (img[:strip] < 128).any()  # the caption is written


def test_world_render_uses_its_belief_and_robot():
    world = quiet(w51pp)
    world.east()
    assert_array_equal(world.render(), render_world(world.colors, world.belief, (1, 0)))
    assert world.render(cell_px=32).shape == (32, 5 * 32, 3)


# -- validation ------------------------------------------------------------------------------

def world(**changes):
    args = dict(xdim=5, ydim=1, black=(), red=(), green=((2, 0),), blue=(), robot_start=(0, 0),
                sensor_model=PERFECT_SENSOR, motion_model=perfect_motion)
    args.update(changes)
    return World(**args, verbose=False)


@pytest.mark.parametrize("changes, message", [
    ({"xdim": 0}, "xdim=0: expected a positive integer"),
    ({"ydim": 1.5}, "ydim=1.5: expected a positive integer"),
    ({"red": ((5, 0),)}, r"red square \(5, 0\) is outside the 5x1 world"),
    ({"blue": ((2, 0),)}, r"square \(2, 0\) is listed as both green and blue"),
    ({"black": ("a1",)}, r"black square 'a1': expected a pair of integers \(x, y\)"),
    ({"robot_start": (0, -1)}, r"robot_start \(0, -1\) is outside the 5x1 world"),
    ({"sensor_model": np.eye(4)}, r"sensor model has shape \(4, 4\), expected \(5, 5\)"),
    ({"motion_model": lambda s, a, size: [((s[0] + a[0], s[1]), 1.0)]},
     r"motion model from \(4, 0\) going east: next square \(5, 0\) is outside the 5x1 world"),
    ({"motion_model": lambda s, a, size: [(s, "sure")]},
     r"motion model from \(0, 0\) going north: probability 'sure' is not a number"),
])
def test_invalid_worlds(changes, message):
    with pytest.raises(GridWorldError, match=message):
        world(**changes)


def test_invalid_model_probabilities():
    bad = noisy_sensor(0.2).copy()
    bad[RED] = [0, 0, 0.9, 0, 0]
    with pytest.raises(ModelError, match=r"sensor model row red \(Pr\(observed \| actual red\)\) sums to 0.9"):
        world(sensor_model=bad)
    bad[RED] = [0, 0, 1.2, 0, -0.2]
    with pytest.raises(ModelError, match=r"sensor model m\[red\]\[blue\] = -0.2 is negative"):
        world(sensor_model=bad)
    leaky = lambda s, a, size: perfect_motion(s, a, size) if s != (4, 0) else [(s, 0.9)]
    with pytest.raises(ModelError, match=r"Pr\(next state \| \(4, 0\), 'north'\) sums to 0.9"):
        world(motion_model=leaky)


def test_unknown_moves_and_worlds():
    with pytest.raises(UnknownValueError, match="unknown action 'up'"):
        quiet(w51pp).move("up")
    assert parse_moves("east  east,stay") == ("east", "east", "stay")
    assert parse_moves("") == ()
    with pytest.raises(GridWorldError, match="unknown move 'up'; expected north, south, east, west, stay"):
        parse_moves("east up")
    with pytest.raises(GridWorldError, match="unknown world 'w99'; expected one of: w51pp, w201pp, w51ns, w51na"):
        named_world("w99")
    assert named_world("w201pp", verbose=False).belief.shape == (20, 1)
