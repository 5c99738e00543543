"""Shared machinery of the tendon-glove protocols (``sata``, ``bt``): parameters, keys, batched runs."""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from tqdm import tqdm

from jaxglove.data.dataset import Dataset
from jaxglove.errors import JaxgloveError
from jaxglove.plant import glove

#: Trials per vmapped call of the plant; a fixed size, so that the simulation compiles once.
CHUNK = 16

#: Codes folded into the seed's key, one per split (so that each split draws its own noise: the
#: ``repeat`` split is "another day").
SPLIT_CODES = {"train": 1, "test": 2, "daily": 3, "repeat": 4, "dynamic": 5, "reassembly": 100}


def select_objects(available: Sequence[str], requested: Sequence[str] | None, protocol: str) -> list[str]:
    """The objects to simulate: all of ``available`` or the requested ones, in table order.

    Raises:
      JaxgloveError: a requested name is not an object of the protocol.
    """
    if requested is None:
        return list(available)
    if not requested:
        raise JaxgloveError(f"--objects: no {protocol} objects selected (known: {', '.join(available)})")
    for name in requested:
        if name not in available:
            raise JaxgloveError(f"--objects: unknown {protocol} object '{name}' (known: {', '.join(available)})")
    return [o for o in available if o in set(requested)]


def plant_params(variant: str, overrides: Mapping[str, float] | None, protected: Mapping[str, str]):
    """Default plant parameters of ``variant`` with ``--set plant.NAME=VALUE`` overrides checked.

    Args:
      variant: ``"sata"`` or ``"bt"``.
      overrides: parameter name -> value (SI units, as in ``jaxglove.plant.glove.PARAMS``).
      protected: names the protocol sets per trial -> why (overriding them is an error).

    Returns:
      ``GloveParams``.

    Raises:
      JaxgloveError: unknown name, value outside the documented bounds, or a protected name.
    """
    overrides = dict(overrides or {})
    for name, value in overrides.items():
        if name not in glove.PARAMS:
            raise JaxgloveError(
                f"--set plant.{name}: unknown plant parameter '{name}' (known: {', '.join(sorted(glove.PARAMS))})"
            )
        if name in protected:
            raise JaxgloveError(f"--set plant.{name}: set per trial by the {variant} protocol ({protected[name]})")
        unit, (lo, hi), desc = glove.PARAMS[name]
        v = float(value)
        if not (math.isfinite(v) and lo <= v <= hi):
            raise JaxgloveError(f"--set plant.{name}={value:g}: out of bounds [{lo:g}, {hi:g}] {unit} ({desc})")
    return glove.default_params(variant, **{k: float(v) for k, v in overrides.items()})


def param_values(params) -> dict[str, float]:
    """Every plant parameter as a Python float, in ``PARAMS`` order (for ``dataset.json``)."""
    return {name: float(np.asarray(getattr(params, name))) for name in glove.PARAMS}


_DRAW_BLOCK = 128  # trials per draw call: one fixed shape, so the draws compile once


@functools.cache
def _draw_fn():
    def draw(seed, split_code, object_code, start):
        base = jax.random.fold_in(jax.random.fold_in(jax.random.key(seed), split_code), object_code)
        keys = jax.vmap(lambda i: jax.random.fold_in(base, i))(
            start + jax.numpy.arange(_DRAW_BLOCK, dtype=jax.numpy.uint32)
        )
        normal = jax.vmap(lambda k: jax.random.normal(jax.random.fold_in(k, 7), (4,)))(keys)
        uniform = jax.vmap(lambda k: jax.random.uniform(jax.random.fold_in(k, 8), (8,)))(keys)
        return keys, normal, uniform

    return jax.jit(draw)


def trial_draws(seed: int, split: str, object_code: int, n: int):
    """Per-trial randomness of the trials of one object in one split.

    Keys and draws depend only on (seed, split, object, trial index): ``--objects`` and ``--quick``
    do not change the draws of the trials they keep (a quick run's trials are the first ones of the
    full run's, up to the plant noise of other chunk compositions).

    Returns:
      ``(keys [n, 2], normal [n, 4], uniform [n, 8])``: PRNG key data (uint32, ``jax.random.key_data``)
      for the plant's sensor noise, and
      standard-normal and U(0, 1) draws for the protocol's own choices.
    """
    fn = _draw_fn()
    blocks = [
        fn(int(seed), SPLIT_CODES[split], int(object_code), jnp.uint32(s)) for s in range(0, max(n, 1), _DRAW_BLOCK)
    ]
    keys = np.concatenate([np.asarray(jax.random.key_data(b[0])) for b in blocks])[:n]
    normal = np.concatenate([np.asarray(b[1], np.float64) for b in blocks])[:n]
    uniform = np.concatenate([np.asarray(b[2], np.float64) for b in blocks])[:n]
    return keys, normal, uniform


@functools.cache
def _batched_simulate(variant: str, rate_hz: float):
    def one(params, command, theta, key_data):
        key = jax.random.wrap_key_data(key_data)
        return glove.simulate(variant, params, command, theta, key, rate_hz=rate_hz)

    return jax.jit(jax.vmap(one))


def run_batched(
    variant: str,
    rate_hz: float,
    base_params,
    per_trial: Mapping[str, np.ndarray],
    command: np.ndarray,
    theta: np.ndarray,
    keys,
    channels: Sequence[str],
    progress: bool = False,
    desc: str = "",
) -> dict[str, np.ndarray]:
    """Simulates B trials on the plant in vmapped chunks of ``CHUNK``.

    Args:
      variant: plant variant.
      rate_hz: sensor rate (Hz).
      base_params: ``GloveParams`` shared by all trials.
      per_trial: parameter name -> ``[B]`` values that differ between trials.
      command: ``[B, S, 2]`` drive targets (m of wire).
      theta: ``[B, S, 2]`` sheath bending (rad).
      keys: ``[B, 2]`` uint32 PRNG key data (sensor noise), from ``trial_draws``.
      channels: plant output channels to keep.
      progress: show a tqdm bar of chunks done.
      desc: label of the bar.

    Returns:
      channel -> ``[B, S]`` float32 numpy arrays.
    """
    unknown = [k for k in per_trial if k not in glove.PARAMS]
    if unknown:  # pragma: no cover - guards against plant API drift
        raise JaxgloveError(f"plant has no parameter(s) {', '.join(unknown)} that the protocol sets per trial")
    b = command.shape[0]
    keys = np.asarray(keys, np.uint32)
    base = {k: v for k, v in param_values(base_params).items() if k not in per_trial}
    fn = _batched_simulate(variant, float(rate_hz))
    n_chunks = -(-b // CHUNK)
    out: dict[str, list[np.ndarray]] = {c: [] for c in channels}
    with tqdm(total=n_chunks, desc=desc, unit="chunk", disable=not progress, leave=False) as bar:
        for c in range(n_chunks):
            idx = np.arange(c * CHUNK, (c + 1) * CHUNK)
            idx = np.minimum(idx, b - 1)  # pad the last chunk by repeating its last trial
            params = base_params.replace(
                **{k: np.full((CHUNK,), v, np.float32) for k, v in base.items()},
                **{k: np.asarray(v, np.float32)[idx] for k, v in per_trial.items()},
            )
            res = fn(params, np.asarray(command[idx], np.float32), np.asarray(theta[idx], np.float32), keys[idx])
            keep = min(CHUNK, b - c * CHUNK)
            for ch in channels:
                out[ch].append(np.asarray(res[ch], np.float32)[:keep])
            bar.update(1)
    return {ch: np.concatenate(v, axis=0) for ch, v in out.items()}


def perturb(params, seed: int, table):
    """A reassembled system: ``params`` with the parameters of ``table`` drawn around their values.

    ``table``: name -> (how, s): ``"add"`` adds N(0, s), ``"mul"`` multiplies by 1 + N(0, s),
    ``"uniform_mul"`` by 1 + U(-s, s) (s in the parameter's unit or dimensionless). Values are
    clipped to the bounds of ``jaxglove.plant.glove.PARAMS``; names the plant lacks are skipped.
    The draws are keyed from ``seed`` (one reassembly per seed).

    Returns:
      ``(params, changed)``: the new parameters and name -> new value (float).
    """
    _, normal, uniform = trial_draws(seed, "reassembly", 0, len(table))
    changed = {}
    for j, (name, (how, s)) in enumerate(table.items()):
        if name not in glove.PARAMS:  # plant without this parameter: nothing to re-mount
            continue
        v = float(np.asarray(getattr(params, name)))
        if how == "add":
            v = v + s * normal[j, 0]
        elif how == "mul":
            v = v * (1.0 + s * normal[j, 0])
        else:  # uniform_mul
            v = v * (1.0 + s * (2.0 * uniform[j, 0] - 1.0))
        lo, hi = glove.PARAMS[name][1]
        changed[name] = float(np.float32(min(max(v, lo), hi)))
    return params.replace(**{k: np.float32(v) for k, v in changed.items()}), changed


def assemble(protocol, rate_hz, inputs, targets, units, pieces, meta):
    """Concatenates per-trial arrays into a ``Dataset``.

    Args:
      pieces: list of ``(Trial, x [S_i, F], y [S_i, Y])`` in trial order.
    """
    lengths = np.array([p[1].shape[0] for p in pieces], np.int64)
    time = np.concatenate([np.arange(n, dtype=np.float64) / rate_hz for n in lengths])
    return Dataset(
        protocol=protocol,
        rate_hz=float(rate_hz),
        input_names=tuple(inputs),
        target_names=tuple(targets),
        units={c: units[c] for c in tuple(inputs) + tuple(targets)},
        x=np.concatenate([p[1] for p in pieces]).astype(np.float32),
        y=np.concatenate([p[2] for p in pieces]).astype(np.float32),
        time=time,
        offsets=np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64),
        trials=tuple(p[0] for p in pieces),
        meta=meta,
    )
