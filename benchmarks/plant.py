"""Benchmark: glove-plant physics steps per second vs bare MJX and MuJoCo C on the same MJCF.

``run(quick) -> list[dict]`` rows ``{name, device, jaxglove_s, peer, peer_s, ratio}``: seconds per
physics step (per environment, i.e. wall time / (batch * steps)), median over repeats after a warm-up;
``ratio = peer_s / jaxglove_s`` (> 1: jaxglove faster). Peers on the same MJCF
(jaxglove/plant/assets/tendon_glove.xml): bare ``mjx.step`` with constant ctrl at the same batch,
MuJoCo C ``mj_step`` on one core (batch 1 rows only), and ``mujoco.rollout`` (all cores it takes).

    python -m benchmarks.plant [--quick]   # prints the rows as JSON
"""

from __future__ import annotations

import json
import os
import sys

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from benchmarks.common import device_name, median_time
from jaxglove.plant import drives, glove
from jaxglove.plant._mjx import mjx


def _median_time(fn, repeats):
    """Median seconds of ``fn()``, which blocks until its work is done, after one warm-up (compile)."""
    return median_time(fn, lambda _: None, repeats=repeats, warmup=1)


def _glove_fn(batch, samples):
    model = glove.make_model("sata")
    params = glove.default_params("sata")
    cmd = drives.sata_grasp_command(100.0)[:samples]
    theta = jnp.zeros_like(cmd)

    def one(p, key):
        _, traj = glove.rollout(model, p, cmd, theta, key)
        return traj["force_true"][-1]

    pb = jax.tree.map(lambda x: jnp.broadcast_to(x, (batch,)), params)
    keys = jax.random.split(jax.random.key(0), batch)
    f = jax.jit(jax.vmap(one))
    return (lambda: jax.block_until_ready(f(pb, keys))), samples * model.n_substeps


def _bare_fn(batch, steps):
    mj = glove.load_mj_model(glove.make_model("sata").dt)
    mx = mjx.put_model(mj)
    d0 = mjx.make_data(mx).replace(
        qpos=jnp.asarray(glove.Q_REST, jnp.float32), ctrl=jnp.array([-5.0, -5.0, -1.0, -1.0], jnp.float32)
    )
    db = jax.tree.map(lambda x: jnp.broadcast_to(x, (batch,) + x.shape), d0)

    def roll(d):
        d, _ = jax.lax.scan(lambda dd, _: (mjx.step(mx, dd), None), d, None, length=steps)
        return d.qpos[..., 0]

    f = jax.jit(jax.vmap(roll))
    return lambda: jax.block_until_ready(f(db))


def _c_step_time(steps):
    m = glove.load_mj_model(glove.make_model("sata").dt)
    d = mujoco.MjData(m)
    d.qpos[:] = glove.Q_REST
    d.ctrl[:] = [-5.0, -5.0, -1.0, -1.0]

    def f():
        for _ in range(steps):
            mujoco.mj_step(m, d)

    return f


def _c_rollout_fn(batch, steps):
    try:
        from mujoco import rollout  # pylint: disable=g-import-not-at-top
    except ImportError:
        return None
    m = glove.load_mj_model(glove.make_model("sata").dt)
    d = mujoco.MjData(m)
    d.qpos[:] = glove.Q_REST
    state = np.zeros(mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_FULLPHYSICS))
    mujoco.mj_getState(m, d, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    init = np.tile(state, (batch, 1))
    ctrl = np.tile(np.array([-5.0, -5.0, -1.0, -1.0]), (batch, steps, 1))
    nthread = os.cpu_count() or 1
    datas = [mujoco.MjData(m) for _ in range(nthread)]
    return lambda: rollout.rollout(m, datas, init, ctrl)


def run(quick: bool = False) -> list[dict]:
    """Time glove-plant steps against bare MJX and MuJoCo C. Returns the benchmark rows."""
    batches = (1, 64) if quick else (1, 1024, 8192)
    samples = 10 if quick else 50  # sensor samples per timed rollout (x10 substeps at 100 Hz)
    repeats = 3 if quick else 5
    device = device_name()
    rows = []
    for b in batches:
        fn, steps = _glove_fn(b, samples)
        t_glove = _median_time(fn, repeats) / (b * steps)
        t_bare = _median_time(_bare_fn(b, steps), repeats) / (b * steps)
        rows.append(
            dict(
                name=f"glove_plant_step_batch{b}",
                device=device,
                jaxglove_s=t_glove,
                peer="mjx.step (bare MJCF, same batch)",
                peer_s=t_bare,
                ratio=t_bare / t_glove,
            )
        )
        c_steps = 2000 if quick else 20000
        if b == 1:
            t_c = _median_time(_c_step_time(c_steps), repeats) / c_steps
            rows.append(
                dict(
                    name=f"glove_plant_step_batch{b}",
                    device=device,
                    jaxglove_s=t_glove,
                    peer="mujoco.mj_step (C, 1 core)",
                    peer_s=t_c,
                    ratio=t_c / t_glove,
                )
            )
        rf = _c_rollout_fn(b, steps if b > 1 else c_steps)
        if rf is not None:
            n = b * (steps if b > 1 else c_steps)
            t_r = _median_time(rf, repeats) / n
            rows.append(
                dict(
                    name=f"glove_plant_step_batch{b}",
                    device=device,
                    jaxglove_s=t_glove,
                    peer=f"mujoco.rollout (C, {os.cpu_count()} threads)",
                    peer_s=t_r,
                    ratio=t_r / t_glove,
                )
            )
    return rows


if __name__ == "__main__":
    print(json.dumps(run(quick="--quick" in sys.argv), indent=1))
