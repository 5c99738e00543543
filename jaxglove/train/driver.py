"""The one epoch loop of jaxglove: `jaxglove.train.train`, `jaxglove.sysid.finetune` and the sweeps.

`fit_epochs` runs an epoch function and a validation function for a range of epochs and keeps the
bookkeeping that every training loop needs: the losses on the host, divergence (a non-finite loss),
the best validation loss and its epoch, and the epoch's wall time. What a caller does with an epoch
(write a checkpoint, keep a copy of the best parameters, log, raise on divergence) it does in
``on_epoch``. Losses may be scalars (one model) or ``[M]`` arrays (M members trained together):
the bookkeeping is elementwise. Impure host loop.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np


class EpochStats(NamedTuple):
    """One epoch's numbers (host, float64; scalars or ``[M]`` arrays).

    Attributes:
      epoch: the epoch index.
      train_loss: mean training loss of the epoch.
      val_loss: validation loss (the training loss where there is no validation).
      improved: whether the validation loss is the lowest so far (never after divergence).
      best_val_loss, best_epoch: the lowest validation loss so far and its epoch (-1: none yet).
      diverged: the first epoch with a non-finite loss (-1: none).
      time_s: wall time of the epoch and its validation (s).
    """

    epoch: int
    train_loss: np.ndarray
    val_loss: np.ndarray
    improved: np.ndarray
    best_val_loss: np.ndarray
    best_epoch: np.ndarray
    diverged: np.ndarray
    time_s: float

    def record(self, i: int | None = None) -> dict:
        """The ``metrics.jsonl`` record of the epoch (of member ``i``)."""
        pick = (lambda a: a) if i is None else (lambda a: np.asarray(a)[i])
        return {
            "epoch": self.epoch,
            "train_loss": float(pick(self.train_loss)),
            "val_loss": float(pick(self.val_loss)),
            "best_val_loss": float(pick(self.best_val_loss)),
            "best_epoch": int(pick(self.best_epoch)),
            "time_s": self.time_s,
        }


class Fitted(NamedTuple):
    """What `fit_epochs` returns: the final state, the best validation loss and epoch, divergence."""

    state: Any
    best_val_loss: np.ndarray
    best_epoch: np.ndarray
    diverged: np.ndarray


def fit_epochs(
    epoch_fn: Callable[[Any, int], tuple[Any, Any]],
    val_fn: Callable[[Any], Any] | None,
    state: Any,
    *,
    epochs: int,
    start: int = 0,
    best_val_loss: Any = np.inf,
    best_epoch: Any = -1,
    on_epoch: Callable[[Any, EpochStats], None] | None = None,
) -> Fitted:
    """Runs epochs ``start .. epochs - 1``: ``state, loss = epoch_fn(state, epoch)``, then ``val_fn(state)``.

    Args:
      epoch_fn: one epoch, ``(state, epoch) -> (state, train loss)`` (scalar or ``[M]``).
      val_fn: ``state -> validation loss`` (same shape), or None to use the training loss.
      state: the starting state (parameters and optimiser state, as the caller likes).
      epochs: one past the last epoch.
      start: the first epoch (a resumed run's).
      best_val_loss, best_epoch: the best so far (a resumed run's; scalars or ``[M]``).
      on_epoch: ``on_epoch(state, stats)`` after each epoch (checkpoints, best copies, progress; it
        may raise, e.g. on ``stats.diverged``).

    Returns:
      `Fitted`.
    """
    best_val = np.asarray(best_val_loss, np.float64)
    best_ep = np.asarray(best_epoch, np.int64)
    diverged = np.full(best_val.shape, -1, np.int64)
    for epoch in range(start, epochs):
        t0 = time.perf_counter()
        state, loss = epoch_fn(state, epoch)
        loss_h = np.asarray(loss, np.float64)
        val_h = np.asarray(val_fn(state), np.float64) if val_fn is not None else loss_h
        bad = ~(np.isfinite(loss_h) & np.isfinite(val_h))
        diverged = np.where(bad & (diverged < 0), epoch, diverged)
        improved = (val_h < best_val) & (diverged < 0)
        best_val = np.where(improved, val_h, best_val)
        best_ep = np.where(improved, epoch, best_ep)
        stats = EpochStats(
            epoch, loss_h, val_h, improved, best_val, best_ep, diverged, round(time.perf_counter() - t0, 4)
        )
        if on_epoch is not None:
            on_epoch(state, stats)
    return Fitted(state, best_val, best_ep, diverged)
