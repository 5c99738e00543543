"""SGPN position control of the pneumatic glove: pressures solved through the trained SGPN.

Given target fingertip positions, the five pressures are found by gradient through the trained SGPN
(a feed-forward network of the pressures), bounded to 0-13 psi by ``p = p_max sigmoid(z)``
(`solve_pressures`), then applied open loop to `jaxglove.plant.pneumatic.simulate`; the error is
reported per finger (`position_control`).

References:
  The SGPN paper (position estimation for position control of the pneumatic glove).
"""

from __future__ import annotations

import csv
import json
from collections.abc import Callable, Sequence
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxglove import gloves
from jaxglove.errors import JaxgloveError
from jaxglove.plant import pneumatic
from jaxglove.train import load_run

FINGERS = gloves.FINGERS
PSI = gloves.PSI
PRESSURE_MAX = gloves.PRESSURE_MAX


def tip_columns(targets: Sequence[str], fingers: Sequence[str] = FINGERS) -> np.ndarray:
    """``[len(fingers), 3]`` columns of each finger's tip (x, y, z) among a model's targets."""
    try:
        return np.array([[list(targets).index(f"{f}_tip_{c}") for c in "xyz"] for f in fingers])
    except ValueError:
        raise JaxgloveError("the run does not estimate fingertip positions (<finger>_tip_x/y/z)") from None


def solve_pressures(
    predict: Callable,
    params,
    normalizer,
    targets: jax.Array,
    columns: np.ndarray,
    mask: jax.Array | None = None,
    steps: int = 300,
    learning_rate: float = 0.1,
    z0: jax.Array | None = None,
    p_max: float = PRESSURE_MAX,
) -> tuple[jax.Array, jax.Array]:
    """Pressures whose SGPN-estimated fingertip positions match the targets (gradient, Adam).

    ``p = p_max sigmoid(z)`` keeps every pressure in ``(0, p_max)`` (0-13 psi); the loss is the sum of
    squared fingertip position errors (mm^2) of the fingers in ``mask``; ``steps`` Adam steps on ``z``
    in one jitted ``lax.scan``.

    Args:
      predict: the SGPN's ``predict(params, x [1, 5]) -> y [78]`` (normalised in and out).
      params: its parameters.
      normalizer: the run's normalisation (pressures in Pa, positions in m).
      targets: ``[5, 3]`` target fingertip positions (m, palm frame), `FINGERS` order.
      columns: ``[5, 3]`` `tip_columns` of the model's targets.
      mask: ``[5]`` 1 for fingers with a target (default all).
      steps, learning_rate: Adam.
      z0: ``[5]`` starting logits (default 0: half of ``p_max``).
      p_max: upper pressure bound (Pa).

    Returns:
      ``(pressures [5] Pa, estimated tips [5, 3] m)``.

    References:
      The SGPN paper (position estimation from pressures for the glove's position control).
    """
    cols = jnp.asarray(columns)
    mask = jnp.ones(cols.shape[0]) if mask is None else jnp.asarray(mask, jnp.float32)
    targets = jnp.asarray(targets, jnp.float32)

    def tips_of(z):
        p = p_max * jax.nn.sigmoid(z)
        y = normalizer.y_inverse(predict(params, normalizer.x(p)[None, :]))
        return p, y[cols]

    def loss(z):
        _, tips = tips_of(z)
        return jnp.sum(mask[:, None] * (1e3 * (tips - targets)) ** 2)

    tx = optax.adam(learning_rate)

    @jax.jit
    def run(z):
        def body(carry, _):
            z, opt = carry
            g = jax.grad(loss)(z)
            upd, opt = tx.update(g, opt, z)
            return (optax.apply_updates(z, upd), opt), None

        (z, _), _ = jax.lax.scan(body, (z, tx.init(z)), None, length=steps)
        return tips_of(z)

    z0 = jnp.zeros(cols.shape[0], jnp.float32) if z0 is None else jnp.asarray(z0, jnp.float32)
    return run(z0)


def read_positions(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Reads target fingertip positions from a CSV or JSON file (metres, palm frame).

    CSV: a header ``finger,x,y,z`` and one row per finger (``thumb``, ``index``, ``middle``, ``ring``,
    ``pinky``; any subset). JSON: ``{"thumb": [x, y, z], ...}`` (any subset), or
    ``{"positions": {...}}``.

    Returns:
      ``(targets [5, 3], mask [5])`` in `FINGERS` order (0 / unused rows where a finger has no target).

    Raises:
      JaxgloveError: missing or malformed file (naming the row or key), unknown finger, no finger.
    """
    path = Path(path)
    if not path.is_file():
        raise JaxgloveError(f"{path}: no such positions file")
    rows: dict[str, list] = {}
    try:
        if path.suffix.lower() == ".json":
            data = json.loads(path.read_text())
            data = data.get("positions", data) if isinstance(data, dict) else data
            if not isinstance(data, dict):
                raise JaxgloveError(f"{path}: expected a JSON object finger -> [x, y, z]")
            rows = {str(k): v for k, v in data.items()}
        else:
            with open(path, newline="") as f:
                reader = csv.DictReader(f)
                if reader.fieldnames is None or [c.strip() for c in reader.fieldnames] != ["finger", "x", "y", "z"]:
                    raise JaxgloveError(f"{path}: the header must be 'finger,x,y,z'")
                for _i, r in enumerate(reader, start=2):
                    rows[r["finger"].strip()] = [r["x"], r["y"], r["z"]]
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise JaxgloveError(f"{path}: unreadable positions file ({err})") from None
    targets = np.zeros((5, 3))
    mask = np.zeros(5)
    for name, xyz in rows.items():
        if name not in FINGERS:
            raise JaxgloveError(f"{path}: unknown finger '{name}' (fingers: {', '.join(FINGERS)})")
        try:
            v = np.asarray([float(c) for c in xyz], np.float64)
        except (TypeError, ValueError):
            raise JaxgloveError(f"{path}: finger '{name}': x, y, z must be numbers (m)") from None
        if v.shape != (3,) or not np.all(np.isfinite(v)):
            raise JaxgloveError(f"{path}: finger '{name}': expected three finite numbers (m)")
        targets[FINGERS.index(name)] = v
        mask[FINGERS.index(name)] = 1.0
    if not mask.any():
        raise JaxgloveError(f"{path}: no finger positions")
    return targets, mask


def positions_from_trial(dataset, trial: int | None = None, sample: int | None = None) -> tuple[np.ndarray, int, int]:
    """Target fingertip positions ``[5, 3]`` from a test trial of SGPN data (default: the first test
    trial, at its sample of highest mean pressure). Returns ``(targets, trial, sample)``; the
    trial's measured pressures at that sample are ``dataset.x[dataset.trial_slice(trial)][sample]``."""
    ids = dataset.trial_indices("test")
    if trial is None:
        if len(ids) == 0:
            raise JaxgloveError("the dataset has no test trials")
        trial = int(ids[0])
    if not 0 <= trial < dataset.num_trials:
        raise JaxgloveError(f"trial {trial} is not in the dataset (0..{dataset.num_trials - 1})")
    sl = dataset.trial_slice(trial)
    x = dataset.x[sl]
    if sample is None:
        sample = int(np.argmax(x.mean(axis=1)))
    if not 0 <= sample < x.shape[0]:
        raise JaxgloveError(f"sample {sample} is not in trial {trial} (0..{x.shape[0] - 1})")
    cols = tip_columns(dataset.target_names)
    return np.asarray(dataset.y[sl][sample][cols], np.float64), trial, sample


def position_control(
    run_dir,
    targets: np.ndarray,
    mask: np.ndarray | None = None,
    hold_s: float = 3.0,
    seed: int = 0,
    steps: int = 300,
    reference_pressures: np.ndarray | None = None,
) -> dict:
    """SGPN position control: solve the pressures, apply them open loop to the pneumatic glove.

    The pressures from `solve_pressures` are held for ``hold_s`` on `jaxglove.plant.pneumatic.simulate`
    (after its settling at zero pressure); the reached fingertip positions are the mean of the
    noise-free positions over the last 0.5 s.

    Returns:
      A JSON-ready dict: ``pressures_pa``, ``pressures_psi``, per finger ``target``, ``estimated``
      (SGPN at the solved pressures), ``reached`` (m) and ``error_mm`` (|reached - target|) and
      ``model_error_mm`` (|estimated - target|, the solver's residual); ``mean_error_mm``. With
      ``reference_pressures`` (``[5]`` Pa, e.g. the pressures that produced the targets in a trial)
      also ``reference``: the same open-loop run with those pressures, per finger ``error_mm`` (what
      holding the recorded pressures gives: the plant's dynamics, hysteresis and wrist wander, with
      no estimator error).
    """
    model, params, normalizer, config = load_run(run_dir)
    if config.protocol != gloves.SGPN.name:
        raise JaxgloveError(f"{run_dir}: position control needs an sgpn run, this is a '{config.protocol}' run")
    if tuple(config.inputs) != gloves.SGPN.inputs:
        raise JaxgloveError(f"{run_dir}: the run's inputs are not the five pressures")
    cols = tip_columns(model.targets)
    mask = np.ones(5) if mask is None else np.asarray(mask, np.float64)
    p, est = solve_pressures(model.predict, params, normalizer, targets, cols, mask, steps=steps)
    p = np.asarray(p, np.float64)
    n = int(round(hold_s * pneumatic.RATE_HZ))
    last = max(1, int(round(0.5 * pneumatic.RATE_HZ)))

    def hold(pressures):
        cmd = np.broadcast_to(np.asarray(pressures, np.float32), (n, 5))
        out = pneumatic.simulate_jit(pneumatic.default_params(), cmd, jax.random.key(seed))
        return np.asarray(out["positions_clean"], np.float64)[-last:].mean(axis=0)[cols]

    reached = hold(p)
    est = np.asarray(est, np.float64)
    fingers = {}
    for i, f in enumerate(FINGERS):
        if not mask[i]:
            continue
        fingers[f] = {
            "target": targets[i].tolist(),
            "estimated": est[i].tolist(),
            "reached": reached[i].tolist(),
            "error_mm": float(1e3 * np.linalg.norm(reached[i] - targets[i])),
            "model_error_mm": float(1e3 * np.linalg.norm(est[i] - targets[i])),
        }
    errs = [v["error_mm"] for v in fingers.values()]
    res = {
        "pressures_pa": p.tolist(),
        "pressures_psi": (p / PSI).tolist(),
        "fingers": fingers,
        "mean_error_mm": float(np.mean(errs)),
        "max_error_mm": float(np.max(errs)),
        "hold_s": hold_s,
    }
    if reference_pressures is not None:
        ref = hold(np.clip(np.asarray(reference_pressures, np.float64), 0.0, PRESSURE_MAX))
        per = {f: float(1e3 * np.linalg.norm(ref[i] - targets[i])) for i, f in enumerate(FINGERS) if mask[i]}
        res["reference"] = {
            "pressures_psi": (np.asarray(reference_pressures) / PSI).tolist(),
            "error_mm": per,
            "mean_error_mm": float(np.mean(list(per.values()))),
        }
    return res
