"""The papers' data-collection protocols, simulated on jaxglove's plants.

Each protocol is a module ``jaxglove.data.protocols.<name>`` exposing ``GLOVE`` (its
`jaxglove.gloves.Glove`: channels, units, rate, window, objects) with the aliases ``INPUTS``,
``TARGETS``, ``UNITS``, ``RATE_HZ``, ``WINDOW``, and::

    simulate(seed=0, quick=False, objects=None, plant_overrides=None, progress=False) -> Dataset

Modules are imported lazily by ``get_protocol``, so that ``import jaxglove.data`` stays light:

* ``sata``: NAME-TAG tendon glove, 7 cylinders of SATA Table I, 100 Hz (``protocols/sata.py``);
* ``bt``: Exo-Glove Poly II, 5 dynamometer sizes, random sheath bending, 80 Hz (``protocols/bt.py``);
* ``sgpn``: 5-actuator pneumatic glove, 78 joint positions, 20 Hz (``protocols/sgpn.py``).
"""

from __future__ import annotations

import importlib
from types import ModuleType

from jaxglove import gloves
from jaxglove.data.protocols._tendon import assemble
from jaxglove.errors import JaxgloveError

PROTOCOLS = gloves.NAMES


def get_protocol(name: str) -> ModuleType:
    """Imports and returns the protocol module ``name`` (one of ``PROTOCOLS``).

    Raises:
      JaxgloveError: unknown name, or the module is not part of this installation.
    """
    if name not in PROTOCOLS:
        raise JaxgloveError(f"unknown protocol '{name}' (choose from {', '.join(PROTOCOLS)})")
    modname = f"{__name__}.{name}"
    try:
        return importlib.import_module(modname)
    except ModuleNotFoundError as err:
        if err.name == modname:
            raise JaxgloveError(f"protocol '{name}' is not available in this installation") from None
        raise


def rate_hz(name: str) -> float:
    """The protocol's sampling rate (Hz, `jaxglove.gloves.Glove.rate_hz`)."""
    return float(gloves.get(name).rate_hz)


def default_window(name: str) -> int:
    """The protocol's window length ``T`` (samples, `jaxglove.gloves.Glove.window`)."""
    return int(gloves.get(name).window)


__all__ = ["PROTOCOLS", "assemble", "default_window", "get_protocol", "rate_hz"]
