import cv2
import numpy as np

from beliefbot.maps import Map, Pose
from beliefbot.maps.render import WALL, MapView, WallLayer, draw_walls


def test_walls_are_the_pixels_of_drawing_each_segment_alone(rng):
    # many short walls, some outside the view: the same pixels as one cv2.line per segment
    a = rng.uniform(-1.0, 5.0, (3000, 2))
    m = Map(name="scan", bounds=(0.0, 0.0, 4.0, 3.0), start=Pose(1, 1, 0),
            segments=np.hstack([a, a + rng.normal(0.0, 0.1, (3000, 2))]),
            boxes=[[1.0, 1.0, 1.5, 1.2]])
    for view in (MapView.fit(m, 300), MapView((1.0, 0.5, 2.0, 1.5), 200.0, 10)):
        img = view.blank()
        draw_walls(img, view, m)
        expected = view.blank()
        x0, y0, x1, y1 = m.boxes[0]
        (c0, r0), (c1, r1) = view.to_px(np.array([[x0, y1], [x1, y0]]))
        cv2.rectangle(expected, (int(c0), int(r0)), (int(c1), int(r1)), WALL, thickness=-1)
        for seg in m.walls:
            (c0, r0), (c1, r1) = view.to_px(seg.reshape(2, 2))
            cv2.line(expected, (int(c0), int(r0)), (int(c1), int(r1)), WALL, 2, cv2.LINE_AA)
        np.testing.assert_array_equal(img, expected)
        assert (img != 255).any()


def test_a_wall_layer_drawn_once_lays_the_walls_draw_walls_draws(rng):
    a = rng.uniform(-1.0, 5.0, (3000, 2))
    m = Map(name="scan", bounds=(0.0, 0.0, 4.0, 3.0), start=Pose(1, 1, 0),
            segments=np.hstack([a, a + rng.normal(0.0, 0.1, (3000, 2))]),
            boxes=[[1.0, 1.0, 1.5, 1.2]])
    view = MapView.fit(m, 300)
    layer = WallLayer.draw(view, m)
    for background in (view.blank(), rng.integers(0, 256, view.blank().shape, dtype=np.uint8)):
        direct, laid = background.copy(), background.copy()
        draw_walls(direct, view, m)
        layer.on(laid)
        diff = np.abs(direct.astype(int) - laid)
        # OpenCV blends each line into the last in integers, the layer all of them at once: a
        # level or two apart where anti-aliased edges overlap, never a visible difference
        assert diff.max() <= 8 and (diff > 2).mean() < 0.005 and diff.mean() < 0.2
        assert ((direct != background).any(axis=2) == (laid != background).any(axis=2)).mean() > 0.99
