"""The one way jaxglove draws and writes figures: matplotlib on the Agg backend (no display needed)."""

from __future__ import annotations

from pathlib import Path
from typing import Any


def pyplot() -> Any:
    """``matplotlib.pyplot`` with the Agg backend selected (imported on first use, not at start-up)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_png(fig: Any, path: str | Path, dpi: int = 110, tight: bool = True) -> Path:
    """Writes ``fig`` to ``path`` (parent folders created) and closes it.

    Args:
      fig: a matplotlib figure.
      path: where the PNG goes.
      dpi: resolution.
      tight: apply ``fig.tight_layout()`` first (off for figures made with ``constrained_layout``).

    Returns:
      ``path`` as a `Path`.
    """
    path = Path(path)
    if tight:
        fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    pyplot().close(fig)
    return path
