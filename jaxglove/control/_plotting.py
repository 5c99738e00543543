"""Figure of a force-control run: force against time and the flexion command (matplotlib, Agg)."""

from __future__ import annotations

from pathlib import Path

from jaxglove._plot import pyplot, save_png


def plot_control(res: dict, path: str | Path, title: str | None = None) -> Path:
    """Force vs time (target, estimate, true force; estimated and true feedback) and the command.

    Impure (writes an image; matplotlib's Agg backend).
    """
    plt = pyplot()
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True, gridspec_kw={"height_ratios": [2.2, 1]})
    tr = res["traces"]
    base = tr.get("estimate") or next(iter(tr.values()))
    t = base["time"]
    ax.plot(t, base["target"], "k--", lw=1.2, label="target")
    colors = {"estimate": "tab:blue", "true": "tab:green", "sensor": "tab:purple"}
    for fb, out in tr.items():
        m = res["metrics"][fb]
        lab = f"{fb} feedback: true force (t90 {_fmt(m['t90_s'], 2)} s, MAPE {_fmt(m['mape'], 1)} %)"
        ax.plot(t, out["force_true"], color=colors.get(fb, None), lw=1.6, label=lab)
        if fb == "estimate":
            ax.plot(t, out["estimate"], color="tab:orange", lw=1.0, alpha=0.9, label="estimate (in the loop)")
        ax2.plot(t, 1e3 * out["command"], color=colors.get(fb, None), lw=1.2, label=f"{fb} feedback")
    ax.set_ylabel("fingertip force (N)")
    ax.legend(loc="lower right", fontsize=8)
    ax.grid(alpha=0.3)
    ax2.set_ylabel("flexion command (mm)")
    ax2.set_xlabel("time (s)")
    ax2.grid(alpha=0.3)
    ax2.legend(loc="lower right", fontsize=8)
    g = res["gains"]
    pre = res["preload"]
    after = f" after {pre['force']:g} N pre-load" if pre["time_s"] > 0 else ""
    ax.set_title(
        title
        or f"{res['variant']} {res['object']}: {res['target']:g} N step{after}; PID kp {g['kp']:.3g} m/N, "
        f"ki {g['ki']:.3g} m/(N s), kd {g['kd']:.3g} m s/N",
        fontsize=10,
    )
    return save_png(fig, path)


def _fmt(v, nd):
    return "-" if v is None else f"{v:.{nd}f}"
