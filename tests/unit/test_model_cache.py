"""The compiled-model cache (pickbus.world.model_cache): a model read back is the compiled one, its
key moves with every input, and a broken or crowded cache is handled."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import mujoco
import numpy as np
import pytest

from pickbus.world import load_world
from pickbus.world.layout import sample_layout
from pickbus.world.mjcf import build_spec
from pickbus.world.model_cache import cached_model, model_key

WORLD = load_world()


def _compile(seed: int = 3) -> mujoco.MjModel:
    return build_spec(WORLD, sample_layout(WORLD, seed), ("blue",), True).compile()


def test_a_model_read_back_is_the_compiled_one(tmp_path: Path) -> None:
    built: list[int] = []

    def build() -> mujoco.MjModel:
        built.append(1)
        return _compile()

    fresh = cached_model("k", build, folder=tmp_path)
    again = cached_model("k", build, folder=tmp_path)
    assert len(built) == 1 and (tmp_path / "k.mjb").is_file()
    for name in ("body_pos", "geom_size", "mesh_vert", "bvh_aabb", "tex_data", "qpos0", "actuator_gainprm"):
        assert np.array_equal(getattr(fresh, name), getattr(again, name)), name
    assert fresh.opt.timestep == again.opt.timestep and fresh.stat.meaninertia == again.stat.meaninertia
    d1, d2 = mujoco.MjData(fresh), mujoco.MjData(again)
    d1.ctrl[:] = d2.ctrl[:] = 0.3
    for _ in range(500):
        mujoco.mj_step(fresh, d1)
        mujoco.mj_step(again, d2)
    assert np.array_equal(d1.qpos, d2.qpos) and np.array_equal(d1.qvel, d2.qvel)


def test_the_key_moves_with_every_input(tmp_path: Path) -> None:
    f = tmp_path / "mesh.obj"
    f.write_text("v 0 0 0\n")
    src = tmp_path / "mjcf.py"
    src.write_text("# builder\n")
    layout = sample_layout(WORLD, 3)
    args = (WORLD, layout, ("blue",), True, None)
    base = model_key(args, [f], [src])
    assert model_key(args, [f], [src]) == base   # stable
    assert model_key((WORLD, sample_layout(WORLD, 4), ("blue",), True, None), [f], [src]) != base
    assert model_key((WORLD, layout, ("blue", "red"), True, None), [f], [src]) != base
    assert model_key((WORLD, layout, ("blue",), False, None), [f], [src]) != base
    assert model_key((WORLD, layout, ("blue",), True, 0.001), [f], [src]) != base
    nudged = dataclasses.replace(WORLD.sim, impratio=np.nextafter(WORLD.sim.impratio, 2.0 * WORLD.sim.impratio))
    assert model_key((dataclasses.replace(WORLD, sim=nudged), layout, ("blue",), True, None), [f], [src]) != base
    os.utime(f, ns=(1, 1))
    assert model_key(args, [f], [src]) != base   # a file the compile reads changed
    touched = model_key(args, [f], [src])
    src.write_text("# builder, changed\n")
    assert model_key(args, [f], [src]) != touched   # the code that builds the spec changed
    with pytest.raises(TypeError, match="no exact form"):
        model_key((object(),), [], [])


def test_an_unreadable_file_is_compiled_again_and_the_oldest_go(tmp_path: Path) -> None:
    (tmp_path / "bad.mjb").write_bytes(b"not a model")
    model = cached_model("bad", _compile, folder=tmp_path)
    assert model.nbody > 0
    assert mujoco.MjModel.from_binary_path(str(tmp_path / "bad.mjb")).nbody == model.nbody   # rewritten
    for i in range(3):
        p = tmp_path / f"old{i}.mjb"
        p.write_bytes(b"x")
        os.utime(p, ns=(i + 1, i + 1))
    cached_model("new", _compile, folder=tmp_path, keep=2)
    assert sorted(p.name for p in tmp_path.glob("*.mjb")) == ["bad.mjb", "new.mjb"]
    assert not list(tmp_path.glob(".*"))   # no temporary file left behind
