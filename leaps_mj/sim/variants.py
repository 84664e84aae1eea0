"""Arena variants as data: a small JSON or TOML file -> Variant -> compiled Arena.

A variant names the floor's size, its obstacles (axis-aligned boxes) and its goals: fixed points
(the four corners by default) or ``"free"``, a goal drawn uniformly over the free space for every
episode. Fields left out are the base arena's (1 x 1, the central 0.2 block, corner goals);
``"obstacles": []`` is an empty floor. Walls, agent, contacts and rewards are always the base
arena's. Example::

    {"name": "two blocks", "size": [1.0, 1.0],
     "obstacles": [{"center": [0.5, 0.3], "size": [0.2, 0.1]},
                   {"center": [0.3, 0.75], "size": [0.1, 0.1]}],
     "goals": "corners"}
"""

from __future__ import annotations

import functools
import json
import math
import re
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from shapely import box as shp_box
from shapely import union_all

from leaps_mj.errors import UserError, clip_text
from leaps_mj.sim.arena import Arena, build_model, load_arena
from leaps_mj.sim.freespace import free_space, goal_box
from leaps_mj.sim.geometry import Box, Layout
from leaps_mj.sim.starts import MIN_OBSTACLE_CLEARANCE

GOAL_KINDS = ("corners", "free")
FREE_GOAL_MARGIN = 0.15
"""A ``free`` goal keeps at least this distance from every wall and obstacle surface."""
SIZE_RANGE = (0.3, 5.0)
MAX_OBSTACLES = 32
MAX_GOALS = 64
MAX_FILE_BYTES = 1_000_000
KEYS = ("name", "size", "obstacles", "goals")


class VariantError(UserError, ValueError):
    """A variant file or value that cannot make an arena; the message names the field."""


@dataclass(frozen=True)
class Variant:
    """An arena layout as data (hashable: arenas are cached per variant).

    Attributes:
        size: (width, height) of the floor; the walls' inner faces are x = 0, w and y = 0, h.
        obstacles: Axis-aligned boxes (centre and half-sizes).
        goals: Fixed goal points, or None for the four corners of the floor.
        free_goals: Draw each episode's goal uniformly over the free space instead (at least
            FREE_GOAL_MARGIN from walls and obstacles); the corners stay as markers.
        name: Shown in tables and figures.
    """

    size: tuple[float, float] = (1.0, 1.0)
    obstacles: tuple[Box, ...] = (Box(0.5, 0.5, 0.1, 0.1),)
    goals: tuple[tuple[float, float], ...] | None = None
    free_goals: bool = False
    name: str = field(default="", compare=False)

    @property
    def corners(self) -> tuple[tuple[float, float], ...]:
        w, h = self.size
        return ((0.0, 0.0), (0.0, h), (w, 0.0), (w, h))

    @property
    def goal_points(self) -> tuple[tuple[float, float], ...]:
        return self.goals if self.goals is not None else self.corners

    def to_dict(self) -> dict[str, Any]:
        goals: Any = "free" if self.free_goals else "corners"
        if self.goals is not None:
            goals = [list(g) for g in self.goals]
        return {
            "name": self.name,
            "size": list(self.size),
            "obstacles": [
                {"center": [b.cx, b.cy], "size": [2 * b.hx, 2 * b.hy]} for b in self.obstacles
            ],
            "goals": goals,
        }

    def arena(self) -> Arena:
        """The compiled arena (cached per variant)."""
        return _build(self)

    @property
    def layout(self) -> Layout:
        """The plane geometry, without compiling a model (equal to ``arena().layout``)."""
        return _plain_layout(self)


BASE = Variant(name="base")
"""The packaged arena (assets/arena.xml) as a variant."""


def _build(v: Variant) -> Arena:
    # Keyed by the name too (equality leaves it out): an arena records the variant it was
    # built from, name included, whatever was built before it.
    return _build_named(v, v.name)


@functools.lru_cache(maxsize=64)
def _build_named(v: Variant, name: str) -> Arena:
    if v == BASE and name in ("", BASE.name):
        return load_arena()
    arena = build_model(size=v.size, obstacles=v.obstacles, goals=v.goals)
    arena.variant = v
    return arena


def build_arena(
    extra_obstacles: Sequence[Box] = (),
    goals: Sequence[tuple[float, float]] | None = None,
    obstacle: Box | None = None,
    base: str | Path | None = None,
    *,
    size: tuple[float, float] | None = None,
    obstacles: Sequence[Box] | None = None,
) -> Arena:
    """An arena variant made in code from the base model; :func:`load_variant` makes one from
    a file. The arguments are :func:`leaps_mj.sim.arena.build_model`'s; an arena built from the
    packaged floor records itself as a :class:`Variant`, so replays draw it."""
    arena = build_model(extra_obstacles, goals, obstacle, base, size=size, obstacles=obstacles)
    lay = arena.layout
    if base is None:  # the packaged floor starts at the origin: describe the arena as data
        arena.variant = Variant(
            size=(lay.xmax, lay.ymax),
            obstacles=lay.obstacles,
            goals=None if goals is None and size is not None else lay.goals,
            name="built in code",
        )
    return arena


def arena_variant(arena: Arena) -> Variant | None:
    """The variant an arena was built from; None for the packaged base arena."""
    return getattr(arena, "variant", None)


# --- reading and checking ------------------------------------------------------------------------


def load_variant(path: str | Path) -> Variant:
    """Reads a variant file (``.json`` or ``.toml``) and checks it.

    Raises:
        VariantError: The file is missing, unreadable or not JSON/TOML, or a field is wrong
            (the message names the file and the field).
    """
    path = Path(path)
    if path.suffix.lower() not in (".json", ".toml"):
        raise VariantError(f"{path}: an arena variant is a .json or .toml file")
    try:
        if path.stat().st_size > MAX_FILE_BYTES:
            raise VariantError(f"{path}: larger than {MAX_FILE_BYTES} bytes: not an arena file")
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise VariantError(f"{path}: no such arena file") from None
    except IsADirectoryError:
        raise VariantError(f"{path}: is a directory, not an arena file") from None
    except UnicodeDecodeError as e:
        raise VariantError(f"{path}: not UTF-8 text (byte {e.start})") from None
    except OSError as e:
        raise VariantError(f"{path}: cannot read it ({e.strerror})") from None
    try:
        if path.suffix.lower() == ".toml":
            doc = tomllib.loads(text)
        else:
            doc = json.loads(text, object_pairs_hook=_no_repeated_keys)
    except json.JSONDecodeError as e:
        raise VariantError(f"{path}:{e.lineno}:{e.colno}: not JSON ({e.msg})") from None
    except tomllib.TOMLDecodeError as e:
        raise VariantError(_toml_error(path, e, text)) from None
    except _RepeatedKey as e:
        raise VariantError(f"{path}: the key {e.key!r} is given twice") from None
    except RecursionError:
        raise VariantError(f"{path}: nested too deeply to be an arena file") from None
    except ValueError as e:  # e.g. an integer beyond Python's digit limit
        raise VariantError(f"{path}: not a valid file ({clip_text(str(e))})") from None
    return from_dict(doc, str(path))


class _RepeatedKey(ValueError):
    def __init__(self, key: str):
        super().__init__(key)
        self.key = key


def _no_repeated_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """A JSON object, refused when a key repeats (json.loads would keep the last silently)."""
    out: dict[str, Any] = {}
    for key, value in pairs:
        if key in out:
            raise _RepeatedKey(key)
        out[key] = value
    return out


_TOML_WHERE = re.compile(r"^(?P<msg>.*?) \(at line (?P<line>\d+), column (?P<col>\d+)\)$")
_TOML_END = re.compile(r"^(?P<msg>.*?) \(at end of document\)$")


def _toml_error(path: Path, e: tomllib.TOMLDecodeError, text: str) -> str:
    """``FILE:LINE:COL: not TOML (...)``, as a JSON error reads (the end of the document: the
    line after its last)."""
    if m := _TOML_WHERE.match(str(e)):
        return f"{path}:{m.group('line')}:{m.group('col')}: not TOML ({m.group('msg')})"
    if m := _TOML_END.match(str(e)):
        line = text.count("\n") + 1
        return f"{path}:{line}:1: not TOML ({m.group('msg')}: the file ends first)"
    return f"{path}: not TOML ({e})"


def from_dict(doc: Any, where: str = "arena") -> Variant:
    """Builds and checks a variant from its JSON/TOML form (see the module docstring)."""
    if not isinstance(doc, dict):
        raise VariantError(f"{where}: an arena variant is a table/object, got {type(doc).__name__}")
    for key in doc:
        if key not in KEYS:
            raise VariantError(f"{where}: unknown field {key!r} (fields: {', '.join(KEYS)})")
    stem = Path(where).stem if where != "arena" else ""
    name = doc.get("name", "".join(c if c.isprintable() else "?" for c in stem))
    if not isinstance(name, str) or not name.isprintable():
        raise VariantError(
            f"{where}: name must be one line of printable text, got {clip_text(repr(name))}"
        )
    size = _pair(doc.get("size", [1.0, 1.0]), f"{where}: size")
    for v in size:
        if not SIZE_RANGE[0] <= v <= SIZE_RANGE[1]:
            raise VariantError(f"{where}: size {list(size)}: each side must be in {SIZE_RANGE}")
    raw = doc.get("obstacles", BASE.to_dict()["obstacles"])
    if not isinstance(raw, list):
        raise VariantError(f"{where}: obstacles must be a list of boxes")
    if len(raw) > MAX_OBSTACLES:
        raise VariantError(f"{where}: obstacles: at most {MAX_OBSTACLES}, got {len(raw)}")
    obstacles = tuple(_box(o, f"{where}: obstacles[{i}]") for i, o in enumerate(raw))
    goals_doc = doc.get("goals", "corners")
    goals, free = None, False
    if isinstance(goals_doc, str):
        if goals_doc not in GOAL_KINDS:
            raise VariantError(
                f"{where}: goals {goals_doc!r}: a list of [x, y] points or one of {GOAL_KINDS}"
            )
        free = goals_doc == "free"
    elif isinstance(goals_doc, list) and goals_doc:
        if len(goals_doc) > MAX_GOALS:
            raise VariantError(f"{where}: goals: at most {MAX_GOALS} points, got {len(goals_doc)}")
        goals = tuple(_pair(g, f"{where}: goals[{i}]") for i, g in enumerate(goals_doc))
        for i, g in enumerate(goals):
            if g in goals[:i]:
                raise VariantError(f"{where}: goals[{i}] {list(g)} repeats goals[{goals.index(g)}]")
    else:
        raise VariantError(f"{where}: goals: a non-empty list of [x, y] points, or 'corners'")
    v = Variant(size=size, obstacles=obstacles, goals=goals, free_goals=free, name=name)
    check(v, where)
    return v


def check(v: Variant, where: str = "arena") -> None:
    """Refuses a variant that cannot host an episode, naming the field.

    Raises:
        VariantError: An obstacle outside the floor or overlapping another; a goal outside the
            floor or inside an obstacle, with no free start left, with its whole region covered,
            or walled off from some of its starts; free goals with no room to be drawn or
            leaving no start.
    """
    w, h = v.size
    boxes = [shp_box(b.cx - b.hx, b.cy - b.hy, b.cx + b.hx, b.cy + b.hy) for b in v.obstacles]
    for i, (b, s) in enumerate(zip(v.obstacles, boxes, strict=True)):
        if b.cx - b.hx < 0 or b.cy - b.hy < 0 or b.cx + b.hx > w or b.cy + b.hy > h:
            raise VariantError(
                f"{where}: obstacles[{i}] spans x {b.cx - b.hx:g}..{b.cx + b.hx:g}, "
                f"y {b.cy - b.hy:g}..{b.cy + b.hy:g}: outside the {w:g} x {h:g} floor"
            )
        for j in range(i):
            if s.intersection(boxes[j]).area > 1e-12:
                raise VariantError(f"{where}: obstacles[{i}] overlaps obstacles[{j}]")
    layout = v.layout
    need = min_area(layout)
    free = free_space(layout)
    parts = list(getattr(free, "geoms", [free]))
    for i, g in enumerate(v.goal_points):
        if not (0 <= g[0] <= w and 0 <= g[1] <= h):
            raise VariantError(f"{where}: goals[{i}] {list(g)} is outside the {w:g} x {h:g} floor")
        if layout.obstacle_distance(*g) <= 0.0:
            k = min(range(len(v.obstacles)), key=lambda k: v.obstacles[k].distance(*g))
            raise VariantError(f"{where}: goals[{i}] {list(g)} is inside obstacles[{k}]")
        _check_goal_starts(layout, parts, g, f"{where}: goals[{i}] {list(g)}", need)
    if v.free_goals:
        if _free_goal_area(layout) < need:
            raise VariantError(
                f"{where}: goals 'free': too little of the floor keeps {FREE_GOAL_MARGIN} from "
                "every wall and obstacle to draw goals from"
            )
        rng = np.random.default_rng(0)  # goals spread over the free space, the same every time
        for _ in range(16):
            g = sample_free_goal(rng, layout)
            what = f"{where}: goals 'free' (e.g. [{g[0]:.3f}, {g[1]:.3f}])"
            _check_goal_starts(layout, parts, g, what, need)


def min_area(layout: Layout) -> float:
    """The least free area a variant must leave for starts or free goals: rejection sampling
    over the whole floor finds it in about 1,000 draws."""
    return max(1e-4, 1e-3 * (layout.xmax - layout.xmin) * (layout.ymax - layout.ymin))


def _check_goal_starts(
    layout: Layout, parts: list, goal: tuple[float, float], what: str, need: float
) -> None:
    """A goal must leave room for starts, and every start must be able to reach its region
    (``parts``: the connected pieces of the layout's free space)."""
    starts = _start_region(layout, goal)
    if starts.area < need:
        raise VariantError(
            f"{what}: no free start left (every point of the floor is in the goal region, "
            "a wall or within 0.08 of an obstacle)"
        )
    target = shp_box(*goal_box(goal, layout))
    if not any(p.intersects(target) for p in parts):
        raise VariantError(f"{what}: obstacles cover its whole goal region")
    for p in parts:
        cut = p.intersection(starts)
        if cut.area > 1e-9 and not p.intersects(target):
            x, y = cut.representative_point().coords[0]
            raise VariantError(
                f"{what}: obstacles wall it off from the starts around ({x:.3f}, {y:.3f})"
            )


def _pair(value: Any, where: str) -> tuple[float, float]:
    if (
        not isinstance(value, list | tuple)
        or len(value) != 2
        or not all(isinstance(x, int | float) and not isinstance(x, bool) for x in value)
    ):
        raise VariantError(f"{where}: expected two numbers [a, b], got {value!r}")
    try:
        a, b = float(value[0]), float(value[1])
    except OverflowError:
        a = b = math.inf
    if not (math.isfinite(a) and math.isfinite(b)):
        raise VariantError(f"{where}: expected finite numbers, got {value!r}")
    return (a, b)


def _box(doc: Any, where: str) -> Box:
    if not isinstance(doc, dict) or set(doc) != {"center", "size"}:
        raise VariantError(f'{where}: a box is {{"center": [x, y], "size": [w, h]}}, got {doc!r}')
    cx, cy = _pair(doc["center"], f"{where}.center")
    sx, sy = _pair(doc["size"], f"{where}.size")
    if sx <= 0 or sy <= 0:
        raise VariantError(f"{where}.size {[sx, sy]}: both sides must be > 0")
    return Box(cx, cy, sx / 2, sy / 2)


def _plain_layout(v: Variant) -> Layout:
    """The variant's Layout without compiling a model (the base arena's radius and goal size)."""
    base = load_arena().layout
    return Layout(
        xmin=0.0,
        xmax=v.size[0],
        ymin=0.0,
        ymax=v.size[1],
        obstacles=v.obstacles,
        goals=v.goal_points,
        goal_half_size=base.goal_half_size,
        agent_radius=base.agent_radius,
        probe_angles=base.probe_angles,
    )


def _start_region(layout: Layout, goal: tuple[float, float]):
    """Where sample_start may put a start for ``goal`` (shapely geometry)."""
    r, g = layout.agent_radius, layout.goal_half_size
    room = shp_box(layout.xmin + r, layout.ymin + r, layout.xmax - r, layout.ymax - r)
    taken = [
        shp_box(b.cx - b.hx, b.cy - b.hy, b.cx + b.hx, b.cy + b.hy).buffer(MIN_OBSTACLE_CLEARANCE)
        for b in layout.obstacles
    ]
    taken.append(shp_box(goal[0] - g, goal[1] - g, goal[0] + g, goal[1] + g))
    return room.difference(union_all(taken))


def _free_goal_area(layout: Layout) -> float:
    m = FREE_GOAL_MARGIN
    room = shp_box(layout.xmin + m, layout.ymin + m, layout.xmax - m, layout.ymax - m)
    if room.is_empty:
        return 0.0
    grown = [
        shp_box(b.cx - b.hx, b.cy - b.hy, b.cx + b.hx, b.cy + b.hy).buffer(m)
        for b in layout.obstacles
    ]
    return float(room.difference(union_all(grown)).area) if grown else float(room.area)


def free_goal_avoiding(
    rng: np.random.Generator, layout: Layout, start: tuple[float, ...] | None
) -> tuple[float, float]:
    """A free goal whose region does not hold ``start`` (any free goal when it is None).

    Raises:
        ValueError: 1,000 draws all put the start in the goal region (a floor too small).
    """
    for _ in range(1000):
        goal = sample_free_goal(rng, layout)
        if start is None or not layout.in_goal(start[0], start[1], goal):
            return goal
    raise ValueError(f"start {tuple(start)} lies in the goal region of every free goal drawn")


def sample_free_goal(rng: np.random.Generator, layout: Layout) -> tuple[float, float]:
    """A goal point uniform over the free space: at least FREE_GOAL_MARGIN from every wall and
    obstacle surface (rejection sampling from ``rng``)."""
    m = FREE_GOAL_MARGIN
    for _ in range(100_000):
        x = float(rng.uniform(layout.xmin + m, layout.xmax - m))
        y = float(rng.uniform(layout.ymin + m, layout.ymax - m))
        if layout.obstacle_distance(x, y) >= m:
            return (x, y)
    raise RuntimeError("no free goal found in 100000 draws")
