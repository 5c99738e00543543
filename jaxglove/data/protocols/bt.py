"""BT-LSTM protocol: Exo-Glove Poly II grasping a dynamometer of 5 sizes (placeholder)."""

from __future__ import annotations

INPUTS = (
    "grasp_state",
    "moving_state",
    "cmd_position",
    "position",
    "flex_tension",
    "ext_tension",
    "flex_bending",
    "ext_bending",
)
TARGETS = ("force",)
UNITS = {
    "grasp_state": "1",
    "moving_state": "1",
    "cmd_position": "m",
    "position": "m",
    "flex_tension": "N",
    "ext_tension": "N",
    "flex_bending": "rad",
    "ext_bending": "rad",
    "force": "N",
}
RATE_HZ = 80.0
WINDOW = 40
