"""Hysteresis-loop figure of the tendon glove plant, after the papers' Figs. 2 (matplotlib, Agg).

Row 1 (SATA / NAME-TAG, SATA Fig. 2): three object stiffnesses (E30 567, 1:3 1433, D10 1967 N/m):
encoder vs flexion tension, encoder vs fingertip force, flexion tension vs fingertip force.
Row 2 (BT / Exo-Glove Poly II, BT Fig. 2(d)-(f)): three sheath bending angles (0, 180, 360 deg):
actuation length vs flexion tension, actuation length vs force, flexion tension vs force.

Run ``python -m jaxglove.plant.figures [out.png]`` (default ``docs/figures/hysteresis.png``).
"""

from __future__ import annotations

import sys

import jax
import jax.numpy as jnp
import numpy as np

from jaxglove._plot import pyplot, save_png
from jaxglove.plant import drives, glove

SATA_STIFFNESS = (567.0, 1433.0, 1967.0)  # N/m, SATA Fig. 2
BT_THETA = (0.0, np.pi, 2 * np.pi)  # rad, BT Fig. 2(d)-(f)


def hysteresis_data(bt_end_point: float = 0.04) -> dict[str, dict[str, np.ndarray]]:
    """Noise-free loops: ``{"sata": {...}, "bt": {...}}``, each channel [3, S] (SI units)."""
    cmd = drives.sata_grasp_command(100.0)
    th = jnp.zeros_like(cmd)
    p = jax.tree.map(lambda x: jnp.broadcast_to(x, (3,)), glove.default_params("sata"))
    p = p.replace(object_stiffness=jnp.asarray(SATA_STIFFNESS, jnp.float32))
    sata = jax.jit(jax.vmap(lambda q: glove.simulate("sata", q, cmd, th, jax.random.key(0))))(p)
    cmd_b = drives.bt_grasp_command(80.0, bt_end_point)
    thetas = jnp.asarray(BT_THETA, jnp.float32)[:, None, None] * jnp.ones_like(cmd_b)
    pb = glove.default_params("bt")
    bt = jax.jit(jax.vmap(lambda t: glove.simulate("bt", pb, cmd_b, t, jax.random.key(0))))(thetas)
    keep = ("drive_flex_true", "flex_tension_true", "force_true")
    return {"sata": {k: np.asarray(sata[k]) for k in keep}, "bt": {k: np.asarray(bt[k]) for k in keep}}


def hysteresis_figure(path: str = "docs/figures/hysteresis.png", data: dict | None = None) -> str:
    """Make the hysteresis-loop PNG (3 stiffnesses, 3 sheath angles) and return its path."""
    plt = pyplot()
    data = hysteresis_data() if data is None else data
    fig, axes = plt.subplots(2, 3, figsize=(13, 7.5), constrained_layout=True)
    rows = [
        ("sata", [f"k = {k:.0f} N/m" for k in SATA_STIFFNESS], "encoder (cm of wire)"),
        ("bt", [f"theta = {np.rad2deg(t):.0f} deg" for t in BT_THETA], "actuation length (cm)"),
    ]
    for r, (variant, labels, xlabel) in enumerate(rows):
        d = data[variant]
        for i, label in enumerate(labels):
            x, t, f = 100 * d["drive_flex_true"][i], d["flex_tension_true"][i], d["force_true"][i]
            axes[r, 0].plot(x, t, label=label)
            axes[r, 1].plot(x, f, label=label)
            axes[r, 2].plot(t, f, label=label)
        axes[r, 0].set(xlabel=xlabel, ylabel="flexion wire tension (N)")
        axes[r, 1].set(xlabel=xlabel, ylabel="fingertip force (N)" if r == 0 else "dynamometer force (N)")
        axes[r, 2].set(xlabel="flexion wire tension (N)", ylabel="force (N)")
        for ax in axes[r]:
            ax.grid(alpha=0.3)
            ax.legend(fontsize=8)
    axes[0, 1].set_title("SATA / NAME-TAG: object stiffness (cf. SATA Fig. 2)")
    axes[1, 1].set_title("BT / Exo-Glove Poly II: sheath bending (cf. BT Fig. 2(d)-(f))")
    save_png(fig, path, tight=False)
    return path


if __name__ == "__main__":
    print(hysteresis_figure(*sys.argv[1:2]))
