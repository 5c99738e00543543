"""Training sweeps: N models of one shape trained in one compiled program, vmapped over members.

A sweep's members are full `jaxglove.train.TrainConfig`\\ s. Members whose arrays have the same shapes
(same ``[model]`` table, ``batch_size``, ``epochs``, ``eval_batch_size``, input channels and the same
number of training and validation windows) form a *group*; each group is one jitted program in which
every array carries a leading member axis ``M``:

* parameters and Adam state ``[M, ...]``, initialised by ``vmap(model.init)`` over the members'
  ``init_key(seed)``;
* per-member traced scalars: ``seed`` (epoch keys ``epoch_key(seed, epoch)``: the shuffle and the noise
  of `jaxglove.train.loop.make_epoch_fn`), ``learning_rate``, ``weight_decay``, ``noise_std`` and the
  loss weights ``[M, Y]``; the optimiser is `jaxglove.train.optimizer` itself, built inside the traced
  function from the member's traced ``learning_rate`` and ``weight_decay`` (so the chain is the
  training engineer's, to the last operation);
* per-member data: the training windows' last rows ``[M, W]`` and validation batches (each member has
  its own seeded train/validation split) and the normalisation statistics of its training trials
  ``[M, F]``, ``[M, Y]``; windows are gathered from the shared raw ``[N, F]`` arrays and normalised
  inside the step, so the dataset is never copied per member.

One epoch is one call: ``vmap`` of a per-member ``lax.scan`` over its shuffled minibatches (the same
step as `make_epoch_fn`), parameters and optimiser state donated. The member axis is sharded over all
devices (`jaxglove.sweep.sharding`), padded to a multiple of the device count. So member ``i`` of a
sweep computes what ``jaxglove train`` computes for its config alone (tested to 1e-5 relative).

The driver (`run_sweep`) is impure host code: it prepares members, runs the groups, writes each
member's run directory and evaluates it with `jaxglove.train.evaluate`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from tqdm import tqdm

from jaxglove.data import windows
from jaxglove.data.dataset import Dataset
from jaxglove.errors import JaxgloveError
from jaxglove.sweep import report
from jaxglove.sweep import sharding as S
from jaxglove.sweep.vmapped import Hyper, Norm, sweep_fns
from jaxglove.train import Run, evaluate, fit_epochs, train
from jaxglove.train import checkpoint as ckpt
from jaxglove.train.config import TrainConfig, config_from_dict, to_dict, write_config
from jaxglove.train.epoch import pad_batches
from jaxglove.train.setup import init_key, prepare, select_channels

ProgressFn = Callable[[dict], None]


# ----------------------------------------------------------------------------------------------------
# Host preparation: exactly `train`'s


@dataclasses.dataclass
class Member:
    """A member prepared on the host (`train`'s data preparation for its config)."""

    index: int
    overrides: dict
    cfg: TrainConfig  # resolved as `train` writes it (inputs named, targets filled in)
    net: Any
    window: int
    input_names: tuple
    weights: tuple
    normalizer: windows.Normalizer
    train_ids: np.ndarray
    val_ids: np.ndarray
    train_ends: np.ndarray
    val_ends: np.ndarray
    val_weights: tuple

    def group_key(self) -> str:
        c = self.cfg
        return json.dumps(
            [
                c.model,
                c.batch_size,
                c.epochs,
                c.eval_batch_size,
                list(self.input_names),
                len(self.train_ends),
                len(self.val_ends),
                bool(self.net.trainable),
            ],
            sort_keys=True,
        )


def prepare_member(index: int, overrides: dict, cfg: TrainConfig, dataset: Dataset) -> Member:
    """`jaxglove.train.train`'s host steps for one config: channels, split, normalisation, windows.

    Raises:
      JaxgloveError: as `train` (protocol mismatch, missing channels, no training windows).
    """
    p = prepare(cfg, dataset, label=f"member {index}")
    return Member(
        index,
        overrides,
        p.cfg,
        p.net,
        p.window,
        p.input_names,
        p.weights,
        p.normalizer,
        p.train_ids,
        p.val_ids,
        p.train_ends,
        p.val_ends,
        p.val_weights,
    )


def member_configs(spec, overrides: Sequence[str] = ()) -> list[tuple[dict, TrainConfig]]:
    """``(overrides, TrainConfig)`` per member of a `SweepSpec`; config errors name the member."""
    out = []
    for i, (pt, data) in enumerate(spec.member_dicts(overrides)):
        try:
            out.append((pt, config_from_dict(data)))
        except JaxgloveError as err:
            where = ", ".join(f"{k}={v!r}" for k, v in pt.items())
            raise type(err)(f"sweep member {i} ({where or 'base'}): {err}") from None
    return out


# ----------------------------------------------------------------------------------------------------
# One group (impure driver of the compiled program)


@dataclasses.dataclass
class MemberResult:
    """What training did for one member."""

    member: Member
    params: Any  # last epoch (numpy pytree)
    opt_state: Any
    best_params: Any
    best_opt_state: Any
    best_epoch: int
    best_val_loss: float
    history: list
    diverged_epoch: int | None = None


def _take(tree, i):
    return jax.tree.map(lambda a: np.asarray(a[i]), tree)


def _stack(values, dtype):
    return np.asarray(np.stack([np.asarray(v, dtype) for v in values]), dtype)


def default_width(mesh=None) -> int | None:
    """Members vmapped together by default: all (None) on accelerators or with a mesh; on a single
    CPU device `CPU_WIDTH` (batched small matmuls are slower than plain ones on XLA:CPU)."""
    if mesh is None and jax.devices()[0].platform == "cpu":
        return CPU_WIDTH
    return None


CPU_WIDTH = 1


def train_group(
    members: Sequence[Member],
    dataset: Dataset,
    mesh=None,
    progress_fn: ProgressFn | None = None,
    timings: dict | None = None,
    width: int | None | str = None,
) -> list[MemberResult]:
    """Trains the members of one group in one compiled program (vmapped, sharded over ``mesh``).

    Args:
      members: prepared members of one group (same `Member.group_key`).
      dataset: the data.
      mesh: a `jax.sharding.Mesh` over which the member axis is sharded (None: one device).
      progress_fn: called after every epoch with ``{epoch, epochs, train_loss [M], val_loss [M]}``.
      timings: filled with ``first_epoch_s`` (compile + run) and ``train_s``.
      width: members vmapped together (`sweep_fns`); ``"auto"``: `default_width`.

    Returns:
      One `MemberResult` per member, in order.
    """
    m0 = members[0]
    cfg0, net = m0.cfg, m0.net
    n_real = len(members)
    idx = S.pad_index(n_real, mesh)
    mem = [members[i] for i in idx]
    noise = any(m.cfg.noise_std > 0 for m in members)
    if width == "auto":
        width = default_width(mesh)
    if width is not None and (width >= len(mem) or mesh is not None):
        width = None  # a mesh shards the full vmap; chunks would not follow the sharding
    fns = sweep_fns(net.name, net.config, cfg0.batch_size, m0.window, noise, width)

    x_raw, y_raw = select_channels(dataset, m0.input_names, net.targets)
    x, y = S.replicate((jnp.asarray(x_raw), jnp.asarray(y_raw)), mesh)
    hyper = Hyper(
        seed=_stack([m.cfg.seed for m in mem], np.int32),
        learning_rate=_stack([m.cfg.learning_rate for m in mem], np.float32),
        weight_decay=_stack([m.cfg.weight_decay for m in mem], np.float32),
        noise_std=_stack([m.cfg.noise_std for m in mem], np.float32),
        loss_weights=_stack([m.weights for m in mem], np.float32),
    )
    norm = Norm(
        *(
            _stack([np.asarray(getattr(m.normalizer, k)) for m in mem], np.float32)
            for k in ("x_mean", "x_std", "y_mean", "y_std")
        )
    )
    ends = _stack([m.train_ends for m in mem], np.int32)
    vb, vm = zip(*(pad_batches(m.val_ends, cfg0.eval_batch_size) for m in mem))
    vb, vm = _stack(vb, np.int32), _stack(vm, np.float32)
    vw = _stack([m.val_weights for m in mem], np.float32)
    has_val = vb.shape[1] > 0
    hyper, norm, ends, vb, vm, vw = S.shard_leading((hyper, norm, ends, vb, vm, vw), mesh)

    t0 = time.perf_counter()
    params, opt_state = fns.init(hyper.seed)
    m_pad = len(mem)
    best = {"params": jax.tree.map(jnp.copy, params), "opt": jax.tree.map(jnp.copy, opt_state)}
    history: list[list] = [[] for _ in range(m_pad)]
    epochs = cfg0.epochs

    def one_epoch(state, epoch):
        params, opt_state, loss = fns.epoch(*state, hyper, norm, jnp.asarray(epoch, jnp.int32), x, y, ends)
        return (params, opt_state), loss

    def on_epoch(state, st):
        if st.improved.any():
            imp = S.shard_leading(jnp.asarray(st.improved), mesh)
            best["params"] = fns.select(imp, state[0], best["params"])
            best["opt"] = fns.select(imp, state[1], best["opt"])
        for i in range(m_pad):
            history[i].append(st.record(i))
        if timings is not None and st.epoch == 0:
            timings["first_epoch_s"] = time.perf_counter() - t0
        if progress_fn is not None:
            progress_fn(
                {
                    "epoch": st.epoch,
                    "epochs": epochs,
                    "train_loss": st.train_loss[:n_real],
                    "val_loss": st.val_loss[:n_real],
                }
            )

    val_fn = (lambda state: fns.val(state[0], norm, vw, x, y, vb, vm)) if has_val else None
    fitted = fit_epochs(
        one_epoch,
        val_fn,
        (params, opt_state),
        epochs=epochs,
        best_val_loss=np.full(m_pad, np.inf),
        best_epoch=np.full(m_pad, -1),
        on_epoch=on_epoch,
    )
    (params, opt_state), best_val, best_epoch, diverged = fitted
    best_params, best_opt = best["params"], best["opt"]
    jax.block_until_ready(params)
    if timings is not None:
        timings["train_s"] = time.perf_counter() - t0
    p_h, o_h = jax.device_get((params, opt_state))
    bp_h, bo_h = jax.device_get((best_params, best_opt))
    out = []
    for i, m in enumerate(members):
        b = int(best_epoch[i])
        out.append(
            MemberResult(
                m,
                _take(p_h, i),
                _take(o_h, i),
                _take(bp_h if b >= 0 else p_h, i),
                _take(bo_h if b >= 0 else o_h, i),
                b,
                float(best_val[i]),
                history[i],
                None if diverged[i] < 0 else int(diverged[i]),
            )
        )
    return out


def fit_member(m: Member, dataset: Dataset, run_dir: Path | None) -> MemberResult:
    """A non-gradient member (``lr``, ``rf``): fitted alone by `jaxglove.train.train`."""
    opts = {k: v for k, v in to_dict(m.cfg).items() if k not in ("model", "epochs", "protocol")}
    res = train(dataset, model=m.cfg.model, epochs=m.cfg.epochs, protocol=m.cfg.protocol, run_dir=run_dir, **opts)
    return MemberResult(
        m, res.params, None, res.best_params, None, res.best_epoch, float(res.best_val_loss), res.history, None
    )


# ----------------------------------------------------------------------------------------------------
# Writing and evaluating members


def write_member_run(r: MemberResult, dataset: Dataset, run_dir: Path) -> None:
    """Writes a member as a ``jaxglove train`` run directory (config, run.json, metrics, checkpoints)."""
    m = r.member
    run = ckpt.RunWriter(
        run_dir,
        m.cfg,
        m.normalizer,
        input_names=m.input_names,
        target_names=m.net.targets,
        units={n: dataset.units.get(n, "") for n in (*m.input_names, *m.net.targets)},
        dataset_info={
            "protocol": dataset.protocol,
            "rate_hz": dataset.rate_hz,
            "train_ids": m.train_ids.tolist(),
            "val_ids": m.val_ids.tolist(),
        },
    )
    try:
        last = len(r.history) - 1 if r.diverged_epoch is None else r.diverged_epoch - 1
        for rec in r.history[: last + 1]:
            run.log(rec)
        key = init_key(m.cfg.seed)
        if 0 <= r.best_epoch < last:
            run.save(r.best_epoch, r.best_params, r.best_opt_state, key, r.history[r.best_epoch])
        if last >= 0 and r.diverged_epoch is None:
            run.save(last, r.params, r.opt_state, key, r.history[last])
        elif r.best_epoch >= 0 and r.best_epoch == last:
            run.save(r.best_epoch, r.best_params, r.best_opt_state, key, r.history[r.best_epoch])
    finally:
        run.close()


def evaluate_member(r: MemberResult, dataset: Dataset, split: str = "test") -> dict:
    """Test-split metrics of a member's best parameters via `jaxglove.train.evaluate`.

    Returns:
      ``{rmse, mae, mape, unit, per_object: {object: rmse}}`` (None values when not evaluable).
    """
    if r.diverged_epoch is not None and r.best_epoch < 0:
        return {"rmse": None, "mae": None, "mape": None}
    m = r.member
    params = jax.tree.map(jnp.asarray, r.best_params) if m.net.trainable else r.best_params
    rep = evaluate(Run(m.net, params, m.normalizer, m.cfg), dataset, split)
    per_obj = {o: v.get("rmse") for o, v in rep.get("per_object", {}).items()}
    return {"rmse": rep["rmse"], "mae": rep["mae"], "mape": rep["mape"], "unit": rep.get("unit"), "per_object": per_obj}


def run_sweep(
    spec,
    dataset: Dataset,
    out: str | Path | None = None,
    *,
    overrides: Sequence[str] = (),
    mesh: Any = "auto",
    split: str = "test",
    write_runs: bool = True,
    progress: bool = False,
) -> dict:
    """Runs a training sweep: groups of same-shape members, one compiled program each. Impure driver.

    Args:
      spec: a `jaxglove.sweep.spec.SweepSpec` (``[sweep]`` lists over a base training config).
      dataset: the data (its ``train`` split trains, ``split`` evaluates).
      out: output directory (new or empty): ``results.json``, ``table.md``, ``sweep.png`` and
        ``members/<index>/`` (a run directory when ``write_runs``, else just ``config.toml``).
        None: write nothing.
      overrides: ``--set key=value`` applied to the base before the sweep.
      mesh: a `jax.sharding.Mesh` for the member axis; ``"auto"``: all devices when there are several.
      split: the evaluated split.
      write_runs: write each member as a full run directory (orbax checkpoints).
      progress: tqdm bar over the epochs of all groups.

    Returns:
      The ``results.json`` dict.
    """
    t_start = time.perf_counter()
    if mesh == "auto":
        mesh = S.default_mesh()
    out = None if out is None else Path(out)
    if out is not None and out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise JaxgloveError(f"{out}: output directory exists and is not empty")
    members = [prepare_member(i, pt, cfg, dataset) for i, (pt, cfg) in enumerate(member_configs(spec, overrides))]
    groups: dict[str, list[Member]] = {}
    for m in members:
        groups.setdefault(m.group_key(), []).append(m)
    if out is not None:
        (out / "members").mkdir(parents=True, exist_ok=True)

    total = sum(g[0].cfg.epochs if g[0].net.trainable else 1 for g in groups.values())
    bar = None
    if progress:
        bar = tqdm(total=total, desc="sweep", unit="epoch", file=sys.stderr, dynamic_ncols=True)
    results: dict[int, MemberResult] = {}
    group_info = []
    try:
        for gi, g in enumerate(groups.values()):
            info = {
                "index": gi,
                "members": [m.index for m in g],
                "model": g[0].cfg.model_name,
                "static": {
                    "model": g[0].cfg.model,
                    "batch_size": g[0].cfg.batch_size,
                    "epochs": g[0].cfg.epochs,
                    "train_windows": len(g[0].train_ends),
                    "val_windows": len(g[0].val_ends),
                },
                "devices": 1 if mesh is None else int(mesh.devices.size),
                "vmap_width": spec.vmap_width if spec.vmap_width is not None else default_width(mesh),
            }
            if bar is not None:
                bar.set_description(f"sweep group {gi + 1}/{len(groups)} ({len(g)} x {g[0].cfg.model_name})")
            if g[0].net.trainable:
                timings: dict = {}

                def prog(rec, _bar=bar):
                    if _bar is not None:
                        _bar.update(1)
                        _bar.set_postfix({"loss": f"{np.nanmean(rec['train_loss']):.4g}"}, refresh=False)

                w = spec.vmap_width if spec.vmap_width is not None else "auto"
                for r in train_group(g, dataset, mesh, prog, timings, w):
                    results[r.member.index] = r
                info.update({k: round(v, 3) for k, v in timings.items()})
            else:
                t0 = time.perf_counter()
                for m in g:
                    run_dir = None if (out is None or not write_runs) else out / "members" / str(m.index)
                    results[m.index] = fit_member(m, dataset, run_dir)
                info["train_s"] = round(time.perf_counter() - t0, 3)
                if bar is not None:
                    bar.update(1)
            group_info.append(info)
    finally:
        if bar is not None:
            bar.close()

    rows = []
    for i in range(len(members)):
        r = results[i]
        m = r.member
        if out is not None:
            mdir = out / "members" / str(i)
            if m.net.trainable and write_runs:
                write_member_run(r, dataset, mdir)
            elif not write_runs:
                mdir.mkdir(parents=True, exist_ok=True)
                write_config(m.cfg, mdir)
        try:
            metrics = evaluate_member(r, dataset, split)
        except JaxgloveError as err:
            metrics = {"rmse": None, "mae": None, "mape": None, "error": str(err)}
        last = r.history[-1] if r.history else {}
        rows.append(
            {
                "index": i,
                "group": next(gi for gi, g in enumerate(group_info) if i in g["members"]),
                "overrides": m.overrides,
                "config": m.cfg.to_dict(),
                "metrics": metrics,
                "best_epoch": r.best_epoch,
                "best_val_loss": r.best_val_loss if math.isfinite(r.best_val_loss) else None,
                "final_train_loss": last.get("train_loss")
                if last and math.isfinite(last.get("train_loss", math.nan))
                else None,
                "diverged_epoch": r.diverged_epoch,
            }
        )
    res = {
        "format": "jaxglove-sweep",
        "kind": "train",
        "config": None if spec.path is None else str(spec.path),
        "mode": spec.mode,
        "axes": spec.axes,
        "overrides": list(overrides),
        "split": split,
        "devices": 1 if mesh is None else int(mesh.devices.size),
        "groups": group_info,
        "members": rows,
        "wall_s": round(time.perf_counter() - t_start, 3),
    }
    if out is not None:
        report.write_train_outputs(res, dataset, out)
    return res
