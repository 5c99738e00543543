"""Recalibration to a re-assembled glove: fit the plant on a few repeat trials, re-simulate, fine-tune.

`recalibrate` fits the plant (`jaxglove.sysid.fit`, in `fit_stages`) to trials of the ``repeat``
split, re-simulates the training protocol with the fitted parameters, fine-tunes the run's
estimator on it (`finetune`, the shared epoch loop `jaxglove.train.fit_epochs`) and evaluates
before and after on the repeat trials not fitted (SATA Table V, BT Table II). Impure host drivers.

References:
  SATA-LSTM paper, Sec. IV.F; BT-LSTM paper, Sec. IV.F (repeatability on a re-assembled system).
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxglove import gloves
from jaxglove.data import protocols, windows
from jaxglove.errors import JaxgloveError
from jaxglove.plant import glove
from jaxglove.sysid._data import FIXED_PARAMS
from jaxglove.sysid._fit import _jsonable, fit, plot_fit, select_trials
from jaxglove.train import Run, evaluate, fit_epochs, load_run, loop
from jaxglove.train import checkpoint as ckpt

#: Parameters a re-assembly changes (SATA Sec. IV.F, BT Sec. IV.F): sheath routing, wire slack,
#: load-cell and force-sensor calibration. Used for a glove without a ``repeat_perturbation``.
RECALIBRATION_PARAMS = (
    "theta_offset",
    "flex_slack",
    "ext_slack",
    "flex_tension_offset",
    "ext_tension_offset",
    "flex_tension_gain",
    "ext_tension_gain",
    "force_offset",
)


#: Sensor calibrations: they scale or shift a reading and leave the plant's motion alone.
SENSOR_CALIBRATION = (
    "flex_tension_gain",
    "flex_tension_offset",
    "ext_tension_gain",
    "ext_tension_offset",
    "force_gain",
    "force_offset",
    "force_nonlinearity",
)


def fit_stages(names: Sequence[str]) -> list[tuple[str, ...]]:
    """The stages of a staged fit: the plant's own parameters first, then all of ``names``.

    Fitted together from a distant start, the sensor calibrations absorb the plant's errors (a low
    sheath angle against a load-cell offset, say) and lead LM into a wrong valley (docs/sysid.md, BT
    recalibration: cost 4535 against 2097 at the truth). With the calibrations held at their start
    the plant's motion parameters are fitted first; the second stage then refines everything.
    A single stage when ``names`` hold only one kind.
    """
    names = tuple(names)
    plant = tuple(n for n in names if n not in SENSOR_CALIBRATION)
    return [plant, names] if 0 < len(plant) < len(names) else [names]


def recalibration_params(protocol: str) -> tuple[str, ...]:
    """The parameters ``recalibrate`` fits by default: the glove's ``repeat_perturbation`` names."""
    names = tuple(gloves.get(protocol).repeat_perturbation) or RECALIBRATION_PARAMS
    return tuple(n for n in names if n in glove.PARAMS and n not in FIXED_PARAMS)


#: Default fine-tuning step size as a fraction of the run's: a freshly initialised Adam at the full
#: rate moves a trained estimator away from its optimum before it adapts (docs/sysid.md,
#: recalibration: held-out repeat RMSE 0.221 N at the run's rate, 0.195 N at 0.3x, 3 epochs).
FINETUNE_LR_SCALE = 0.3


def finetune(
    run,
    dataset,
    *,
    epochs: int = 10,
    learning_rate: float | None = None,
    seed: int = 0,
    progress_fn: Callable[[int, dict], None] | None = None,
):
    """Continue training a loaded run on the ``train`` split of ``dataset`` (impure host loop).

    The run's normaliser is kept (the fine-tuned model reads inputs as before); the optimiser is the
    run's Adam + L2 (`jaxglove.train.optimizer`), freshly initialised, at ``learning_rate`` (default
    ``FINETUNE_LR_SCALE`` x the run's); one jitted ``lax.scan`` per epoch (`jaxglove.train.make_epoch_fn`)
    in the shared epoch loop (`jaxglove.train.fit_epochs`); the parameters of the epoch of lowest
    validation loss (by-trial split of the training trials) are returned.

    Args:
      run: `jaxglove.train.Run` (``load_run``).
      dataset: data with the run's channels and a ``train`` split.
      epochs: fine-tuning epochs.
      learning_rate: Adam step size (default ``FINETUNE_LR_SCALE`` x the run's).
      seed: shuffling seed.
      progress_fn: ``progress_fn(epoch, record)``.

    Returns:
      ``(params, history)``.
    """
    model, params, normalizer, config = run
    if not model.trainable:
        raise JaxgloveError(f"model '{model.name}' is fitted, not trained: recalibrate needs a trainable model")
    window = loop.window_of(model)
    x, y = loop.select_channels(dataset, config.inputs, model.targets)
    xn = jnp.asarray(normalizer.x(x), jnp.float32)
    yn = jnp.asarray(normalizer.y(y), jnp.float32)
    train_all = dataset.trial_indices("train")
    if len(train_all) == 0:
        raise JaxgloveError("the re-simulated data have no 'train' trials")
    objects = [t.object for t in dataset.trials]
    tr, va = windows.split_train_val(objects, train_all, config.val_fraction, seed)
    ends = jnp.asarray(windows.window_ends(dataset.offsets, tr, window, config.stride), jnp.int32)
    weights = tuple(float(w) for w in (config.loss_weights or model.loss_weights))
    tx = loop.optimizer(learning_rate or FINETUNE_LR_SCALE * config.learning_rate, config.weight_decay)
    epoch_fn = loop.make_epoch_fn(model, tx, config.batch_size, window, config.noise_std, weights)
    loss_fn, _ = loop.make_eval_fn(model, window, weights)
    vb, vm = loop.pad_batches(windows.window_ends(dataset.offsets, va, window, 1), config.eval_batch_size)
    params = jax.tree.map(jnp.array, params)  # copies: the epoch function donates its inputs
    best, history = {"params": jax.tree.map(jnp.array, params)}, []

    def one_epoch(state, e):
        params, opt, loss = epoch_fn(*state, loop.epoch_key(seed + 7919, e), xn, yn, ends)
        return (params, opt), loss

    def on_epoch(state, st):
        rec = {
            "epoch": st.epoch,
            "train_loss": float(st.train_loss),
            "val_loss": float(st.val_loss),
            "time_s": st.time_s,
        }
        history.append(rec)
        if st.improved:
            best["params"] = jax.tree.map(jnp.array, state[0])
        if progress_fn:
            progress_fn(st.epoch, rec)

    val_fn = (lambda state: loss_fn(state[0], xn, yn, jnp.asarray(vb), jnp.asarray(vm))) if vb.shape[0] else None
    fit_epochs(one_epoch, val_fn, (params, tx.init(params)), epochs=epochs, on_epoch=on_epoch)
    return best["params"], history


def check_recalibrate_out(out: str | Path | None) -> None:
    """Raise before any work if ``out/run`` (where `recalibrate` writes the fine-tuned run) is taken."""
    if out is None:
        return
    target = Path(out) / "run"
    if target.exists() and (not target.is_dir() or any(target.iterdir())):
        raise JaxgloveError(f"{target}: already exists (the fine-tuned run goes there); choose another --out")


def recalibrate(
    run_dir: str | Path,
    dataset,
    *,
    trials: int = 3,
    names: Sequence[str] | None = None,
    epochs: int = 10,
    learning_rate: float | None = None,
    max_iter: int = 30,
    starts: int = 1,
    scale: str = "sensor",
    staged: bool = True,
    seed: int = 0,
    quick: bool | None = None,
    objects: Sequence[str] | None = None,
    out: str | Path | None = None,
    progress: Callable[[str], None] | None = None,
) -> dict:
    """Recalibrate a trained estimator to a re-assembled glove (impure driver: files, simulation).

    1. Fit the plant (`fit`, ``names`` default `recalibration_params`) to ``trials`` trials of the
       ``repeat`` split (evenly spaced over its objects), in the stages of `fit_stages` (``staged``);
    2. re-simulate the training protocol (``protocols.<p>.simulate``) with the fitted glove parameters
       as ``plant_overrides`` (``quick`` and ``objects`` default to the dataset's);
    3. fine-tune the run's estimator on the re-simulated ``train`` split (`finetune`);
    4. evaluate before and after (`jaxglove.train.evaluate`) on the repeat trials *not* used in step 1
       (SATA Table V, BT Table II: RMSE, MAE, MAPE of the force).

    Args:
      run_dir: trained run directory (``jaxglove train``).
      dataset: data with a ``repeat`` split, of the run's protocol.
      trials: repeat trials used for the plant fit.
      names: plant parameters to fit.
      epochs, learning_rate: fine-tuning.
      max_iter, starts: plant fit (per stage; ``starts`` of the first stage).
      staged: fit the plant's own parameters first, then all (`fit_stages`).
      scale: residual scale of the plant fit (`build_problem`; ``"sensor"``: the data's sensor-noise
        model, ``dataset.meta["plant"]``; ``"std"`` or ``"noise"`` for data without one).
      seed: seed of the fine-tuning; the re-simulation uses the data's protocol seed + 1 + ``seed``.
      quick, objects: of the re-simulation.
      out: directory for ``result.json``, ``fit.png`` and ``run/`` (the fine-tuned run).
      progress: ``progress(message)``.

    Returns:
      JSON-ready dict: ``before``, ``after`` (metrics on the held-out repeat trials), ``plant`` (the
      last stage's fit), ``stages`` (names, cost, iterations of each), ``overrides``, ``fit_trials``,
      ``eval_trials``, ``finetune`` (history), ``time_s``.
    """
    t0 = time.perf_counter()
    check_recalibrate_out(out)
    say = progress or (lambda m: None)
    run = load_run(run_dir)
    if run.config.protocol != dataset.protocol:
        raise JaxgloveError(f"run {run_dir} is for protocol '{run.config.protocol}', the data are '{dataset.protocol}'")
    repeat = dataset.trial_indices("repeat").tolist()
    if len(repeat) < 2:
        raise JaxgloveError("recalibrate needs at least 2 trials of the 'repeat' split (one to fit, one to test)")
    if trials >= len(repeat):
        raise JaxgloveError(
            f"--trials {trials}: the repeat split has only {len(repeat)} trials (keep some to evaluate)"
        )
    fit_ids = select_trials(dataset, trials, split="repeat")
    eval_ids = [i for i in repeat if i not in set(fit_ids)]
    held_out = dataset.select(eval_ids)
    say(f"evaluating the run on {len(eval_ids)} held-out repeat trials")
    before = evaluate(run, held_out, "repeat")
    names = tuple(names or recalibration_params(dataset.protocol))
    say(f"fitting {', '.join(names)} on repeat trials {fit_ids}")
    init, stages = None, []
    for stage in fit_stages(names) if staged else [names]:
        say(f"  stage {len(stages) + 1}: {', '.join(stage)}")
        res = fit(
            dataset,
            stage,
            fit_ids,
            max_iter=max_iter,
            starts=starts if not stages else 1,
            seed=seed,
            scale=scale,
            init=init,
        )
        init = dict(res.params)
        stages.append({"names": list(stage), "cost": res.cost, "iterations": res.iterations})
    overrides = res.plant_overrides()
    mod = protocols.get_protocol(dataset.protocol)
    if quick is None:
        quick = bool(dataset.meta.get("quick", False))
    if objects is None:
        known = dataset.meta.get("objects")
        objects = list(known) if isinstance(known, dict) else None
    say(f"re-simulating the {dataset.protocol} protocol (quick={quick}) with the fitted plant")
    # other draws than the recorded data's (hand stiffness, placement, noise): new trials, not a replay
    sim_seed = int(dataset.meta.get("seed", 0)) + 1 + seed
    sim = mod.simulate(seed=sim_seed, quick=quick, objects=objects, plant_overrides=overrides)
    say(f"fine-tuning {run.model.name} for {epochs} epochs")
    params, history = finetune(
        run,
        sim,
        epochs=epochs,
        learning_rate=learning_rate,
        seed=seed,
        progress_fn=lambda e, r: say(f"  epoch {e}: train {r['train_loss']:.4g}, val {r['val_loss']:.4g}"),
    )
    tuned = Run(run.model, params, run.normalizer, run.config)
    after = evaluate(tuned, held_out, "repeat")
    keys = ("rmse", "mae", "mape", "n_windows", "n_trials")
    result = {
        "before": {k: before[k] for k in keys},
        "after": {k: after[k] for k in keys},
        "plant": res.to_json(),
        "stages": stages,
        "overrides": overrides,
        "fit_trials": fit_ids,
        "eval_trials": eval_ids,
        "finetune": history,
        "model": run.model.name,
        "time_s": time.perf_counter() - t0,
    }
    if out is not None:
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        plot_fit(res, out / "fit.png")
        _save_run(out / "run", tuned, sim, history)
        (out / "result.json").write_text(json.dumps(_jsonable(result), indent=1) + "\n")
    return _jsonable(result)


def _save_run(path: Path, run, dataset, history) -> None:
    """Write the fine-tuned estimator as a run directory (loadable by ``load_run``)."""
    model, params, normalizer, config = run
    cfg = dataclasses.replace(config, epochs=max(len(history), 1))
    writer = ckpt.RunWriter(
        path,
        cfg,
        normalizer,
        input_names=config.inputs,
        target_names=model.targets,
        units={n: dataset.units.get(n, "") for n in (*config.inputs, *model.targets)},
        dataset_info={"protocol": dataset.protocol, "rate_hz": dataset.rate_hz, "recalibrated": True},
    )
    tx = loop.optimizer(cfg.learning_rate, cfg.weight_decay)
    rec = dict(history[-1]) if history else {"epoch": 0, "train_loss": math.nan, "val_loss": math.nan}
    rec.update(
        best_val_loss=min(h["val_loss"] for h in history) if history else math.nan,
        best_epoch=int(np.argmin([h["val_loss"] for h in history])) if history else 0,
    )
    writer.log(rec)
    writer.save(int(rec["epoch"]), params, tx.init(params), loop.init_key(cfg.seed), rec)
    writer.close()
