"""The static PyBullet scene of a Map: every wall a vertical quad of triangles, and a floor.

The scene is built from ``Map.walls``, the segments a ray can hit (bounds, box edges, thin
walls; a raster map's occupied/free borders), each one a vertical rectangle of two
triangles from the floor to the wall height. A ray meets a triangle exactly (to 1e-15 m);
Bullet's ray test against a box shape is not exact near its edges (a few rays in a hundred
off by centimetres to tens of centimetres, in our measurements), and a zero-thickness wall
stays zero-thick. Boxes are therefore hollow: nothing may stand inside
one, which the simulator checks wherever it places the robot.
"""

from __future__ import annotations

import numpy as np
from .bullet import p

from beliefbot.maps import Map

# Collision filter groups. Bullet gives every ray group 1 (RAYS); a body is seen by rays only
# if its mask has that bit. The robot's mask lacks it, so no ray ever hits the robot itself.
RAYS = 1
WORLD = 2
ROBOT = 4
FLOOR = 8
#: walls per mesh body: PyBullet copies a mesh through a fixed buffer, slow past a few thousand
QUADS_PER_MESH = 4096
# the two triangles of a quad with corners (a, floor), (b, floor), (b, top), (a, top)
_QUAD_TRIANGLES = np.array([0, 1, 2, 0, 2, 3])


def build_world(map: Map, client: int, *, wall_height_m: float = 0.5) -> list[int]:
    """Create the static bodies of ``map`` in physics client ``client``; returns their ids.

    The walls (mesh bodies of up to QUADS_PER_MESH quads, z from 0 to ``wall_height_m``) are
    in collision group WORLD; the floor, last in the list, is a plane at z = 0 in group FLOOR,
    which no body collides with. Rays see both; ``collisionFilterMask=WORLD`` sees the walls.
    """
    walls = np.asarray(map.walls, dtype=np.float64).reshape(-1, 4)
    walls = walls[np.hypot(walls[:, 2] - walls[:, 0], walls[:, 3] - walls[:, 1]) > 0.0]
    bodies = []
    for start in range(0, len(walls), QUADS_PER_MESH):
        part = walls[start:start + QUADS_PER_MESH]
        corners = np.zeros((len(part), 4, 3))
        corners[:, [0, 3], 0:2] = part[:, None, 0:2]
        corners[:, [1, 2], 0:2] = part[:, None, 2:4]
        corners[:, 2:, 2] = wall_height_m
        indices = (np.arange(len(part))[:, None] * 4 + _QUAD_TRIANGLES).ravel()
        shape = p.createCollisionShape(p.GEOM_MESH, vertices=corners.reshape(-1, 3).tolist(),
                                       indices=indices.tolist(), flags=p.GEOM_FORCE_CONCAVE_TRIMESH,
                                       physicsClientId=client)
        body = p.createMultiBody(0.0, shape, -1, [0.0, 0.0, 0.0], physicsClientId=client)
        p.setCollisionFilterGroupMask(body, -1, WORLD, RAYS | ROBOT, physicsClientId=client)
        bodies.append(body)
    plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=client)
    floor = p.createMultiBody(0.0, plane, -1, [0.0, 0.0, 0.0], physicsClientId=client)
    p.setCollisionFilterGroupMask(floor, -1, FLOOR, RAYS, physicsClientId=client)
    return [*bodies, floor]
