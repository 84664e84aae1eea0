"""The arena: the compiled MuJoCo model, its named ids (resolved once) and its plane geometry."""

from __future__ import annotations

import functools
import importlib.resources
import math
from collections.abc import Sequence
from pathlib import Path

import mujoco
import numpy as np

from leaps_mj.sim.geometry import Box, Layout

ARENA_XML = "arena.xml"
"""File name of the base arena inside the package's ``assets/`` folder."""

# Named elements the code relies on; arena.xml defines each of them.
AGENT_GEOM = "agent"
JOINTS = ("x", "y", "yaw")
OBSTACLE_BODY = "obstacles"
GOAL_BODY = "goals"
GOAL_MOCAP = "goal"
WALLS = ("wall_left", "wall_right", "wall_bottom", "wall_top")
SENSOR_OBSTACLE = "touch_obstacle"
SENSOR_WALL = "touch_wall"
PROBE_SITES = ("probe_ahead", "probe_left", "probe_right")
PROBE_SENSORS = ("ray_ahead", "ray_left", "ray_right")
"""The rangefinders of BLOCKED_AHEAD, BLOCKED_LEFT and BLOCKED_RIGHT, and their sites."""
CAMERA = "top"


class ArenaFileError(ValueError):
    """An arena MJCF file that MuJoCo cannot load, or that lacks an element the code needs."""


def asset_path(name: str = ARENA_XML) -> Path:
    """Path of a packaged asset (``leaps_mj/assets/<name>``), found through importlib.resources."""
    return Path(str(importlib.resources.files("leaps_mj") / "assets" / name))


class Arena:
    """A compiled arena model with its named ids resolved once, shared by the envs that use it.

    The model is never modified after construction (the goal marker is a mocap body, set in
    ``MjData``), so one Arena can serve many envs, each with its own ``MjData``.

    Attributes:
        model: The compiled ``mujoco.MjModel``.
        layout: The plane geometry read from it.
        timestep: The integration step (s).
        sensor_obstacle, sensor_wall: ``sensordata`` indices of the agent/obstacle and agent/walls
            contact counts.
        sensor_probes: ``sensordata`` indices of the three rangefinders (ahead, left, right).
        camera: Id of the top camera.
        goal_mocap: Mocap index of the goal marker.
    """

    def __init__(self, model: mujoco.MjModel, source: str = "<model>"):
        self.model = model
        self.source = source
        self.variant = None  # the leaps_mj.sim.variants.Variant it was built from, if any
        try:
            self._resolve(model)
        except KeyError as err:
            raise ArenaFileError(f"{source}: missing element the arena needs: {err}") from err

    def _resolve(self, m: mujoco.MjModel) -> None:
        for i, name in enumerate(JOINTS):
            j = m.joint(name)
            if int(j.qposadr[0]) != i or int(j.dofadr[0]) != i:
                raise ArenaFileError(f"{self.source}: joint {name!r} must be qpos/qvel entry {i}")
        if m.nq != 3 or m.nv != 3:
            raise ArenaFileError(f"{self.source}: the agent must be the only moving body")
        self.timestep = float(m.opt.timestep)
        self.sensor_obstacle = int(m.sensor_adr[m.sensor(SENSOR_OBSTACLE).id])
        self.sensor_wall = int(m.sensor_adr[m.sensor(SENSOR_WALL).id])
        probes = []
        for sensor, site in zip(PROBE_SENSORS, PROBE_SITES, strict=True):
            sid = m.sensor(sensor).id
            if m.sensor_type[sid] != mujoco.mjtSensor.mjSENS_RANGEFINDER or (
                m.sensor_objid[sid] != m.site(site).id
            ):
                raise ArenaFileError(f"{self.source}: {sensor!r} must be a rangefinder at {site!r}")
            if m.sensor_cutoff[sid] != 0:
                raise ArenaFileError(
                    f"{self.source}: {sensor!r} must have no cutoff (a probe reads its whole ray)"
                )
            probes.append(int(m.sensor_adr[sid]))
        self.sensor_probes = tuple(probes)
        self.camera = m.camera(CAMERA).id
        self.goal_mocap = int(m.body_mocapid[m.body(GOAL_MOCAP).id])
        self.agent_geom = m.geom(AGENT_GEOM).id
        self.layout = _read_layout(m, self.source)

    def scene_option(self) -> mujoco.MjvOption:
        """How frames draw the arena: MuJoCo's defaults without its rangefinder lines (the
        videos draw the probes' rays themselves, at a width one can see)."""
        option = mujoco.MjvOption()
        option.flags[mujoco.mjtVisFlag.mjVIS_RANGEFINDER] = False
        return option

    def make_data(self) -> mujoco.MjData:
        """A fresh ``MjData`` for this model (costs ~0.5 ms: create once per env and reuse)."""
        return mujoco.MjData(self.model)


FACE_DIGITS = 12
"""Significant digits a wall face is read back to: a wall placed at ``w + t`` with half-thickness
``t`` reads back as ``w`` only up to a rounding (a 2.0-wide floor as 1.9999999999999998), and a
corner goal at ``w`` would then lie outside the floor."""


def wall_face(value: float) -> float:
    """A wall's inner face as it was meant: the nearest number of FACE_DIGITS significant digits
    when it lies within 4 ulps of ``value`` (a rounding of the sum that placed the wall), else
    ``value`` itself."""
    value = float(value)
    meant = float(f"{value:.{FACE_DIGITS}g}")
    return meant if abs(meant - value) <= 4 * math.ulp(value) else value


def _read_layout(m: mujoco.MjModel, source: str) -> Layout:
    left, right, bottom, top = (m.geom(name) for name in WALLS)
    for wall in (left, right, bottom, top):
        _check_visible(m, wall.id, source)
    obstacle_body = m.body(OBSTACLE_BODY).id
    obstacles = []
    for g in range(m.ngeom):
        if m.geom_bodyid[g] != obstacle_body:
            continue
        if m.geom_type[g] != mujoco.mjtGeom.mjGEOM_BOX or abs(m.geom_quat[g][0]) != 1.0:
            raise ArenaFileError(f"{source}: obstacle geom {g} must be an axis-aligned box")
        _check_visible(m, g, source)
        (cx, cy, _), (hx, hy, _) = m.geom_pos[g], m.geom_size[g]
        obstacles.append(Box(float(cx), float(cy), float(hx), float(hy)))
    goal_body = m.body(GOAL_BODY).id
    goals = tuple(
        (float(m.site_pos[s][0]), float(m.site_pos[s][1]))
        for s in range(m.nsite)
        if m.site_bodyid[s] == goal_body
    )
    if not goals:
        raise ArenaFileError(f"{source}: the {GOAL_BODY!r} body has no goal sites")
    agent = m.geom(AGENT_GEOM)
    probe_angles = tuple(_probe_angle(m, name, source) for name in PROBE_SITES)
    ahead, to_left, to_right = probe_angles
    if abs(ahead) > 1e-9 or not 0.0 < to_left < math.pi or abs(to_left + to_right) > 1e-9:
        degrees = ", ".join(f"{math.degrees(a):.1f}" for a in probe_angles)
        raise ArenaFileError(
            f"{source}: the probe sites must point ahead (0), left (a > 0) and right (-a) of the "
            f"heading; they point at {degrees} degrees"
        )
    return Layout(
        xmin=wall_face(left.pos[0] + left.size[0]),
        xmax=wall_face(right.pos[0] - right.size[0]),
        ymin=wall_face(bottom.pos[1] + bottom.size[1]),
        ymax=wall_face(top.pos[1] - top.size[1]),
        obstacles=tuple(obstacles),
        goals=goals,
        goal_half_size=float(m.site(GOAL_MOCAP).size[0]),
        agent_radius=float(agent.size[0]),
        probe_angles=probe_angles,
    )


def _check_visible(m: mujoco.MjModel, g: int, source: str) -> None:
    """MuJoCo's rays (the probes' rangefinders) pass through a geom of alpha 0; the closed form
    would not, so a wall or obstacle must be visible."""
    mat = m.geom_matid[g]
    if (m.geom_rgba[g][3] if mat < 0 else m.mat_rgba[mat][3]) == 0:
        name = m.geom(g).name or f"geom {g}"
        raise ArenaFileError(
            f"{source}: {name!r} is invisible (alpha 0): the probes' rays would pass through it"
        )


def _probe_angle(m: mujoco.MjModel, name: str, source: str) -> float:
    """The angle of a probe's ray from the heading: its site's z axis in the agent's frame,
    which must lie in the plane, from the agent's centre (a rangefinder casts along it)."""
    site = m.site(name)
    if int(site.bodyid[0]) != m.body("agent").id or any(abs(v) > 0 for v in site.pos):
        raise ArenaFileError(f"{source}: site {name!r} must sit at the agent body's origin")
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, site.quat)
    zx, zy, zz = (float(v) for v in mat[2::3])  # the third column
    if abs(zz) > 1e-9:
        raise ArenaFileError(f"{source}: site {name!r} must point its z axis in the plane")
    return math.atan2(zy, zx)


def load_spec(path: str | Path | None = None) -> mujoco.MjSpec:
    """Parses an arena MJCF file (default: the packaged arena.xml) into an editable MjSpec.

    Raises:
        FileNotFoundError: The file does not exist (the message names the path).
        ArenaFileError: MuJoCo cannot parse it (the message names the path and MuJoCo's error).
    """
    path = Path(path) if path is not None else asset_path()
    if not path.is_file():
        raise FileNotFoundError(f"arena file not found: {path}")
    try:
        return mujoco.MjSpec.from_file(str(path))
    except ValueError as err:
        raise ArenaFileError(f"cannot load arena {path}: {err}") from err


def compile_spec(spec: mujoco.MjSpec, source: str) -> Arena:
    """Compiles an (edited) arena spec into an Arena."""
    try:
        model = spec.compile()
    except ValueError as err:
        raise ArenaFileError(f"cannot compile arena {source}: {err}") from err
    return Arena(model, source)


@functools.lru_cache(maxsize=8)
def _load_cached(path: str) -> Arena:
    return compile_spec(load_spec(path), path)


def load_arena(path: str | Path | None = None) -> Arena:
    """The arena of an MJCF file, default the packaged ``assets/arena.xml`` (cached per path)."""
    return _load_cached(str(Path(path) if path is not None else asset_path()))


def build_model(
    extra_obstacles: Sequence[Box] = (),
    goals: Sequence[tuple[float, float]] | None = None,
    obstacle: Box | None = None,
    base: str | Path | None = None,
    *,
    size: tuple[float, float] | None = None,
    obstacles: Sequence[Box] | None = None,
) -> Arena:
    """An arena model edited in code from the base model (MjSpec): what
    :func:`leaps_mj.sim.variants.build_arena` compiles (it also records the arena as data).

    Args:
        extra_obstacles: Boxes added to the ``obstacles`` body (same class as the base obstacle).
        goals: Replaces the goal corners (the sites random goals are drawn from).
        obstacle: Replaces the central obstacle's centre and half-sizes.
        base: The MJCF file to start from (default: the packaged arena.xml).
        size: (width, height) of the walled floor, lower-left corner at the origin; walls, floor
            and the top camera follow. The goal corners move with it unless ``goals`` is given.
        obstacles: Replaces every obstacle (``obstacle`` and ``extra_obstacles`` then unused).
    """
    spec = load_spec(base)
    height = spec.geom("obstacle").size[2]
    body, default = spec.body(OBSTACLE_BODY), spec.find_default("obstacle")
    if obstacles is not None:
        for g in list(body.geoms):
            spec.delete(g)
        extra_obstacles = obstacles
    elif obstacle is not None:
        g = spec.geom("obstacle")
        g.pos = [obstacle.cx, obstacle.cy, g.pos[2]]
        g.size = [obstacle.hx, obstacle.hy, height]
    start = 0 if obstacles is not None else 1
    for i, b in enumerate(extra_obstacles, start=start):
        body.add_geom(
            default=default,
            name="obstacle" if i == 0 else f"obstacle_{i}",
            pos=[b.cx, b.cy, height],
            size=[b.hx, b.hy, height],
        )
    if size is not None:
        w, h = (float(v) for v in size)
        _resize(spec, w, h)
        if goals is None:
            goals = [(0.0, 0.0), (0.0, h), (w, 0.0), (w, h)]
    if goals is not None:
        goal_body, goal_default = spec.body(GOAL_BODY), spec.find_default("goal")
        z = spec.site("goal_00").pos[2]
        for site in list(goal_body.sites):
            spec.delete(site)
        for i, (gx, gy) in enumerate(goals):
            goal_body.add_site(default=goal_default, name=f"goal_{i}", pos=[gx, gy, z])
    arena = compile_spec(spec, f"variant of {base or asset_path()}")
    return arena


def _resize(spec: mujoco.MjSpec, w: float, h: float) -> None:
    """Moves the walls' inner faces to x = 0, w and y = 0, h; floor and camera follow."""
    left, right, bottom, top = (spec.geom(name) for name in WALLS)
    t, z = left.size[0], left.size[2]  # half thickness, half height
    reach = 2 * t  # walls overlap at the corners, as in arena.xml
    left.pos, left.size = [-t, h / 2, z], [t, h / 2 + reach, z]
    right.pos, right.size = [w + t, h / 2, z], [t, h / 2 + reach, z]
    bottom.pos, bottom.size = [w / 2, -t, z], [w / 2 + reach, t, z]
    top.pos, top.size = [w / 2, h + t, z], [w / 2 + reach, t, z]
    floor = spec.geom("floor")
    floor.pos = [w / 2, h / 2, floor.pos[2]]
    floor.size = [w / 2 + reach, h / 2 + reach, floor.size[2]]
    camera = spec.camera(CAMERA)
    camera.pos = [w / 2, h / 2, camera.pos[2]]
    camera.fovy = max(w, h) + 2 * t  # orthographic: the visible height, walls included
