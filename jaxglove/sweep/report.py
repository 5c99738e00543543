"""Sweep outputs: ``results.json``, ``table.md`` and the figures (impure host code: files, matplotlib)."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from jaxglove._plot import pyplot, save_png


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        if not math.isfinite(v):
            return "-"
        return f"{v:.4g}"
    return str(v)


def markdown_table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A GitHub markdown table."""
    lines = ["| " + " | ".join(headers) + " |", "| " + " | ".join("---" for _ in headers) + " |"]
    lines += ["| " + " | ".join(_fmt(v) for v in r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def _json(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _json(obj.tolist())
    if isinstance(obj, np.generic):
        return _json(obj.item())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def write_json(obj: Any, path: Path) -> None:
    path.write_text(json.dumps(_json(obj), indent=1) + "\n")


def _object_order(dataset) -> list[str]:
    objs = (dataset.meta or {}).get("objects", {}) if dataset is not None else {}

    def stiff(o):
        v = objs.get(o, {})
        return v.get("stiffness_mean", v.get("stiffness", math.inf)) if isinstance(v, dict) else math.inf

    return sorted(objs, key=lambda o: (stiff(o), o))


def write_train_outputs(res: dict, dataset, out: Path) -> None:
    """``results.json``, ``table.md`` and ``sweep.png`` of a training sweep."""
    out = Path(out)
    write_json(res, out / "results.json")
    axes = list(res["axes"])
    unit = next((m["metrics"].get("unit") for m in res["members"] if m["metrics"].get("unit")), "")
    headers = ["member", "group", *axes, f"RMSE ({unit})", f"MAE ({unit})", "MAPE (%)", "best epoch", "best val loss"]
    rows = [
        [
            m["index"],
            m["group"],
            *(m["overrides"].get(a) for a in axes),
            m["metrics"].get("rmse"),
            m["metrics"].get("mae"),
            m["metrics"].get("mape"),
            m["best_epoch"],
            m["best_val_loss"],
        ]
        for m in res["members"]
    ]
    text = f"# Sweep ({res['split']} split)\n\n" + markdown_table(headers, rows)
    summary = _summary_by_first_axis(res)
    if summary:
        a = axes[0]
        text += f"\n## Mean over the other axes, by `{a}`\n\n" + markdown_table(
            [a, "members", f"RMSE mean ({unit})", "RMSE std", f"MAE mean ({unit})"], summary
        )
    (out / "table.md").write_text(text)
    plot_train(res, dataset, out / "sweep.png")


def _summary_by_first_axis(res: dict) -> list:
    axes = list(res["axes"])
    if not axes:
        return []
    a = axes[0]
    rows = []
    for v in res["axes"][a]:
        ms = [m for m in res["members"] if m["overrides"].get(a) == v and m["metrics"].get("rmse") is not None]
        r = [m["metrics"]["rmse"] for m in ms]
        e = [m["metrics"]["mae"] for m in ms]
        rows.append(
            [
                v,
                len(ms),
                float(np.mean(r)) if r else None,
                float(np.std(r)) if r else None,
                float(np.mean(e)) if e else None,
            ]
        )
    return rows


def plot_train(res: dict, dataset, path: Path) -> None:
    """Left: test RMSE of every member against the first swept key (mean as a line); right: heatmap of
    that key's values x objects (in stiffness order) -> mean RMSE per object."""
    plt = pyplot()
    axes = list(res["axes"])
    a = axes[0] if axes else None
    members = [m for m in res["members"] if m["metrics"].get("rmse") is not None]
    values = res["axes"][a] if a else [None]
    labels = [str(v) for v in values]
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(11, 4))
    pos = {str(v): i for i, v in enumerate(values)}
    xs = [pos[str(m["overrides"].get(a))] for m in members]
    ax0.scatter(xs, [m["metrics"]["rmse"] for m in members], s=18, alpha=0.7, label="members")
    means = [
        np.mean([m["metrics"]["rmse"] for m in members if str(m["overrides"].get(a)) == lab] or [np.nan])
        for lab in labels
    ]
    ax0.plot(range(len(labels)), means, "k-o", label="mean")
    ax0.set_xticks(range(len(labels)), labels)
    ax0.set_xlabel(a or "member")
    unit = next((m["metrics"].get("unit") for m in members if m["metrics"].get("unit")), "")
    ax0.set_ylabel(f"test RMSE ({unit})")
    ax0.legend()
    ax0.set_title("RMSE per member")
    objs = _object_order(dataset)
    objs = [o for o in objs if any(o in (m["metrics"].get("per_object") or {}) for m in members)]
    if objs:
        grid = np.full((len(labels), len(objs)), np.nan)
        for i, lab in enumerate(labels):
            for j, o in enumerate(objs):
                v = [
                    m["metrics"]["per_object"].get(o)
                    for m in members
                    if str(m["overrides"].get(a)) == lab and m["metrics"]["per_object"].get(o) is not None
                ]
                if v:
                    grid[i, j] = np.mean(v)
        im = ax1.imshow(grid, aspect="auto", cmap="viridis", origin="lower")
        fig.colorbar(im, ax=ax1, label=f"RMSE ({unit})")
        meta = (dataset.meta or {}).get("objects", {}) if dataset is not None else {}
        ticks = [f"{o}\n{meta.get(o, {}).get('stiffness_mean', '')}" for o in objs]
        ax1.set_xticks(range(len(objs)), ticks, fontsize=7)
        ax1.set_yticks(range(len(labels)), labels)
        ax1.set_xlabel("object (stiffness, N/m)")
        ax1.set_ylabel(a or "")
        ax1.set_title("mean RMSE per object")
    else:
        ax1.axis("off")
    save_png(fig, path, dpi=120)
