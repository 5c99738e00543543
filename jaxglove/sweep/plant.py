"""Plant sweeps: one vmapped (and sharded) rollout over a grid of plant parameters, and a trained
estimator's error on every grid point.

A ``[plant]`` table of a sweep config::

    [plant]
    seed = 0             # sensor-noise keys: fold_in(key(seed), point index)
    quick = true         # the quick SATA trial timing (4.3 s) instead of the full one (5.2 s)
    [plant.grid]         # grid (product) of GloveParams fields, plus "theta"
    object_stiffness = [200.0, 500.0, 1000.0, 2000.0, 5000.0]
    mu = [0.08, 0.12, 0.2]
    theta = [0.0, 1.0]   # sheath bending input (rad, both sheaths; theta_offset is added by the plant)

Optional ``start_s``, ``grasp_s``, ``hold_s``, ``release_s``, ``rest_s`` override the trial phases.
Every grid point is one SATA grasp-and-release trial (`jaxglove.plant.drives.sata_grasp_command`) on
``default_params("sata")`` with the point's values; all points run in one
``jax.jit(jax.vmap(glove.simulate))`` call whose batch axis is sharded over the devices. The
estimator's inputs are the glove's channels (`jaxglove.gloves.Glove.channels`, as the ``sata``
protocol builds them), normalised with the run's statistics, and compared with the plant's ``force``
(the FSR reading, the dataset's target) and ``force_true`` (the contact force).
"""

from __future__ import annotations

import functools
import itertools
import math
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from jaxglove import gloves
from jaxglove._plot import pyplot, save_png
from jaxglove.data.dataset import Trial
from jaxglove.data.protocols import assemble, sata
from jaxglove.errors import JaxgloveError
from jaxglove.plant import drives, glove
from jaxglove.sweep import report
from jaxglove.sweep import sharding as S
from jaxglove.train import load_run, predict
from jaxglove.train import metrics as M

THETA = "theta"
PHASES = ("start_s", "grasp_s", "hold_s", "release_s", "rest_s")
_KNOWN = {"seed", "quick", "grid", *PHASES}


def grid_points(grid: Mapping[str, list]) -> list[dict]:
    """The grid's points (product, last key fastest), name -> float.

    Raises:
      JaxgloveError: an unknown parameter name, an empty or non-numeric list, a value outside the
        parameter's documented bounds.
    """
    if not grid:
        raise JaxgloveError("plant.grid: expected a table of lists (object_stiffness = [200.0, 5000.0])")
    for name, values in grid.items():
        if name != THETA and name not in glove.PARAMS:
            raise JaxgloveError(
                f"plant.grid.{name}: unknown plant parameter (known: theta, {', '.join(sorted(glove.PARAMS))})"
            )
        if (
            not isinstance(values, list)
            or not values
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)
        ):
            raise JaxgloveError(f"plant.grid.{name}: expected a non-empty list of numbers, got {values!r}")
        if name != THETA:
            unit, (lo, hi), _ = glove.PARAMS[name]
            for v in values:
                if not lo <= v <= hi:
                    raise JaxgloveError(f"plant.grid.{name}: {v:g} is outside the bounds [{lo:g}, {hi:g}] {unit}")
    keys = list(grid)
    return [dict(zip(keys, map(float, vals))) for vals in itertools.product(*(grid[k] for k in keys))]


def trial_command(plant: Mapping[str, Any]) -> np.ndarray:
    """``[S, 2]`` SATA grasp command of the ``[plant]`` table's timing."""
    timing = dict(sata.TIMING[bool(plant.get("quick", True))])
    timing.update({k: float(plant[k]) for k in PHASES if k in plant})
    build = jax.jit(drives.sata_grasp_command, static_argnames=("rate_hz", *timing))
    return np.asarray(build(rate_hz=sata.RATE_HZ, pull=sata.PULL, ext_release=sata.EXT_RELEASE, **timing))


@functools.lru_cache(maxsize=4)
def batched_rollout(variant: str = "sata"):
    """``jax.jit(jax.vmap(one))`` with ``one(params, theta, key_data, command) -> channel -> [S]``."""

    def one(params, theta, key_data, command):
        th = jnp.broadcast_to(theta, command.shape).astype(jnp.float32)
        return glove.simulate(variant, params, command, th, jax.random.wrap_key_data(key_data))

    return jax.jit(jax.vmap(one, in_axes=(0, 0, 0, None)))


def simulate_points(
    points: list[dict],
    command: np.ndarray,
    seed: int = 0,
    mesh: Any = "auto",
    variant: str = "sata",
    channels: tuple[str, ...] | None = None,
    on_device: bool = False,
) -> dict[str, Any]:
    """Simulates one trial per grid point in one vmapped call, the point axis sharded over ``mesh``.

    Returns:
      channel -> ``[P, S]`` numpy arrays (all of the plant's channels, or ``channels``); with
      ``on_device`` the (sharded) jax arrays, the point axis still padded to a multiple of the devices.
    """
    if mesh == "auto":
        mesh = S.default_mesh()
    n = len(points)
    idx = S.pad_index(n, mesh)
    base = glove.default_params(variant)
    fields = {}
    for name in glove.PARAMS:
        v = np.full(n, float(np.asarray(getattr(base, name))), np.float32)
        if points and name in points[0]:
            v = np.asarray([p[name] for p in points], np.float32)
        fields[name] = v[idx]
    params = base.replace(**fields)
    theta = np.asarray([p.get(THETA, 0.0) for p in points], np.float32)[idx]
    root = jax.random.key(seed)
    keys = np.asarray(
        jax.random.key_data(jax.vmap(lambda i: jax.random.fold_in(root, i))(jnp.arange(n, dtype=jnp.uint32)))
    )[idx]
    params, theta, keys = S.shard_leading((params, theta, keys), mesh)
    cmd = S.replicate(jnp.asarray(command, jnp.float32), mesh)
    out = batched_rollout(variant)(params, theta, keys, cmd)
    keep = channels if channels is not None else tuple(out)
    if on_device:
        return {c: out[c] for c in keep}
    return {c: np.asarray(out[c])[:n] for c in keep}


def run_plant_sweep(
    plant: Mapping[str, Any],
    run_dir: str | Path,
    out: str | Path | None = None,
    *,
    mesh: Any = "auto",
    progress: bool = False,
) -> dict:
    """Simulates the ``[plant]`` grid and evaluates the run's estimator on every point. Impure driver.

    Args:
      plant: the ``[plant]`` table (see the module docstring).
      run_dir: a ``jaxglove train`` run directory (or a sweep member) of a ``sata`` estimator.
      out: output directory (new or empty): ``results.json``, ``table.md``, ``heatmap.png``.
      mesh: mesh for the point axis; ``"auto"``: all devices when there are several.
      progress: print the stages.

    Returns:
      The ``results.json`` dict: ``points`` (one per grid point: its values, ``rmse``, ``mae``,
      ``mape`` against the FSR ``force``, ``rmse_true`` against ``force_true``, ``peak_force``, and
      ``stiffness_rmse`` for models with a stiffness target).
    """
    t0 = time.perf_counter()
    unknown = [k for k in plant if k not in _KNOWN]
    if unknown:
        raise JaxgloveError(f"plant: unknown key(s) {', '.join(unknown)} (known: {', '.join(sorted(_KNOWN))})")
    out = None if out is None else Path(out)
    if out is not None and out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise JaxgloveError(f"{out}: output directory exists and is not empty")
    run = load_run(run_dir)
    if run.config.protocol != gloves.SATA.name:
        raise JaxgloveError(f"{run_dir}: plant sweeps support sata estimators (this run is '{run.config.protocol}')")
    grid = dict(plant.get("grid", {}))
    points = grid_points(grid)
    command = trial_command(plant)
    if progress:
        print(f"plant sweep: {len(points)} grid points x {command.shape[0]} samples, one vmapped rollout", flush=True)
    ts = time.perf_counter()
    channels = (*gloves.SATA.sensor_channels, "force_true")
    r = simulate_points(points, command, int(plant.get("seed", 0)), mesh, channels=channels)
    sim_s = time.perf_counter() - ts
    pieces = []
    for j, p in enumerate(points):
        k = float(p.get("object_stiffness", float(np.asarray(_default("object_stiffness")))))
        y = np.stack([r["force"][j], np.full(command.shape[0], k, np.float32)], axis=1)
        x = gloves.SATA.trial_channels({c: r[c][j] for c in channels})
        pieces.append((Trial(f"p{j}", "test", dict(p)), x, y))
    g = gloves.SATA
    ds = assemble(g.name, g.rate_hz, g.inputs, g.targets, g.units, pieces, {"source": "plant sweep"})
    pred = predict(run, ds, np.arange(len(points)))
    true_force = np.concatenate([r["force_true"][j] for j in range(len(points))])[pred.ends]
    rows = []
    for j, p in enumerate(points):
        sel = pred.trial == j
        yt, yp = pred.y_true[sel], pred.y_pred[sel]
        m = M.regression_metrics(yt[:, 0], yp[:, 0])
        row = {
            "index": j,
            "values": p,
            "rmse": m["rmse"],
            "mae": m["mae"],
            "mape": m["mape"],
            "rmse_true": M.rmse(yp[:, 0] - true_force[sel]),
            "peak_force": _finite(np.max(r["force_true"][j])),
        }
        if "stiffness" in pred.target_names:
            s = pred.target_names.index("stiffness")
            row["stiffness_rmse"] = M.rmse(yp[:, s] - yt[:, s])
        rows.append(row)
    rm = [x["rmse"] for x in rows if x["rmse"] is not None]
    res = {
        "format": "jaxglove-sweep",
        "kind": "plant",
        "run": str(run_dir),
        "model": run.model.name,
        "unit": "N",
        "grid": grid,
        "plant": {k: v for k, v in plant.items() if k != "grid"},
        "samples_per_trial": int(command.shape[0]),
        "devices": len(jax.devices())
        if mesh == "auto" and len(jax.devices()) > 1
        else (1 if mesh in (None, "auto") else int(mesh.devices.size)),
        "points": rows,
        "summary": {
            "rmse_min": min(rm) if rm else math.nan,
            "rmse_max": max(rm) if rm else math.nan,
            "rmse_mean": float(np.mean(rm)) if rm else None,
        },
        "simulate_s": round(sim_s, 3),
        "wall_s": round(time.perf_counter() - t0, 3),
    }
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        report.write_json(res, out / "results.json")
        keys = list(grid)
        table = report.markdown_table(
            [*keys, "RMSE (N)", "MAE (N)", "MAPE (%)", "RMSE vs true (N)", "peak force (N)"],
            [
                [*(x["values"][k] for k in keys), x["rmse"], x["mae"], x["mape"], x["rmse_true"], x["peak_force"]]
                for x in rows
            ],
        )
        (out / "table.md").write_text(f"# Plant sweep of {run_dir} ({run.model.name})\n\n" + table)
        plot_heatmap(res, out / "heatmap.png")
    return res


def _default(name: str):
    return getattr(glove.default_params("sata"), name)


def _finite(v) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None


def plot_heatmap(res: dict, path: Path) -> None:
    """RMSE over the first two grid axes (mean over the others); a line for a one-axis grid."""
    plt = pyplot()

    keys = list(res["grid"])
    a = keys[0]
    va = res["grid"][a]
    fig, ax = plt.subplots(figsize=(7, 4.2))
    if len(keys) == 1:
        ax.plot(va, [p["rmse"] for p in res["points"]], "o-", label="vs FSR force")
        ax.plot(va, [p["rmse_true"] for p in res["points"]], "s--", label="vs true force")
        ax.set_xlabel(a)
        ax.set_ylabel("RMSE (N)")
        ax.legend()
    else:
        b = keys[1]
        vb = res["grid"][b]
        grid = np.full((len(vb), len(va)), np.nan)
        for i, y in enumerate(vb):
            for j, x in enumerate(va):
                v = [
                    p["rmse"]
                    for p in res["points"]
                    if p["values"][a] == x and p["values"][b] == y and p["rmse"] is not None
                ]
                if v:
                    grid[i, j] = np.mean(v)
        im = ax.imshow(grid, aspect="auto", origin="lower", cmap="magma")
        fig.colorbar(im, ax=ax, label="RMSE (N)" + (f", mean over {', '.join(keys[2:])}" if len(keys) > 2 else ""))
        ax.set_xticks(range(len(va)), [f"{v:g}" for v in va], rotation=45 if len(va) > 6 else 0)
        ax.set_yticks(range(len(vb)), [f"{v:g}" for v in vb])
        ax.set_xlabel(a)
        ax.set_ylabel(b)
        for i in range(len(vb)):
            for j in range(len(va)):
                if np.isfinite(grid[i, j]):
                    bright = grid[i, j] > np.nanmean(grid)
                    ax.text(
                        j, i, f"{grid[i, j]:.2f}", ha="center", va="center", fontsize=7, color="k" if bright else "w"
                    )
    if a == "object_stiffness":
        soft = [o["stiffness_mean"] for n, o in sata.OBJECTS.items() if n in sata.MAIN_OBJECTS and not o["rigid"]]
        ax.set_title(
            f"{res['model']}: force RMSE over the plant grid\n(training objects {min(soft):g}-{max(soft):g} N/m + rigid)",
            fontsize=9,
        )
    else:
        ax.set_title(f"{res['model']}: force RMSE across the plant grid")
    save_png(fig, path, dpi=120)
