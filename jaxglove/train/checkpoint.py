"""Run directories and their orbax checkpoints.

A run directory alone rebuilds the trained model::

    RUN/
      run.json          format tag, jaxglove version, model name, input/target channels and units,
                        window, normalisation statistics, dataset facts (protocol, rate, trial split)
      config.toml       the resolved `TrainConfig` (every default filled in), also as config.json
      config.json
      metrics.jsonl     one JSON object per epoch: epoch, train_loss, val_loss, best_val_loss, ...
      checkpoints/      an orbax `CheckpointManager` directory, one sub-directory per saved epoch:
        <epoch>/state   params, opt_state, rng key data, epoch (orbax StandardSave)
        <epoch>/meta    JSON: epoch, losses, best epoch, normalisation, resolved config, model name
      fitted.pkl        only for fitted models whose parameters are not arrays (``rf``)

Two checkpoints are kept: the latest (for ``--resume``) and the one with the lowest validation loss
(for evaluation); they coincide while the validation loss keeps improving. Saving is synchronous and
orbax writes each step to a temporary directory that it renames when complete, so a run killed at any
moment leaves its previous checkpoints intact.

Everything here is impure host code (files).
"""

from __future__ import annotations

import json
import logging
import pickle
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import orbax.checkpoint as ocp
from orbax.checkpoint import checkpoint_managers as cm

from jaxglove import __version__
from jaxglove.data.windows import Normalizer
from jaxglove.errors import JaxgloveError
from jaxglove.train.config import RESUMABLE_CHANGES, TrainConfig, config_differences, config_from_dict, write_config
from jaxglove.train.setup import optimizer, window_of

RUN_FORMAT = "jaxglove-run"
RUN_FORMAT_VERSION = 1
CHECKPOINT_DIR = "checkpoints"


class CheckpointError(JaxgloveError):
    """A run directory or checkpoint is missing, corrupt or not a jaxglove run."""


def _quiet_orbax():
    for name in ("absl", "orbax", "orbax.checkpoint"):
        logging.getLogger(name).setLevel(logging.ERROR)


def _manager(directory: Path, read_only: bool = False):
    _quiet_orbax()
    policy = cm.AnyPreservationPolicy(
        [cm.LatestN(n=1), cm.BestN(get_metric_fn=lambda m: m["val_loss"], reverse=True, n=1)]
    )
    options = ocp.CheckpointManagerOptions(
        enable_async_checkpointing=False,
        preservation_policy=policy,
        best_fn=lambda m: m["val_loss"],
        best_mode="min",
        create=not read_only,
        read_only=read_only,
        cleanup_tmp_directories=not read_only,
    )
    try:
        return ocp.CheckpointManager(directory.absolute(), item_names=("state", "meta"), options=options)
    except Exception as err:  # noqa: BLE001 - orbax raises many types on foreign directories
        raise CheckpointError(
            f"{directory}: cannot open checkpoints ({type(err).__name__}: {_first_line(err)})"
        ) from None


def _first_line(err: BaseException) -> str:
    text = str(err).strip().splitlines()
    return text[0][:200] if text else ""


def _finite(v: float) -> float | None:
    return float(v) if v is not None and np.isfinite(v) else None


def read_run_json(run_dir: Path) -> dict:
    """Reads and checks ``RUN/run.json``.

    Raises:
      CheckpointError: no directory, no ``run.json``, unreadable or foreign ``run.json``.
    """
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise CheckpointError(f"{run_dir}: no such run directory")
    path = run_dir / "run.json"
    if not path.is_file():
        raise CheckpointError(f"{run_dir}: not a jaxglove run directory (no run.json)")
    try:
        info = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise CheckpointError(f"{path}: corrupt run.json ({_first_line(err)})") from None
    if not isinstance(info, dict) or info.get("format") != RUN_FORMAT:
        raise CheckpointError(f"{path}: not a jaxglove run (format tag missing)")
    if info.get("format_version") != RUN_FORMAT_VERSION:
        raise CheckpointError(f"{path}: run format version {info.get('format_version')} is not supported")
    for key in ("model", "inputs", "targets", "normalizer", "window"):
        if key not in info:
            raise CheckpointError(f"{path}: corrupt run.json (no '{key}')")
    return info


def read_run_config(run_dir: Path) -> TrainConfig:
    """The resolved `TrainConfig` saved in ``RUN/config.json``."""
    path = Path(run_dir) / "config.json"
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise CheckpointError(f"{run_dir}: not a jaxglove run directory (no config.json)") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise CheckpointError(f"{path}: corrupt config.json ({_first_line(err)})") from None
    try:
        return config_from_dict(data)
    except JaxgloveError as err:
        raise CheckpointError(f"{path}: invalid saved config: {err}") from None


def _abstract(tree: Any) -> Any:
    return jax.tree.map(lambda a: jax.ShapeDtypeStruct(np.shape(a), jnp.asarray(a).dtype), tree)


def _restore(mngr, step: int, template: dict | None, run_dir: Path) -> tuple[dict, dict]:
    try:
        state_args = (
            ocp.args.StandardRestore(_abstract(template)) if template is not None else ocp.args.StandardRestore()
        )
        out = mngr.restore(step, args=ocp.args.Composite(state=state_args, meta=ocp.args.JsonRestore()))
        state, meta = out["state"], out["meta"]
    except Exception as err:  # noqa: BLE001 - truncated files, wrong tree, foreign data: all one message
        raise CheckpointError(
            f"{run_dir}: checkpoint of epoch {step} is corrupt or does not match this model "
            f"({type(err).__name__}: {_first_line(err)})"
        ) from None
    if not isinstance(meta, dict) or meta.get("format") != RUN_FORMAT:
        raise CheckpointError(f"{run_dir}: checkpoint of epoch {step} is not a jaxglove checkpoint")
    return state, meta


def _params_are_arrays(params: Any) -> bool:
    leaves = jax.tree.leaves(params)
    return bool(leaves) and all(isinstance(l, (np.ndarray, jax.Array, np.generic)) for l in leaves)


class RunWriter:
    """Writes a run directory during training (impure).

    Args:
      run_dir: the directory (created; must be empty, or a run of the same config when resuming).
      cfg: the resolved config.
      normalizer: training-set normalisation.
      input_names, target_names, units: the model's channels.
      dataset_info: protocol, rate, train/val trial ids.
      resume: continue the run in ``run_dir``.

    Raises:
      CheckpointError: ``run_dir`` holds something else, or another run and ``resume`` is off, or a
        run whose config or data differ from this one's.
    """

    def __init__(
        self,
        run_dir: Path,
        cfg: TrainConfig,
        normalizer: Normalizer,
        *,
        input_names: Sequence[str],
        target_names: Sequence[str],
        units: dict,
        dataset_info: dict,
        resume: bool = False,
    ):
        self.run_dir = Path(run_dir)
        self.cfg = cfg
        self.normalizer = normalizer
        self.resumed: int | None = None
        self.last_saved: int | None = None
        self.info = {
            "format": RUN_FORMAT,
            "format_version": RUN_FORMAT_VERSION,
            "jaxglove_version": __version__,
            "model": cfg.model_name,
            "inputs": list(input_names),
            "targets": list(target_names),
            "units": units,
            "window": None,
            "normalizer": normalizer.to_dict(),
            "dataset": dataset_info,
        }
        self.info["window"] = window_of(cfg.build_model())
        exists = self.run_dir.exists() and (not self.run_dir.is_dir() or any(self.run_dir.iterdir()))
        if exists:
            if not (self.run_dir / "run.json").exists():
                raise CheckpointError(f"{self.run_dir}: exists and is not a jaxglove run directory")
            if not resume:
                raise CheckpointError(
                    f"{self.run_dir}: already holds a training run; pass --resume to continue it or choose another --out"
                )
            self._check_same_run()
        elif resume:
            pass  # nothing to resume: start afresh
        self.run_dir.mkdir(parents=True, exist_ok=True)
        (self.run_dir / "run.json").write_text(json.dumps(self.info, indent=1) + "\n")
        write_config(cfg, self.run_dir)
        self.mngr = _manager(self.run_dir / CHECKPOINT_DIR)
        latest = self.mngr.latest_step() if resume else None
        self.resumed = latest
        self.last_saved = latest
        self._truncate_metrics(-1 if latest is None else latest)

    def _check_same_run(self) -> None:
        old_info = read_run_json(self.run_dir)
        old_cfg = read_run_config(self.run_dir)
        diffs = [d for d in config_differences(old_cfg, self.cfg) if d not in RESUMABLE_CHANGES]
        if diffs:
            raise CheckpointError(
                f"{self.run_dir}: cannot resume: the run was made with another config "
                f"({', '.join(diffs[:5])} differ{'s' if len(diffs) == 1 else ''}; it is a run of '{old_info['model']}')"
            )
        if old_info["inputs"] != self.info["inputs"] or old_info["targets"] != self.info["targets"]:
            raise CheckpointError(f"{self.run_dir}: cannot resume: the run used other channels")
        old_n, new_n = old_info["normalizer"], self.info["normalizer"]
        if any(not np.allclose(old_n[k], new_n[k], rtol=1e-6, atol=1e-7) for k in new_n):
            raise CheckpointError(f"{self.run_dir}: cannot resume: the data differ from the run's training data")

    def _truncate_metrics(self, last_epoch: int) -> None:
        path = self.run_dir / "metrics.jsonl"
        if not path.exists():
            return
        keep = []
        for line in path.read_text().splitlines():
            try:
                if json.loads(line).get("epoch", 1 << 30) <= last_epoch:
                    keep.append(line)
            except json.JSONDecodeError:
                break
        path.write_text("".join(l + "\n" for l in keep))

    def _meta(self, epoch: int, rec: dict) -> dict:
        return {
            "format": RUN_FORMAT,
            "epoch": int(epoch),
            "model": self.cfg.model_name,
            "train_loss": _finite(rec.get("train_loss")),
            "val_loss": _finite(rec.get("val_loss")),
            "best_val_loss": _finite(rec.get("best_val_loss")),
            "best_epoch": int(rec.get("best_epoch", epoch)),
            "normalizer": self.normalizer.to_dict(),
            "config": self.cfg.to_dict(),
        }

    def save(self, epoch: int, params: Any, opt_state: Any, key: jax.Array, rec: dict) -> None:
        """Saves a full training state as checkpoint ``epoch``."""
        state = {
            "params": params,
            "opt_state": opt_state,
            "rng_key": jax.random.key_data(key),
            "epoch": jnp.asarray(epoch, jnp.int32),
        }
        val = rec.get("val_loss")
        metric = float(val) if val is not None and np.isfinite(val) else float("inf")
        self.mngr.save(
            int(epoch),
            args=ocp.args.Composite(state=ocp.args.StandardSave(state), meta=ocp.args.JsonSave(self._meta(epoch, rec))),
            metrics={"val_loss": metric},
            force=True,
        )
        self.mngr.wait_until_finished()
        self.last_saved = int(epoch)

    def save_fitted(self, params: Any, rec: dict) -> None:
        """Saves the parameters of a fitted (non-gradient) model as epoch 0."""
        if _params_are_arrays(params):
            state = {"params": params, "epoch": jnp.asarray(0, jnp.int32)}
        else:  # e.g. a scikit-learn forest: pickled beside the checkpoint (trusted, self-written file)
            with open(self.run_dir / "fitted.pkl", "wb") as f:
                pickle.dump(params, f)
            state = {"epoch": jnp.asarray(0, jnp.int32)}
        val = rec.get("val_loss")
        metric = float(val) if val is not None and np.isfinite(val) else float("inf")
        meta = self._meta(0, rec)
        meta["fitted"] = True
        self.mngr.save(
            0,
            args=ocp.args.Composite(state=ocp.args.StandardSave(state), meta=ocp.args.JsonSave(meta)),
            metrics={"val_loss": metric},
            force=True,
        )
        self.mngr.wait_until_finished()
        self.last_saved = 0

    def resumed_state(self, params_template: Any, opt_template: Any) -> tuple[dict, dict]:
        """Restores the latest checkpoint into the structure of the templates."""
        return _restore(self.mngr, self.resumed, _full_template(params_template, opt_template), self.run_dir)

    def best_params(self, params_template: Any, opt_template: Any) -> Any:
        """Parameters of the best checkpoint so far (``params_template`` if none is saved)."""
        step = self.mngr.best_step()
        if step is None:
            return params_template
        state, _ = _restore(self.mngr, step, _full_template(params_template, opt_template), self.run_dir)
        return state["params"]

    def log(self, rec: dict) -> None:
        """Appends one epoch's record to ``metrics.jsonl``."""
        clean = {k: (_finite(v) if isinstance(v, float) else v) for k, v in rec.items()}
        with open(self.run_dir / "metrics.jsonl", "a") as f:
            f.write(json.dumps(clean) + "\n")

    def close(self) -> None:
        self.mngr.close()


def _full_template(params: Any, opt_state: Any) -> dict:
    return {
        "params": params,
        "opt_state": opt_state,
        "rng_key": jax.random.key_data(jax.random.key(0)),
        "epoch": jnp.asarray(0, jnp.int32),
    }


def restore_params(run_dir: Path, model, which: str = "best") -> tuple[Any, dict]:
    """Restores the parameters of the ``best`` (or ``latest``) checkpoint of a run directory.

    Raises:
      CheckpointError: no checkpoints, a corrupt one, or one of another model.
    """
    run_dir = Path(run_dir)
    cdir = run_dir / CHECKPOINT_DIR
    if not cdir.is_dir():
        raise CheckpointError(f"{run_dir}: the run has no checkpoints")
    mngr = _manager(cdir, read_only=True)
    try:
        try:
            steps = mngr.all_steps()
        except Exception as err:  # noqa: BLE001
            raise CheckpointError(f"{cdir}: unreadable checkpoints ({_first_line(err)})") from None
        if not steps:
            raise CheckpointError(f"{run_dir}: the run has no complete checkpoint")
        step = mngr.best_step() if which == "best" else mngr.latest_step()
        if model.trainable:
            cfg = read_run_config(run_dir)
            params = model.init(jax.random.key(0))
            opt = optimizer(cfg.learning_rate, cfg.weight_decay).init(params)
            state, meta = _restore(mngr, step, _full_template(params, opt), run_dir)
            return state["params"], meta
        fitted_pkl = run_dir / "fitted.pkl"
        if fitted_pkl.exists():
            _, meta = _restore(mngr, step, None, run_dir)
            try:
                with open(fitted_pkl, "rb") as f:
                    params = pickle.load(f)
            except Exception as err:  # noqa: BLE001
                raise CheckpointError(f"{fitted_pkl}: corrupt fitted model ({type(err).__name__})") from None
            return params, meta
        template = {"params": model.init(jax.random.key(0)), "epoch": jnp.asarray(0, jnp.int32)}
        state, meta = _restore(mngr, step, template, run_dir)
        return state["params"], meta
    finally:
        mngr.close()
