"""Hyperparameter and plant sweeps: many models (or plants) in one compiled, sharded program.

See ``docs/sweep.md``. The public API, one name a line:
"""

from jaxglove.sweep.spec import SweepSpec, from_document, load_spec

__all__ = [
    "SweepSpec",
    "from_document",
    "load_spec",
]
