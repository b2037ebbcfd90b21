"""The static PyBullet scene of a Map: every wall a vertical quad of triangles, and a floor.

The scene is built from ``Map.walls``, the segments a ray can hit (bounds, box edges, thin
walls; a raster map's occupied/free borders), each one a vertical rectangle of two
triangles from the floor to the wall height. A ray meets a triangle exactly (to 1e-15 m);
Bullet's ray test against a box shape is not exact near its edges (a few rays in a hundred
off by centimetres to tens of centimetres, in our measurements), and a zero-thickness wall
stays zero-thick. Boxes are therefore hollow: nothing may stand inside
one, which the simulator checks wherever it places the robot. Walls of one surface share
their mesh bodies, so a ray's hit body says what the wall it met is made of.
"""

from __future__ import annotations

from dataclasses import dataclass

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


@dataclass(frozen=True)
class Scene:
    """The static bodies of a Map in one physics client.

    walls: the wall mesh bodies' ids; surfaces: the surface name of each (a key of
    maps.SURFACES), aligned with ``walls``; floor: the floor plane's id.
    """

    walls: tuple[int, ...]
    surfaces: tuple[str, ...]
    floor: int

    @property
    def bodies(self) -> tuple[int, ...]:
        """Every static body: the walls, then the floor."""
        return (*self.walls, self.floor)


def build_world(map: Map, client: int, *, wall_height_m: float = 0.5) -> Scene:
    """Create the static bodies of ``map`` in physics client ``client``.

    The walls (mesh bodies of up to QUADS_PER_MESH quads of one surface each, z from 0 to
    ``wall_height_m``) are in collision group WORLD; the floor is a plane at z = 0 in group
    FLOOR, which no body collides with. Rays see both; ``collisionFilterMask=WORLD`` sees the
    walls.
    """
    all_walls = np.asarray(map.walls, dtype=np.float64).reshape(-1, 4)
    keep = np.hypot(all_walls[:, 2] - all_walls[:, 0], all_walls[:, 3] - all_walls[:, 1]) > 0.0
    names = np.array(map.wall_surfaces, dtype=object)
    bodies, surfaces = [], []
    for surface in dict.fromkeys(map.wall_surfaces):
        walls = all_walls[keep & (names == surface)]
        for start in range(0, len(walls), QUADS_PER_MESH):
            bodies.append(_wall_mesh(walls[start:start + QUADS_PER_MESH], client, wall_height_m))
            surfaces.append(surface)
    plane = p.createCollisionShape(p.GEOM_PLANE, physicsClientId=client)
    floor = p.createMultiBody(0.0, plane, -1, [0.0, 0.0, 0.0], physicsClientId=client)
    p.setCollisionFilterGroupMask(floor, -1, FLOOR, RAYS, physicsClientId=client)
    return Scene(tuple(bodies), tuple(surfaces), floor)


def _wall_mesh(part: np.ndarray, client: int, wall_height_m: float) -> int:
    """One static mesh body of the walls ``part`` (K, 4), each a vertical quad; its id."""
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
    return body
