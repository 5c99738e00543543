"""`export`: a run's streaming step, parameters and normalisation baked in, as a `jax.export` artifact."""

from __future__ import annotations

import json
import os
import zipfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import jax
import numpy as np
from jax import export as jexport

from jaxglove import __version__
from jaxglove.errors import JaxgloveError
from jaxglove.realtime._artifact import EXPORT_FORMAT, EXPORT_FORMAT_VERSION
from jaxglove.realtime._estimator import load_stream_run
from jaxglove.realtime._stream import make_stream


def export(run_dir: Any, out: str | Path, which: str = "best", platforms: Sequence[str] | None = None) -> Path:
    """Writes a deployment artifact of a run: the streaming step as a serialized `jax.export`.

    The parameters and the normalisation are constants of the exported function, so the artifact
    alone estimates (see the module docstring for the file format). Impure (writes ``out``).

    Args:
      run_dir: run directory (or a loaded `jaxglove.train.Run`).
      out: file to write (a zip archive; conventionally ``*.jgx``).
      which: checkpoint, ``"best"`` or ``"latest"``.
      platforms: `jax.export` platforms (default: this one, e.g. ``("cpu",)``).

    Returns:
      The path written.

    Raises:
      JaxgloveError: unreadable run, or ``out`` cannot be written.
    """
    model, params, normalizer, config = load_stream_run(run_dir, which)
    stream = make_stream(model, normalizer)
    leaves, treedef = jax.tree.flatten(stream.init(params))

    def step(*args):
        state, y = stream.step(params, jax.tree.unflatten(treedef, args[:-1]), args[-1])
        return (*jax.tree.leaves(state), y)

    specs = [jax.ShapeDtypeStruct(l.shape, l.dtype) for l in leaves]
    kw = {} if platforms is None else {"platforms": tuple(platforms)}
    exp = jexport.export(jax.jit(step), **kw)(*specs, jax.ShapeDtypeStruct((len(config.inputs),), np.float32))
    units = {}
    if not isinstance(run_dir, tuple):
        try:
            units = json.loads((Path(run_dir) / "run.json").read_text()).get("units", {})
        except (OSError, ValueError):
            units = {}
    rate = None
    if not isinstance(run_dir, tuple):
        try:
            rate = json.loads((Path(run_dir) / "run.json").read_text()).get("dataset", {}).get("rate_hz")
        except (OSError, ValueError):
            rate = None
    meta = {
        "format": EXPORT_FORMAT,
        "format_version": EXPORT_FORMAT_VERSION,
        "jaxglove_version": __version__,
        "jax_version": jax.__version__,
        "model": model.name,
        "inputs": list(config.inputs),
        "units": units,
        "targets": list(model.targets),
        "window": int(getattr(model.config, "window", 1) or 1),
        "state": [{"shape": list(l.shape), "dtype": str(l.dtype)} for l in leaves],
        "rate_hz": rate,
        "normalizer": normalizer.to_dict(),
        "platforms": list(exp.platforms),
        "padding": "repeat_first",
    }
    out = Path(out)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(out.name + ".tmp")
        with zipfile.ZipFile(tmp, "w", compression=zipfile.ZIP_STORED) as z:
            z.writestr("meta.json", json.dumps(meta, indent=1) + "\n")
            z.writestr("step.jaxexport", bytes(exp.serialize()))
        os.replace(tmp, out)
    except OSError as err:
        raise JaxgloveError(f"{out}: cannot write ({err.strerror or err})") from None
    return out
