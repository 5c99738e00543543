"""SATA-LSTM protocol: grasp-and-release of 7 cylinders with the NAME-TAG glove (placeholder)."""

from __future__ import annotations

INPUTS = ("ext_tension_middle", "ext_tension_index", "flex_tension", "encoder", "current", "d_encoder", "d_current")
TARGETS = ("force", "stiffness")
UNITS = {
    "ext_tension_middle": "N",
    "ext_tension_index": "N",
    "flex_tension": "N",
    "encoder": "rad",
    "current": "A",
    "d_encoder": "rad",
    "d_current": "A",
    "force": "N",
    "stiffness": "N/m",
}
RATE_HZ = 100.0
WINDOW = 40
