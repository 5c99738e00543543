"""The host side shared by the streaming estimators: the stream state on the device and ``update``."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from jaxglove.errors import JaxgloveError


class _Streaming:
    """Shared host side of `Estimator` and `ExportedEstimator`: the stream state and `update`.

    Subclasses set ``inputs``, ``targets``, ``window``, ``_zero_state() -> state`` (device arrays;
    the count is ``state[1]``) and ``_call(state, sample) -> (state, y)``.
    """

    inputs: tuple[str, ...]
    targets: tuple[str, ...]
    window: int
    _call: Callable
    _zero_state: Callable

    def reset(self) -> None:
        """Forgets every sample (the next one fills the window again)."""
        self._state = self._zero_state()
        self.last = None

    @property
    def count(self) -> int:
        """Samples received since the last reset."""
        return int(self._state[1])

    def update_all(self, sample: Sequence[float] | np.ndarray) -> np.ndarray:
        """Pushes one sample and returns the estimates of every target ``[Y]`` (physical units)."""
        x = np.asarray(sample, np.float32)
        if x.shape != (len(self.inputs),):
            raise JaxgloveError(
                f"a sample must have {len(self.inputs)} values ({', '.join(self.inputs)}), got shape {x.shape}"
            )
        self._state, y = self._call(self._state, x)
        self.last = np.asarray(y)
        return self.last

    def update(self, sample: Sequence[float] | np.ndarray) -> float:
        """Pushes one sample (the run's input channels, physical units, in `inputs` order) and returns
        the estimate of the first target (the fingertip force, N). Before ``T`` samples the window
        is padded with the first sample (see the module docstring)."""
        return float(self.update_all(sample)[0])

    def run(self, samples: np.ndarray) -> np.ndarray:
        """`update_all` over the rows of ``samples [S, F]``; returns ``[S, Y]``."""
        return np.stack([self.update_all(s) for s in np.asarray(samples, np.float32)])
