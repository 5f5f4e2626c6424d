"""Procedural, seeded environments for the 0.2 m reference robot: a chamber and an obstacle.

:func:`make_cavity` builds a watertight chamber (free space inside it, the ``"cavity"``
rule); :func:`make_obstacle` one closed obstacle in open space (free space outside it,
the ``"outside"`` rule).

Geometry, in the robot-base frame (base at the origin, pointing along +z):

* an insertion port: a cylinder of radius ``port_radius`` from ``z = -port_depth``
  up to the chamber floor at ``z = floor_height`` (the base sits inside it). It is
  25 mm wide in radius, 15 mm more than the disks: the mixture component of the body
  near the base spreads a few millimetres across the axis, and in a tight port its
  Gaussian tails meet the port's edge on every side; the bound then adds one half-space
  per facet of that edge at every waypoint, a floor (about 0.17 per waypoint with a
  12 mm port) that no motion can lower;
* the chamber: a flat floor and a spherical dome of radius ``chamber_radius``
  centred on the axis at floor height. The straight robot (0.2 m) and the bent
  robot's tip (within about 0.2 m of the base) fit inside it;
* ``n_obstacles`` spheres floating inside the chamber, placed by a seeded
  generator off the robot's axis (the straight home shape stays clear by
  ``axis_clearance``), away from the wall, the floor and each other. Bending
  motions sweep through them, so straight-line motions between configurations on
  either side of an obstacle collide.

The wall is one surface of revolution and the obstacles are separate closed
spheres, so the union is watertight and ray parity gives "inside the chamber and
outside every obstacle": free space under the ``"cavity"`` rule. About 6,000
triangles with the defaults.

The obstacle is a sphere or a rounded box beside the robot's axis, at the height the
bent shapes sweep through (the reference robot's tips reach 0.08-0.15 m sideways; with
the defaults about 15 % of random displacements bring the body into it), with the
straight home shape ``axis_clearance`` clear of it. A seed turns it about the axis.
"""

from __future__ import annotations

import numpy as np
import trimesh

from tdcr_mdn.planning.environment import Environment


def chamber_profile(
    *,
    chamber_radius: float,
    port_radius: float,
    port_depth: float,
    floor_height: float,
    n_arc: int,
) -> np.ndarray:
    """The wall's profile ``[M, 2]`` (radius, height) m, from the bottom pole to the top one."""
    theta = np.linspace(0.0, np.pi / 2, n_arc)
    dome = np.column_stack(
        [chamber_radius * np.cos(theta), floor_height + chamber_radius * np.sin(theta)]
    )
    dome[-1, 0] = 0.0
    floor = np.linspace(port_radius, chamber_radius, 8)[1:-1]
    return np.vstack(
        [
            [[0.0, -port_depth], [port_radius, -port_depth], [port_radius, floor_height]],
            np.column_stack([floor, np.full_like(floor, floor_height)]),
            dome,
        ]
    )


def place_obstacles(
    rng: np.random.Generator,
    *,
    n_obstacles: int,
    radius_range: tuple[float, float],
    distance_range: tuple[float, float],
    polar_range_deg: tuple[float, float],
    chamber_radius: float,
    floor_height: float,
    axis_clearance: float,
    wall_gap: float,
    robot_length: float,
    max_tries: int = 10_000,
) -> tuple[np.ndarray, np.ndarray]:
    """Seeded rejection sampling of sphere obstacles. Returns centres ``[n, 3]`` m, radii ``[n]`` m.

    Azimuths are spread evenly (with jitter) so the obstacles surround the axis.
    """
    centres: list[np.ndarray] = []
    radii: list[float] = []
    for k in range(n_obstacles):
        for _ in range(max_tries):
            r = rng.uniform(*radius_range)
            dist = rng.uniform(*distance_range)
            polar = np.radians(rng.uniform(*polar_range_deg))
            azimuth = 2 * np.pi * (k + rng.uniform(-0.3, 0.3)) / max(n_obstacles, 1)
            c = dist * np.array(
                [np.sin(polar) * np.cos(azimuth), np.sin(polar) * np.sin(azimuth), np.cos(polar)]
            )
            # Distance from the straight home shape (segment from 0 to robot_length on z).
            nearest_on_axis = np.array([0.0, 0.0, np.clip(c[2], 0.0, robot_length)])
            ok = (
                np.linalg.norm(c - nearest_on_axis) >= r + axis_clearance
                and c[2] - r >= floor_height + wall_gap
                and np.linalg.norm(c - [0.0, 0.0, floor_height]) + r <= chamber_radius - wall_gap
                and all(
                    np.linalg.norm(c - c2) >= r + r2 + wall_gap
                    for c2, r2 in zip(centres, radii, strict=True)
                )
            )
            if ok:
                centres.append(c)
                radii.append(r)
                break
        else:
            raise ValueError(
                f"cavity: could not place obstacle {k + 1} of {n_obstacles} in {max_tries} tries; "
                "use fewer or smaller obstacles (env.n_obstacles, env.obstacle_radius)"
            )
    return np.reshape(centres, (-1, 3)), np.asarray(radii, dtype=np.float64)


def obstacle_meshes(
    centres: np.ndarray, radii: np.ndarray, *, subdivisions: int
) -> list[trimesh.Trimesh]:
    """Closed icospheres: centres ``[n, 3]`` m, radii ``[n]`` m."""
    spheres = []
    for c, r in zip(centres, radii, strict=True):
        sphere = trimesh.creation.icosphere(subdivisions=subdivisions, radius=r)
        sphere.apply_translation(c)
        spheres.append(sphere)
    return spheres


def _check_dimensions(
    chamber_radius: float,
    port_radius: float,
    wall_gap: float,
    robot_length: float,
    n_obstacles: int,
) -> None:
    if not 0 < port_radius < chamber_radius:
        raise ValueError(
            f"port_radius={port_radius} must be positive and below chamber_radius={chamber_radius}"
        )
    if robot_length >= chamber_radius - wall_gap:
        raise ValueError(
            f"chamber_radius={chamber_radius} m leaves no room for a robot of "
            f"robot_length={robot_length} m"
        )
    if n_obstacles < 0:
        raise ValueError(f"n_obstacles={n_obstacles}: must be >= 0")


def _scale(robot_length: float, design_length: float | None) -> float:
    """The factor ``robot_length / design_length`` of an environment's lengths (1: None)."""
    if design_length is None:
        return 1.0
    if not (design_length > 0 and robot_length > 0):
        raise ValueError(
            f"env.design_length={design_length}, env.robot_length={robot_length}: must be > 0 (m)"
        )
    return robot_length / design_length


def make_cavity(
    seed: int = 0,
    *,
    chamber_radius: float = 0.26,
    port_radius: float = 0.025,
    port_depth: float = 0.03,
    floor_height: float = 0.01,
    n_obstacles: int = 4,
    obstacle_radius: tuple[float, float] = (0.02, 0.035),
    obstacle_distance: tuple[float, float] = (0.10, 0.17),
    obstacle_polar_deg: tuple[float, float] = (30.0, 70.0),
    axis_clearance: float = 0.03,
    wall_gap: float = 0.01,
    robot_length: float = 0.2,
    design_length: float | None = None,
    sections: int = 64,
    arc_points: int = 30,
    obstacle_subdivisions: int = 2,
    name: str = "cavity",
) -> Environment:
    """Build the seeded cavity environment (mesh in the robot-base frame, metres).

    Args:
        seed: seeds obstacle placement; same seed, same mesh.
        chamber_radius: dome radius, m, centred on the axis at floor height.
        port_radius, port_depth: insertion port radius and depth below the base, m.
        floor_height: chamber floor height above the base, m.
        n_obstacles: number of floating spheres.
        obstacle_radius, obstacle_distance: ranges for sphere radius and centre
            distance from the base, m.
        obstacle_polar_deg: range of the centres' angle from the +z axis, degrees.
        axis_clearance: gap between obstacles and the straight home shape, m.
        wall_gap: gap between obstacles and the wall, the floor and each other, m.
        robot_length: length of the straight home shape kept clear, m.
        design_length: the robot length, m, that every other length is given for: with
            it, they are scaled by ``robot_length / design_length`` (a chamber built
            around a longer robot); None: as given.
        sections, arc_points, obstacle_subdivisions: tessellation (triangle count).
        name: environment name.

    Returns:
        A watertight ``"cavity"`` :class:`Environment` with its base at the origin.
    """
    k = _scale(robot_length, design_length)
    chamber_radius, port_radius, port_depth = k * chamber_radius, k * port_radius, k * port_depth
    floor_height, axis_clearance, wall_gap = k * floor_height, k * axis_clearance, k * wall_gap
    obstacle_radius = tuple(k * r for r in obstacle_radius)
    obstacle_distance = tuple(k * d for d in obstacle_distance)
    _check_dimensions(chamber_radius, port_radius, wall_gap, robot_length, n_obstacles)
    rng = np.random.default_rng(seed)
    profile = chamber_profile(
        chamber_radius=chamber_radius,
        port_radius=port_radius,
        port_depth=port_depth,
        floor_height=floor_height,
        n_arc=arc_points,
    )
    parts = [trimesh.creation.revolve(profile, sections=sections)]
    centres, radii = place_obstacles(
        rng,
        n_obstacles=n_obstacles,
        radius_range=tuple(obstacle_radius),
        distance_range=tuple(obstacle_distance),
        polar_range_deg=tuple(obstacle_polar_deg),
        chamber_radius=chamber_radius,
        floor_height=floor_height,
        axis_clearance=axis_clearance,
        wall_gap=wall_gap,
        robot_length=robot_length,
    )
    parts += obstacle_meshes(centres, radii, subdivisions=obstacle_subdivisions)
    mesh = trimesh.util.concatenate(parts)
    mesh.merge_vertices()
    info = {"seed": seed, "obstacle_centres": centres, "obstacle_radii": radii}
    env = Environment(mesh, free_space="cavity", name=name, info=info)
    env.check_base()
    return env


OBSTACLE_SHAPES = ("sphere", "box")


def rounded_box(
    extents: tuple[float, ...], rounding: float, *, subdivisions: int
) -> trimesh.Trimesh:
    """A closed box with rounded edges and corners, centred at the origin.

    Args:
        extents: ``(x, y, z)`` full sides, m, rounding included.
        rounding: radius of the edges and corners, m (``0 < rounding <= min(extents) / 2``).
        subdivisions: icosphere level of the corners (triangle count).

    Returns:
        The convex hull of eight corner spheres (a watertight convex mesh).
    """
    extents = tuple(float(e) for e in extents)
    if len(extents) != 3 or not 0 < rounding <= min(extents) / 2:
        raise ValueError(
            f"extents={list(extents)}, rounding={rounding}: expected three sides and "
            "0 < rounding <= half the shortest side"
        )
    corner = trimesh.creation.icosphere(subdivisions=subdivisions, radius=rounding).vertices
    half = np.asarray(extents) / 2 - rounding
    signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).reshape(3, -1).T
    points = (signs * half)[:, None, :] + corner[None]
    return trimesh.convex.convex_hull(points.reshape(-1, 3))


def make_obstacle(
    seed: int = 0,
    *,
    shape: str = "sphere",
    radius: float = 0.035,
    extents: tuple[float, ...] = (0.06, 0.06, 0.06),
    rounding: float = 0.01,
    axis_distance: float = 0.07,
    height: float = 0.10,
    azimuth_deg: float | None = None,
    axis_clearance: float = 0.02,
    robot_length: float = 0.2,
    design_length: float | None = None,
    subdivisions: int = 3,
    name: str = "obstacle",
) -> Environment:
    """Build one closed obstacle beside the robot (mesh in the robot-base frame, metres).

    Args:
        seed: draws the azimuth when ``azimuth_deg`` is None; same seed, same mesh.
        shape: ``"sphere"`` or ``"box"`` (a rounded box, see :func:`rounded_box`).
        radius: sphere radius, m.
        extents, rounding: box sides and edge radius, m; the box turns with the azimuth
            (one face towards the axis).
        axis_distance: distance of the centre from the robot's axis (+z), m.
        height: height of the centre above the base, m.
        azimuth_deg: direction of the centre about the axis from +x, degrees.
        axis_clearance: the least distance between the obstacle and the straight home
            shape (the segment from the base to ``robot_length`` on +z), m.
        robot_length: length of the home shape kept clear, m.
        design_length: the robot length, m, that every other length is given for (scaled
            by ``robot_length / design_length``, as in :func:`make_cavity`); None: as given.
        subdivisions: icosphere level (triangle count: 1,280 for a sphere at level 3).
        name: environment name.

    Returns:
        A ``"outside"`` :class:`Environment` (free space outside the obstacle), base at
        the origin; ``info`` has the seed, the shape, the centre and the home clearance.

    Raises:
        ValueError: an unknown shape, bad sizes, or an obstacle closer than
            ``axis_clearance`` to the home shape.
    """
    if shape not in OBSTACLE_SHAPES:
        raise ValueError(f"env.shape={shape!r}: allowed are {OBSTACLE_SHAPES}")
    if shape == "sphere" and not radius > 0:
        raise ValueError(f"env.radius={radius}: must be > 0 (metres)")
    k = _scale(robot_length, design_length)
    radius, rounding, axis_distance, height = (
        k * radius,
        k * rounding,
        k * axis_distance,
        k * height,
    )
    extents, axis_clearance = tuple(k * e for e in extents), k * axis_clearance
    rng = np.random.default_rng(seed)
    azimuth = np.radians(rng.uniform(0.0, 360.0) if azimuth_deg is None else azimuth_deg)
    if shape == "sphere":
        mesh = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius)
    else:
        mesh = rounded_box(tuple(extents), rounding, subdivisions=subdivisions)
        mesh.apply_transform(trimesh.transformations.rotation_matrix(azimuth, [0, 0, 1]))
    centre = np.array([axis_distance * np.cos(azimuth), axis_distance * np.sin(azimuth), height])
    mesh.apply_translation(centre)
    home = np.column_stack([np.zeros(201), np.zeros(201), np.linspace(0.0, robot_length, 201)])
    info = {"seed": seed, "shape": shape, "centre": centre}
    env = Environment(mesh, free_space="outside", name=name, info=info)
    env.info["home_clearance"] = float(env.clearance(home).min())
    if not env.path_is_free(home, clearance=axis_clearance):
        raise ValueError(
            f"{name}: the obstacle comes {env.info['home_clearance']:.4f} m from the straight "
            f"home shape, less than env.axis_clearance={axis_clearance} m: move it "
            "(env.axis_distance, env.height) or make it smaller"
        )
    env.check_base()
    return env
