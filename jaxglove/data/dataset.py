"""The in-memory dataset and its on-disk format.

A dataset is a set of trials (one grasp-and-release each) of one protocol, sampled at a fixed rate.
All trials are stored concatenated along time, with offsets, so that windows can be gathered on the
fly inside jit from one ``[N, F]`` array (no stride-1 copy of the data).

On disk a dataset is a directory with

* ``dataset.json``: protocol, jaxglove version, sampling rate, channels with units, objects, trials
  (object, split and per-trial metadata), splits, plant parameters, seed;
* ``arrays.npz``: ``x [N, F]`` float32 inputs, ``y [N, Y]`` float32 targets, ``time [N]`` float64
  seconds from each trial's start, ``offsets [n_trials + 1]`` int64; read with ``allow_pickle=False``.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from jaxglove import __version__
from jaxglove.errors import JaxgloveError

FORMAT_VERSION = 1
SPLITS = ("train", "test", "daily", "repeat", "dynamic")


@dataclasses.dataclass(frozen=True)
class Trial:
    """One trial's bookkeeping: which object, which split, and free-form metadata.

    Attributes:
      object: object name (``O1``..``O7``, ``S1``..``S5``, ``letter_cup``, ``grasp`` ...).
      split: one of ``SPLITS``.
      meta: per-trial facts in SI units, e.g. ``{"stiffness": 683.2, "theta": 3.1}``.
    """

    object: str
    split: str
    meta: dict = dataclasses.field(default_factory=dict)


@dataclasses.dataclass(frozen=True)
class Dataset:
    """Trials of one protocol, concatenated along time.

    Attributes:
      protocol: ``sata``, ``bt`` or ``sgpn``.
      rate_hz: sampling rate (Hz).
      input_names: names of the ``F`` input channels, in column order.
      target_names: names of the ``Y`` target channels.
      units: unit (SI) of every channel, by name.
      x: ``[N, F]`` float32 inputs.
      y: ``[N, Y]`` float32 targets.
      time: ``[N]`` float64 seconds since the start of each trial.
      offsets: ``[n_trials + 1]`` int64; trial ``i`` is rows ``offsets[i]:offsets[i+1]``.
      trials: one ``Trial`` per trial.
      meta: protocol-level facts: ``objects`` (name -> {stiffness, size, ...}), ``plant`` (parameter
        name -> value), ``seed``, ``source`` ("simulated" or "imported"), anything else.
    """

    protocol: str
    rate_hz: float
    input_names: tuple[str, ...]
    target_names: tuple[str, ...]
    units: dict
    x: np.ndarray
    y: np.ndarray
    time: np.ndarray
    offsets: np.ndarray
    trials: tuple[Trial, ...]
    meta: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        n = self.x.shape[0]
        if self.x.ndim != 2 or self.x.shape[1] != len(self.input_names):
            raise JaxgloveError(f"x has shape {self.x.shape}, expected [N, {len(self.input_names)}]")
        if self.y.shape != (n, len(self.target_names)):
            raise JaxgloveError(f"y has shape {self.y.shape}, expected [{n}, {len(self.target_names)}]")
        if self.time.shape != (n,):
            raise JaxgloveError(f"time has shape {self.time.shape}, expected [{n}]")
        if self.offsets.shape != (len(self.trials) + 1,) or self.offsets[0] != 0 or self.offsets[-1] != n:
            raise JaxgloveError("offsets do not match the trials and the number of samples")
        if np.any(np.diff(self.offsets) <= 0):
            raise JaxgloveError("every trial needs at least one sample")

    @property
    def num_trials(self) -> int:
        return len(self.trials)

    def trial_slice(self, i: int) -> slice:
        return slice(int(self.offsets[i]), int(self.offsets[i + 1]))

    def trial_lengths(self) -> np.ndarray:
        return np.diff(self.offsets)

    def trial_indices(self, split: str | None = None, objects: Sequence[str] | None = None) -> np.ndarray:
        """Indices of the trials of a split (all splits if None), optionally of some objects only."""
        return np.array(
            [
                i
                for i, t in enumerate(self.trials)
                if (split is None or t.split == split) and (objects is None or t.object in objects)
            ],
            dtype=np.int64,
        )

    def channel(self, name: str) -> np.ndarray:
        """One input or target channel as an ``[N]`` array."""
        if name in self.input_names:
            return self.x[:, self.input_names.index(name)]
        if name in self.target_names:
            return self.y[:, self.target_names.index(name)]
        raise JaxgloveError(f"no channel '{name}' in this {self.protocol} dataset")

    def select(self, trial_ids: Sequence[int]) -> Dataset:
        """A new dataset holding only the given trials, in that order."""
        trial_ids = [int(i) for i in trial_ids]
        if not trial_ids:
            raise JaxgloveError("selection holds no trials")
        rows = np.concatenate([np.arange(self.offsets[i], self.offsets[i + 1]) for i in trial_ids])
        lengths = np.array([self.offsets[i + 1] - self.offsets[i] for i in trial_ids])
        return dataclasses.replace(
            self,
            x=self.x[rows],
            y=self.y[rows],
            time=self.time[rows],
            offsets=np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64),
            trials=tuple(self.trials[i] for i in trial_ids),
        )


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def to_json(ds: Dataset) -> dict:
    splits: dict[str, int] = {}
    for t in ds.trials:
        splits[t.split] = splits.get(t.split, 0) + 1
    return _jsonable(
        {
            "format_version": FORMAT_VERSION,
            "jaxglove_version": __version__,
            "protocol": ds.protocol,
            "rate_hz": ds.rate_hz,
            "channels": {
                "inputs": [{"name": n, "unit": ds.units.get(n, "")} for n in ds.input_names],
                "targets": [{"name": n, "unit": ds.units.get(n, "")} for n in ds.target_names],
            },
            "num_samples": int(ds.x.shape[0]),
            "splits": splits,
            "trials": [{"object": t.object, "split": t.split, **t.meta} for t in ds.trials],
            **ds.meta,
        }
    )


def save(ds: Dataset, out: str | Path, overwrite: bool = False) -> Path:
    """Writes ``ds`` to directory ``out`` atomically (a temporary directory renamed at the end).

    Raises:
      JaxgloveError: ``out`` exists and is not empty (unless ``overwrite``).
    """
    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        if not overwrite:
            raise JaxgloveError(f"{out}: output directory exists and is not empty")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    try:
        meta = to_json(ds)
        with open(tmp / "dataset.json", "w") as f:
            json.dump(meta, f, indent=1, sort_keys=False)
            f.write("\n")
        # np.savez is deterministic for fixed arrays (zip entries carry a fixed timestamp).
        np.savez(
            tmp / "arrays.npz",
            x=np.ascontiguousarray(ds.x, dtype=np.float32),
            y=np.ascontiguousarray(ds.y, dtype=np.float32),
            time=np.ascontiguousarray(ds.time, dtype=np.float64),
            offsets=np.ascontiguousarray(ds.offsets, dtype=np.int64),
        )
        mask = os.umask(0)
        os.umask(mask)
        os.chmod(tmp, 0o777 & ~mask)  # mkdtemp makes 0700; give the directory ordinary permissions
        if out.exists():
            shutil.rmtree(out)
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out


_RESERVED = {"format_version", "jaxglove_version", "protocol", "rate_hz", "channels", "num_samples", "splits", "trials"}


def load(path: str | Path) -> Dataset:
    """Reads a dataset directory written by ``save`` (or ``jaxglove simulate`` / ``data import``).

    Raises:
      JaxgloveError: the directory, ``dataset.json`` or ``arrays.npz`` is missing or malformed.
    """
    path = Path(path)
    meta_path = path / "dataset.json"
    arr_path = path / "arrays.npz"
    if not path.is_dir():
        raise JaxgloveError(f"{path}: not a dataset directory")
    if not meta_path.is_file() or not arr_path.is_file():
        raise JaxgloveError(f"{path}: not a jaxglove dataset (needs dataset.json and arrays.npz)")
    try:
        with open(meta_path) as f:
            meta = json.load(f)
        with np.load(arr_path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in ("x", "y", "time", "offsets")}
    except (json.JSONDecodeError, OSError, KeyError, ValueError) as err:
        raise JaxgloveError(f"{path}: cannot read dataset: {err}") from None
    try:
        inputs = meta["channels"]["inputs"]
        targets = meta["channels"]["targets"]
        units = {c["name"]: c.get("unit", "") for c in inputs + targets}
        trials = tuple(
            Trial(t["object"], t["split"], {k: v for k, v in t.items() if k not in ("object", "split")})
            for t in meta["trials"]
        )
        return Dataset(
            protocol=meta["protocol"],
            rate_hz=float(meta["rate_hz"]),
            input_names=tuple(c["name"] for c in inputs),
            target_names=tuple(c["name"] for c in targets),
            units=units,
            x=arrays["x"],
            y=arrays["y"],
            time=arrays["time"],
            offsets=arrays["offsets"],
            trials=trials,
            meta={k: v for k, v in meta.items() if k not in _RESERVED},
        )
    except (KeyError, TypeError) as err:
        raise JaxgloveError(f"{meta_path}: malformed dataset metadata (missing {err})") from None
