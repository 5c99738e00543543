"""Loading an `export` artifact: `load_exported`, `ExportedEstimator` (jax and numpy only).

File format (a zip archive, stored uncompressed):

* ``meta.json``: ``format`` (``"jaxglove-export"``), ``format_version`` (2), ``jaxglove_version``,
  ``jax_version``, ``model``, ``inputs`` (channel names in sample order), ``units``, ``targets``,
  ``window`` ``T``, ``state`` (``shape`` and ``dtype`` of each state array, in the step's argument
  order; the initial state is all zeros), ``normalizer`` (``x_mean``, ``x_std``, ``y_mean``,
  ``y_std``; informational: the artifact applies them itself), ``platforms``, ``rate_hz``,
  ``padding`` (``"repeat_first"``);
* ``step.jaxexport``: ``jax.export.Exported.serialize()`` of
  ``step(*state, sample [F] f32) -> (*state, y [Y] f32)``, with ``sample`` in physical units and
  ``y`` the estimates of ``targets`` in physical units; ``state[0]`` is the window ``[T, F]`` and
  ``state[1]`` the sample count ``[]`` int32. Format 1 (still loaded) had the state
  ``(window, count)`` only.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
from jax import export as jexport

from jaxglove.errors import JaxgloveError
from jaxglove.realtime._host import _Streaming

EXPORT_FORMAT = "jaxglove-export"
EXPORT_FORMAT_VERSION = 2


class ExportedEstimator(_Streaming):
    """A streaming estimator loaded from an `export` artifact (no model or training code).

    Same ``update`` / ``update_all`` / ``reset`` / ``run`` as `Estimator`.

    Attributes:
      meta: the artifact's ``meta.json``.
      inputs, targets, window: from ``meta``.
      exported: the deserialized `jax.export.Exported`.
    """

    def __init__(self, meta: dict, exported: Any):
        self.meta = meta
        self.inputs = tuple(meta["inputs"])
        self.targets = tuple(meta["targets"])
        self.window = int(meta["window"])
        self.exported = exported
        # format 1 streamed the window alone: state (window [T, F] f32, count [] i32)
        spec = meta.get("state") or [
            {"shape": [self.window, len(self.inputs)], "dtype": "float32"},
            {"shape": [], "dtype": "int32"},
        ]
        self._zero_state = lambda: tuple(jnp.zeros(v["shape"], v["dtype"]) for v in spec)
        fn = jax.jit(exported.call)

        def call(state, x):
            out = fn(*state, x)
            return tuple(out[:-1]), out[-1]

        self._call = call
        self.reset()


def load_exported(path: str | Path) -> ExportedEstimator:
    """Loads an artifact written by `export` (``jaxglove export``).

    Imports only jax, numpy and this module: neither `jaxglove.nn` nor `jaxglove.train`.

    Args:
      path: the artifact.

    Returns:
      An `ExportedEstimator`.

    Raises:
      JaxgloveError: missing file, not a jaxglove export, unsupported version, corrupt payload.
    """
    path = Path(path)
    if not path.is_file():
        raise JaxgloveError(f"{path}: no such export file")
    try:
        with zipfile.ZipFile(path) as z:
            meta = json.loads(z.read("meta.json"))
            blob = z.read("step.jaxexport")
    except (zipfile.BadZipFile, KeyError, ValueError, OSError) as err:
        raise JaxgloveError(f"{path}: not a jaxglove export ({type(err).__name__})") from None
    if not isinstance(meta, dict) or meta.get("format") != EXPORT_FORMAT:
        raise JaxgloveError(f"{path}: not a jaxglove export (format tag missing)")
    if meta.get("format_version") not in (1, EXPORT_FORMAT_VERSION):
        raise JaxgloveError(f"{path}: export format version {meta.get('format_version')} is not supported")
    for key in ("inputs", "targets", "window"):
        if key not in meta:
            raise JaxgloveError(f"{path}: corrupt export (no '{key}' in meta.json)")
    try:
        exported = jexport.deserialize(bytearray(blob))
    except Exception as err:  # noqa: BLE001 - flatbuffer / version errors of many types
        raise JaxgloveError(f"{path}: corrupt or incompatible jax.export payload ({type(err).__name__})") from None
    return ExportedEstimator(meta, exported)
