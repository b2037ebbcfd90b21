"""The lab's colored grid world: a robot that sees only its square's color, and where it believes it is.

A world is ``xdim`` x ``ydim`` squares, each with a border color (white, black, red, green or
blue, indices 0-4). The true robot moves by sampling a motion model and sees a color sampled
from a sensor model; the belief over its square is a StateEstimator built from the same two
models, with states (x, y), actions north/south/east/west/stay and observations the color names.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import TextIO

import cv2
import numpy as np

from ..errors import LocalizationError
from .estimator import StateEstimator, check_probability_rows

COLORS = ("white", "black", "red", "green", "blue")
WHITE, BLACK, RED, GREEN, BLUE = range(5)
ACTIONS = {"north": (0, 1), "south": (0, -1), "east": (1, 0), "west": (-1, 0), "stay": (0, 0)}

Square = tuple[int, int]
#: motion(square, action (dx, dy), size (xdim, ydim)) -> pairs (next square, probability)
MotionModel = Callable[[Square, tuple[int, int], tuple[int, int]], Iterable[tuple[Square, float]]]


class GridWorldError(LocalizationError):
    """A grid world that cannot be built as given, or a move it does not know."""


# -- motion models ---------------------------------------------------------------------------

def _clip(x: int, y: int, size: tuple[int, int]) -> Square:
    return (min(max(x, 0), size[0] - 1), min(max(y, 0), size[1] - 1))


def perfect_motion(square: Square, action: tuple[int, int], size: tuple[int, int]) -> list[tuple[Square, float]]:
    """Add the action and stay inside the world (a move into the edge leaves the robot where it was)."""
    return [(_clip(square[0] + action[0], square[1] + action[1], size), 1.0)]


def torus_motion(square: Square, action: tuple[int, int], size: tuple[int, int]) -> list[tuple[Square, float]]:
    """Add the action, wrapping around the edges: east of the last column is the first."""
    return [(((square[0] + action[0]) % size[0], (square[1] + action[1]) % size[1]), 1.0)]


def east_wind_motion(square: Square, action: tuple[int, int], size: tuple[int, int],
                     p: float = 0.1) -> list[tuple[Square, float]]:
    """With probability ``p`` (0.1) the robot lands one square east of where it meant to (clipped)."""
    x, y = _clip(square[0] + action[0], square[1] + action[1], size)
    return [((x, y), 1.0 - p), (_clip(x + 1, y, size), p)]


def noisy_motion(square: Square, action: tuple[int, int], size: tuple[int, int],
                 p: float = 0.2) -> list[tuple[Square, float]]:
    """With probability 1 - ``p`` (0.8) the intended square; otherwise one of its four neighbours,
    ``p / 4`` (0.05) each, clipped into the world (so in a 5x1 world the intended square gets 0.9)."""
    x, y = _clip(square[0] + action[0], square[1] + action[1], size)
    return [((x, y), 1.0 - p)] + [(_clip(x + dx, y + dy, size), p / 4) for dx, dy in
                                  ((0, 1), (0, -1), (1, 0), (-1, 0))]


# -- sensor models: m[actual][observed] = Pr(observe color | square's color) ------------------

def _frozen(m: np.ndarray) -> np.ndarray:
    m.setflags(write=False)
    return m


def noisy_sensor(p: float = 0.2) -> np.ndarray:
    """Sees the true color with probability 1 - ``p``, each of the four others with ``p / 4``."""
    return _frozen(np.full((5, 5), p / 4) + np.eye(5) * (1.0 - p - p / 4))


PERFECT_SENSOR = _frozen(np.eye(5))


def _red_blue_alike() -> np.ndarray:
    m = np.eye(5)
    m[np.ix_([RED, BLUE], [RED, BLUE])] = 0.5
    return _frozen(m)


#: red and blue look alike: either is seen as red or as blue, half the time each
RED_BLUE_INDISTINGUISHABLE = _red_blue_alike()
#: red is always seen as blue and blue as red
RED_BLUE_SWAPPED = _frozen(np.eye(5)[[WHITE, BLACK, BLUE, GREEN, RED]])


# -- the world -------------------------------------------------------------------------------

@dataclass(frozen=True)
class Step:
    """One move: what the robot really did and saw, and the belief after each half of the update.

    predicted, belief: ndarray (xdim, ydim) float64, after the transition and after the observation.
    """

    action: str
    square: Square
    observed: str
    predicted: np.ndarray
    belief: np.ndarray


class World:
    """The lab's grid world: the true robot, its belief, and pictures of both.

    black, red, green, blue: the squares (x, y) of each color; the rest are white.
    sensor_model: array-like (5, 5), ``m[actual][observed]``, rows summing to 1.
    motion_model: a MotionModel such as ``perfect_motion``.
    seed: int, numpy Generator or None; the true moves and observations are drawn from it.
    verbose: print the belief after the transition and after the observation to ``stream``
    (default sys.stdout); set ``world.verbose = False`` to silence it.
    on_impossible: passed to the StateEstimator ("raise" or "reset").
    The transition array is dense, 5 x n x n for n squares: fine up to some 40 x 40 squares.
    """

    def __init__(self, xdim: int, ydim: int, black: Sequence[Square], red: Sequence[Square],
                 green: Sequence[Square], blue: Sequence[Square], robot_start: Square,
                 sensor_model, motion_model: MotionModel, seed: int | np.random.Generator | None = None,
                 *, verbose: bool = True, stream: TextIO | None = None, on_impossible: str = "raise"):
        for name, value in (("xdim", xdim), ("ydim", ydim)):
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
                raise GridWorldError(f"{name}={value!r}: expected a positive integer")
        self.xdim, self.ydim = int(xdim), int(ydim)
        colors = np.full((self.xdim, self.ydim), WHITE, dtype=np.int8)
        for color, squares in ((BLACK, black), (RED, red), (GREEN, green), (BLUE, blue)):
            for square in squares:
                x, y = self._square(square, f"{COLORS[color]} square")
                if colors[x, y] != WHITE:
                    raise GridWorldError(f"square {(x, y)} is listed as both {COLORS[colors[x, y]]} and {COLORS[color]}")
                colors[x, y] = color
        colors.setflags(write=False)
        #: ndarray (xdim, ydim) int8, color index of each square
        self.colors = colors
        self.robot = self._square(robot_start, "robot_start")

        sensor = np.array(sensor_model, dtype=np.float64)
        if sensor.shape != (5, 5):
            raise GridWorldError(f"sensor model has shape {sensor.shape}, expected (5, 5): "
                                 f"m[actual][observed] over {', '.join(COLORS)}")
        check_probability_rows(sensor, lambda i: f"sensor model m[{COLORS[i[0]]}][{COLORS[i[1]]}]",
                               lambda i: f"sensor model row {COLORS[i[0]]} (Pr(observed | actual {COLORS[i[0]]}))")

        states = tuple((x, y) for x in range(self.xdim) for y in range(self.ydim))
        T = np.zeros((len(ACTIONS), len(states), len(states)))
        for a, (name, step) in enumerate(ACTIONS.items()):
            for j, square in enumerate(states):
                for nxt, p in motion_model(square, step, (self.xdim, self.ydim)):
                    x, y = self._square(nxt, f"motion model from {square} going {name}: next square")
                    try:
                        T[a, j, self._state((x, y))] += float(p)
                    except (TypeError, ValueError):
                        raise GridWorldError(f"motion model from {square} going {name}: probability {p!r} "
                                             "is not a number") from None
        #: the belief: states (x, y) in x-major order, actions ACTIONS, observations COLORS
        self.estimator = StateEstimator.from_arrays(states, tuple(ACTIONS), COLORS, T, sensor[colors.ravel()],
                                                    on_impossible=on_impossible)
        self.rng = np.random.default_rng(seed)
        self.verbose = verbose
        self.stream = stream

    def _square(self, square, what: str) -> Square:
        try:
            x, y = square
            ok = all(isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in (x, y))
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise GridWorldError(f"{what} {square!r}: expected a pair of integers (x, y)")
        if not (0 <= x < self.xdim and 0 <= y < self.ydim):
            raise GridWorldError(f"{what} {(x, y)} is outside the {self.xdim}x{self.ydim} world")
        return (int(x), int(y))

    def _state(self, square: Square) -> int:
        return square[0] * self.ydim + square[1]

    @property
    def belief(self) -> np.ndarray:
        """ndarray (xdim, ydim) float64, Pr(robot in square [x, y]); sums to 1."""
        return self.estimator.probabilities.reshape(self.xdim, self.ydim)

    def reset(self) -> None:
        """Back to the uniform belief (the robot stays where it is)."""
        self.estimator.set_uniform()

    def move(self, action: str) -> Step:
        """Move the true robot by ``action``, let it look, and fold both into the belief."""
        est = self.estimator
        est.update_action(action)
        predicted = self.belief
        row = est.T[est.actions.index(action), self._state(self.robot)]
        self.robot = est.states[self.rng.choice(len(est.states), p=row)]
        self._say(f"{action}: the robot is now at {self.robot}; belief after the move:", predicted)
        observed = COLORS[self.rng.choice(len(COLORS), p=est.O[self._state(self.robot)])]
        est.update_observation(observed)
        self._say(f"it sees {observed}; belief after the observation:", self.belief, end="\n\n")
        return Step(action, self.robot, observed, predicted, self.belief)

    def north(self) -> Step:
        return self.move("north")

    def south(self) -> Step:
        return self.move("south")

    def east(self) -> Step:
        return self.move("east")

    def west(self) -> Step:
        return self.move("west")

    def stay(self) -> Step:
        return self.move("stay")

    def _say(self, title: str, belief: np.ndarray, end: str = "\n") -> None:
        if self.verbose:
            stream = sys.stdout if self.stream is None else self.stream
            stream.write(f"{title}\n{format_grid(belief, '{:.3f}')}{end}")

    def describe(self) -> str:
        """The colors laid out as the belief is printed (north up), and where the robot is."""
        names = np.array(COLORS, dtype=object)[self.colors]
        return f"{self.xdim}x{self.ydim} world, robot at {self.robot}:\n{format_grid(names, '{}')}"

    def render(self, belief: np.ndarray | None = None, *, caption: str = "", cell_px: int = 64) -> np.ndarray:
        """This world drawn by ``render_world`` with ``belief`` (default the current one)."""
        return render_world(self.colors, self.belief if belief is None else belief, self.robot,
                            caption=caption, cell_px=cell_px)


def format_grid(values: np.ndarray, fmt: str) -> str:
    """values (xdim, ydim) as text, north up: one row per y, one column per x, headed x=0, x=1, ..."""
    xdim, ydim = values.shape
    cells = [[fmt.format(values[x, y]) for x in range(xdim)] for y in range(ydim)]
    width = max(max(len(c) for row in cells for c in row), len(f"x={xdim - 1}"))
    label = len(f"y={ydim - 1}")
    lines = [" " * (label + 3) + " ".join(f"{f'x={x}':>{width}}" for x in range(xdim))]
    for y in reversed(range(ydim)):
        lines.append(f"{f'y={y}':>{label}} | " + " ".join(f"{c:>{width}}" for c in cells[y]))
    return "\n".join(lines)


def parse_moves(text: str) -> tuple[str, ...]:
    """``"east east, stay"`` -> ("east", "east", "stay"); an unknown move is an error."""
    moves = tuple(text.replace(",", " ").split())
    for m in moves:
        if m not in ACTIONS:
            raise GridWorldError(f"unknown move {m!r}; expected {', '.join(ACTIONS)}")
    return moves


# -- pictures --------------------------------------------------------------------------------

#: BGR of each border color
COLOR_BGR = ((255, 255, 255), (0, 0, 0), (0, 0, 230), (0, 170, 0), (230, 60, 0))
_LINE = (110, 110, 110)
_ORANGE = (0, 140, 255)


def render_world(colors: np.ndarray, belief: np.ndarray, robot: Square, *, caption: str = "",
                 cell_px: int = 64) -> np.ndarray:
    """The grid world as ndarray (H, W, 3) uint8 BGR, north up.

    colors: (xdim, ydim) color indices, drawn as each square's border; belief: (xdim, ydim)
    probabilities, drawn as the interior's gray level, 255 * b / max(b) (lighter = more likely),
    and written in; the robot's true square has an orange dot. A non-empty ``caption`` is
    written in a strip above the squares.
    """
    xdim, ydim = colors.shape
    strip = max(20, cell_px // 3) if caption else 0
    img = np.full((strip + ydim * cell_px, xdim * cell_px, 3), 255, dtype=np.uint8)
    peak = float(belief.max())
    gray = np.zeros(belief.shape) if peak <= 0 else 255.0 * belief / peak
    border = max(3, cell_px // 8)
    font, scale = cv2.FONT_HERSHEY_SIMPLEX, cell_px / 170
    for x in range(xdim):
        for y in range(ydim):
            left, top = x * cell_px, strip + (ydim - 1 - y) * cell_px
            right, bottom = left + cell_px - 1, top + cell_px - 1
            img[top:bottom + 1, left:right + 1] = COLOR_BGR[colors[x, y]]
            g = round(gray[x, y])
            img[top + border:bottom + 1 - border, left + border:right + 1 - border] = g
            cv2.rectangle(img, (left, top), (right, bottom), _LINE, 1)
            cv2.rectangle(img, (left + border, top + border), (right - border, bottom - border), _LINE, 1)
            text = f"{belief[x, y]:.3f}"
            (tw, _), _ = cv2.getTextSize(text, font, scale, 1)
            ink = (0, 0, 0) if g > 127 else (255, 255, 255)
            cv2.putText(img, text, (left + (cell_px - tw) // 2, bottom - border - max(2, cell_px // 10)),
                        font, scale, ink, 1, cv2.LINE_AA)
            if (x, y) == tuple(robot):
                cv2.circle(img, (left + cell_px // 2, top + border + cell_px // 4), max(3, cell_px // 9),
                           _ORANGE, -1, cv2.LINE_AA)
    if caption:
        cv2.putText(img, caption, (4, strip - max(4, strip // 4)), font, max(0.35, strip / 50), (0, 0, 0), 1,
                    cv2.LINE_AA)
    return img


# -- the lab's named worlds ------------------------------------------------------------------

def w51pp(seed: int | np.random.Generator | None = None, **options) -> World:
    """5x1, green at (2, 0), robot at (0, 0); perfect sensor, perfect motion."""
    return World(5, 1, (), (), ((2, 0),), (), (0, 0), PERFECT_SENSOR, perfect_motion, seed, **options)


def w201pp(seed: int | np.random.Generator | None = None, **options) -> World:
    """20x1, green at (3, 0) and (12, 0), red at (7, 0), blue at (16, 0), robot at (0, 0); perfect sensor and motion."""
    return World(20, 1, (), ((7, 0),), ((3, 0), (12, 0)), ((16, 0),), (0, 0), PERFECT_SENSOR, perfect_motion,
                 seed, **options)


def w51ns(seed: int | np.random.Generator | None = None, **options) -> World:
    """5x1 as w51pp; noisy sensor (true color 0.8, each other color 0.05), perfect motion."""
    return World(5, 1, (), (), ((2, 0),), (), (0, 0), noisy_sensor(0.2), perfect_motion, seed, **options)


def w51na(seed: int | np.random.Generator | None = None, **options) -> World:
    """5x1 as w51pp; perfect sensor, noisy motion (intended square 0.8, each of its 4 neighbours 0.05, clipped)."""
    return World(5, 1, (), (), ((2, 0),), (), (0, 0), PERFECT_SENSOR, noisy_motion, seed, **options)


NAMED_WORLDS: dict[str, Callable[..., World]] = {f.__name__: f for f in (w51pp, w201pp, w51ns, w51na)}


def named_world(name: str, seed: int | np.random.Generator | None = None, **options) -> World:
    """One of NAMED_WORLDS; ``options`` go to World (verbose, stream)."""
    if name not in NAMED_WORLDS:
        raise GridWorldError(f"unknown world {name!r}; expected one of: {', '.join(NAMED_WORLDS)}")
    return NAMED_WORLDS[name](seed, **options)
