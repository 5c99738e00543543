"""jaxglove: a JAX library for soft wearable robotic gloves.

Subpackages follow the physical chain: ``plant`` (tendon-sheath law, drives, objects, MJCF gloves)
-> ``data`` (protocols, windows, I/O) -> ``nn`` (cells, attention, estimators) -> ``train`` ->
``sweep``, ``sysid``, ``control``, ``realtime`` -> ``cli``.
"""

__version__ = "0.1.0"
