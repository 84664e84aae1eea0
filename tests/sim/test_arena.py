"""The arena model: names, geometry read from the XML, load errors, variants, free_run."""

from __future__ import annotations

import math

import mujoco
import pytest

from leaps_mj.sim.arena import ArenaFileError, asset_path, load_arena
from leaps_mj.sim.geometry import Box, facing_error
from leaps_mj.sim.variants import build_arena


def test_asset_is_found_through_the_package():
    path = asset_path()
    assert path.is_file()
    assert path.parts[-3:] == ("leaps_mj", "assets", "arena.xml")


def test_components_have_names():
    m = load_arena().model
    for objtype, count in [
        (mujoco.mjtObj.mjOBJ_BODY, m.nbody),
        (mujoco.mjtObj.mjOBJ_GEOM, m.ngeom),
        (mujoco.mjtObj.mjOBJ_SITE, m.nsite),
        (mujoco.mjtObj.mjOBJ_JOINT, m.njnt),
        (mujoco.mjtObj.mjOBJ_SENSOR, m.nsensor),
        (mujoco.mjtObj.mjOBJ_CAMERA, m.ncam),
        (mujoco.mjtObj.mjOBJ_LIGHT, m.nlight),
    ]:
        start = 1 if objtype == mujoco.mjtObj.mjOBJ_BODY else 0  # body 0 is the world
        for i in range(start, count):
            assert mujoco.mj_id2name(m, objtype, i), f"unnamed {objtype.name} {i}"


def test_layout_matches_spec():
    lay = load_arena().layout
    assert (lay.xmin, lay.xmax, lay.ymin, lay.ymax) == (0.0, 1.0, 0.0, 1.0)
    assert lay.obstacles == (Box(0.5, 0.5, 0.1, 0.1),)
    assert sorted(lay.goals) == [(0.0, 0.0), (0.0, 1.0), (1.0, 0.0), (1.0, 1.0)]
    assert lay.goal_half_size == 0.1
    assert lay.agent_radius == 0.02


def test_model_settings_for_speed_and_physics():
    arena = load_arena()
    m = arena.model
    assert m.opt.timestep == 0.01
    assert m.vis.quality.shadowsize == 0 and m.vis.quality.offsamples == 0
    assert m.cam_projection[arena.camera] == mujoco.mjtProjection.mjPROJ_ORTHOGRAPHIC
    assert (m.geom_condim[m.geom_contype > 0] == 1).all()  # frictionless contacts
    floor = m.geom("floor")
    assert floor.contype[0] == 0 and floor.conaffinity[0] == 0
    assert m.sensor_needstage[0] == mujoco.mjtStage.mjSTAGE_POS  # read after every mj_step


def test_measures():
    lay = load_arena().layout
    assert lay.obstacle_distance(0.5, 0.5) == 0.0
    assert lay.obstacle_distance(0.3, 0.5) == pytest.approx(0.1)
    assert lay.obstacle_distance(0.3, 0.3) == pytest.approx(math.hypot(0.1, 0.1))
    assert lay.border_distance(0.1, 0.7) == pytest.approx(0.1)
    assert lay.border_distance(0.5, 0.95) == pytest.approx(0.05)
    assert facing_error(0.0, 0.0, 0.0, (1.0, 1.0)) == pytest.approx(math.pi / 4)
    assert facing_error(0.0, 0.0, math.pi, (1.0, 0.0)) == pytest.approx(math.pi)
    assert facing_error(0.5, 0.5, -3.0, (0.0, 0.5)) == pytest.approx(math.pi - 3.0)


def test_missing_file_names_the_path(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.xml"):
        load_arena(tmp_path / "nope.xml")


def test_invalid_file_names_the_path_and_mujoco_message(tmp_path):
    bad = tmp_path / "bad.xml"
    bad.write_text("<mujoco><worldbody><geom type='box'/></worldbody></mujoco")
    with pytest.raises(ArenaFileError, match="bad.xml") as err:
        load_arena(bad)
    assert "XML" in str(err.value)  # MuJoCo's own message is kept


def test_file_without_the_agent_is_rejected(tmp_path):
    bare = tmp_path / "bare.xml"
    bare.write_text(
        "<mujoco><worldbody><geom name='floor' type='plane' size='1 1 1'/></worldbody></mujoco>"
    )
    with pytest.raises(ArenaFileError, match="bare.xml"):
        load_arena(bare)


def test_variants_are_built_in_code():
    arena = build_arena(
        extra_obstacles=[Box(0.2, 0.8, 0.05, 0.05)],
        goals=[(0.5, 0.9), (0.1, 0.5)],
        obstacle=Box(0.5, 0.4, 0.15, 0.05),
    )
    lay = arena.layout
    assert lay.obstacles == (Box(0.5, 0.4, 0.15, 0.05), Box(0.2, 0.8, 0.05, 0.05))
    assert lay.goals == ((0.5, 0.9), (0.1, 0.5))
    extra = arena.model.geom("obstacle_1")  # named, as every element is
    assert extra.pos[:2] == pytest.approx([0.2, 0.8])
    assert extra.size[:2] == pytest.approx([0.05, 0.05])
    assert load_arena().layout.obstacles == (Box(0.5, 0.5, 0.1, 0.1),)  # base untouched
