"""The papers' data-collection protocols, simulated on jaxglove's plants.

Each protocol is a module ``jaxglove.data.protocols.<name>`` exposing ``INPUTS`` and ``TARGETS``
(channel names in column order), ``UNITS`` (channel -> SI unit), ``RATE_HZ``, ``WINDOW`` (the paper's
window length ``T`` in samples) and::

    simulate(seed=0, quick=False, objects=None, plant_overrides=None, progress=False) -> Dataset

Modules are imported lazily by ``get_protocol``, so that ``import jaxglove.data`` stays light:

* ``sata``: NAME-TAG tendon glove, 7 cylinders of SATA Table I, 100 Hz (``protocols/sata.py``);
* ``bt``: Exo-Glove Poly II, 5 dynamometer sizes, random sheath bending, 80 Hz (``protocols/bt.py``);
* ``sgpn``: 5-actuator pneumatic glove, 78 joint positions, 20 Hz (``protocols/sgpn.py``).
"""

from __future__ import annotations

import importlib
from types import ModuleType

from jaxglove.errors import JaxgloveError

PROTOCOLS = ("sata", "bt", "sgpn")

# Fallbacks for protocol modules that do not define RATE_HZ / WINDOW themselves.
_DEFAULT_RATE_HZ = {"sata": 100.0, "bt": 80.0, "sgpn": 20.0}
_DEFAULT_WINDOW = {"sata": 40, "bt": 40, "sgpn": 1}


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
    """The protocol's sampling rate (Hz): the module's ``RATE_HZ`` or the paper's value."""
    return float(getattr(get_protocol(name), "RATE_HZ", _DEFAULT_RATE_HZ[name]))


def default_window(name: str) -> int:
    """The protocol's window length ``T`` (samples): the module's ``WINDOW`` or the paper's value."""
    return int(getattr(get_protocol(name), "WINDOW", _DEFAULT_WINDOW[name]))


__all__ = ["PROTOCOLS", "default_window", "get_protocol", "rate_hz"]
