"""Results over seeds: mean and spread of ``reproduce`` results, and each ordering as held on k of n.

``jaxglove reproduce`` runs every model once per *model seed* (initialisation, train/validation
split, shuffle) on the data of every *protocol seed* (one simulated dataset each). Three levels:

1. one run: the results of one model seed on one protocol seed (`reproduce`'s per-run dict);
2. one protocol seed: `combine_model_seeds` — every number the mean over the model seeds, with its
   spread (`jaxglove.train.metrics.summary`: mean, sample std, min, max, n);
3. all protocol seeds: `combine_protocol_seeds` — the mean over the protocol seeds of level 2's means,
   the spread over the protocol seeds; the model-seed spread of every protocol seed kept beside.

A result of one protocol seed and one model seed is the special case n = 1 of the same format:
``combine_protocol_seeds([r]) is r``. Keys of a combined result besides the run's own:

* ``seeds``: ``{"protocol": [...], "model": [...]}``;
* ``spread``: the tree of `TABLE_KEYS` with every number replaced by its summary over the seeds
  the means are over (``spread_over``: ``"protocol seeds"`` or ``"model seeds"``);
* ``per_seed``: protocol seed -> ``{data, rmse: {model: mean}, rmse_by_model_seed: {model: {seed:
  rmse}}, model_seed_spread: {model: summary}}``;
* ``ordering_seeds``: claim -> ``{held, n}`` over the protocol seeds (on each seed's model-seed means),
  ``margins_pct`` per protocol seed (``100 (RMSE_a - RMSE_b) / RMSE_b``), ``model_seed_margins_pct``
  (per protocol seed, per model seed, a and b of the same model seed), ``model_seed_spread_pct`` (the
  sample std of those margins), ``beyond_spread`` (held by more than that spread), and ``held_runs``
  of ``n_runs`` (over every protocol seed x model seed pair).

Pure host code on JSON-ready dicts.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

from jaxglove.train import metrics as M

#: Result keys whose numbers are averaged over seeds (the tables); the rest is taken from the first seed.
TABLE_KEYS = (
    "models",
    "per_object",
    "stiffness",
    "repeat",
    "daily",
    "t_study",
    "per_size",
    "per_angle_range",
    "per_force_range",
    "bending_change",
    "dynamic",
    "table2",
)
_SUMMARY_KEYS = frozenset(("mean", "std", "min", "max", "n"))


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def is_summary(v: Any) -> bool:
    """Whether ``v`` is a leaf of a spread tree (`metrics.summary`'s dict)."""
    return isinstance(v, dict) and set(v) == _SUMMARY_KEYS


def aggregate(trees: Sequence[Any]) -> tuple[Any, Any]:
    """``(mean tree, spread tree)`` of JSON trees of the same shape, one per seed.

    Dicts are matched by key (a key missing in some trees is averaged over those that have it),
    lists of equal length element by element, lists of bins (dicts with a lower edge ``lo``) bin by bin. A number's mean is the mean of the non-None values (the
    value itself when they are all equal, so integers stay integers) and its spread the
    `metrics.summary` of them; other leaves (strings, bools) are kept when equal in every tree, else
    None, and have no spread (None). Other lists of different lengths give None.

    Examples:
      >>> aggregate([{"a": 1.0, "b": "x"}, {"a": 3.0, "b": "x"}])[0]
      {'a': 2.0, 'b': 'x'}
    """
    present = [t for t in trees if t is not None]
    if not present:
        return None, None
    if all(isinstance(t, dict) for t in present):
        keys = list(dict.fromkeys(k for t in present for k in t))
        pairs = {k: aggregate([t[k] for t in present if k in t]) for k in keys}
        return {k: v[0] for k, v in pairs.items()}, {k: v[1] for k, v in pairs.items()}
    if all(isinstance(t, list) for t in present):
        if all(isinstance(b, dict) and "lo" in b for t in present for b in t):
            # bins (per force range, per angle range): matched by their lower edge
            edges = sorted({b["lo"] for t in present for b in t}, key=lambda v: -math.inf if v is None else v)
            cols = [[b for t in present for b in t if b["lo"] == e] for e in edges]
        elif len({len(t) for t in present}) == 1:
            cols = [list(col) for col in zip(*present)]
        else:
            return None, None
        pairs = [aggregate(col) for col in cols]
        return [p[0] for p in pairs], [p[1] for p in pairs]
    if all(_is_num(t) for t in present):
        s = M.summary(present)
        mean = present[0] if all(t == present[0] for t in present) else s["mean"]
        return mean, s
    return (present[0] if all(t == present[0] for t in present) else None), None


#: ``results -> {group: ({claim: holds}, {claim: margin %})}``, groups ``orderings`` (the paper's)
#: and ``diagnostics``; claims are unique over the groups.
OrderingsFn = Callable[[dict], dict[str, tuple[dict, dict]]]
MARGIN_KEYS = {"orderings": "ordering_margins_pct", "diagnostics": "diagnostic_margins_pct"}


def _set_orderings(out: dict, groups: dict[str, tuple[dict, dict]]) -> tuple[dict, dict]:
    """Writes each group's holds and margins into ``out``; returns all claims' ``(holds, margins)``."""
    holds, margins = {}, {}
    for group, (h, m) in groups.items():
        out[group], out[MARGIN_KEYS[group]] = h, m
        holds.update(h)
        margins.update(m)
    return holds, margins


def combine_model_seeds(runs: dict[int, dict], protocol_seed: int, orderings: OrderingsFn) -> dict:
    """One protocol seed's result from its runs, one per model seed (level 2 of the module docstring).

    Args:
      runs: model seed -> that run's results (``models``, the tables, ``orderings``...), in seed order.
      protocol_seed: the protocol seed of the data.
      orderings: the paper's orderings and diagnostics of a results dict (`OrderingsFn`).

    Returns:
      The combined result; with one model seed its numbers are that run's.
    """
    seeds = list(runs)
    first = runs[seeds[0]]
    out = {k: v for k, v in first.items() if k not in TABLE_KEYS}
    spread = {}
    for key in TABLE_KEYS:
        if any(key in r for r in runs.values()):
            out[key], spread[key] = aggregate([r.get(key) for r in runs.values()])
    p = str(protocol_seed)
    out["seeds"] = {"protocol": [protocol_seed], "model": seeds}
    out["spread"] = spread
    out["spread_over"] = "model seeds"
    by_seed = {k: {str(m): runs[m]["models"].get(k, {}).get("rmse") for m in seeds} for k in out["models"]}
    out["per_seed"] = {
        p: {
            "data": first.get("data"),
            "rmse": {k: v.get("rmse") for k, v in out["models"].items()},
            "rmse_by_model_seed": by_seed,
            "model_seed_spread": {k: M.summary(list(v.values())) for k, v in by_seed.items()},
        }
    }
    holds, margins = _set_orderings(out, orderings(out))
    per_run = {m: _set_orderings({}, orderings(runs[m])) for m in seeds}
    table = {}
    for claim, h in holds.items():
        run_margins = {str(m): per_run[m][1].get(claim) for m in seeds}
        run_holds = [per_run[m][0].get(claim) for m in seeds]
        sd = M.summary(list(run_margins.values()))["std"]
        margin = margins.get(claim)
        table[claim] = {
            "held": int(bool(h)),
            "n": int(h is not None),
            "margins_pct": {p: margin},
            "model_seed_margins_pct": {p: run_margins},
            "model_seed_spread_pct": {p: sd},
            "beyond_spread": {p: None if h is None or sd is None else bool(h and abs(margin) > sd)},
            "held_runs": sum(bool(v) for v in run_holds),
            "n_runs": sum(v is not None for v in run_holds),
        }
    out["ordering_seeds"] = table
    return out


def combine_protocol_seeds(results: Sequence[dict], orderings: OrderingsFn) -> dict:
    """The result over protocol seeds from each one's `combine_model_seeds` result (level 3).

    Means over the protocol seeds of each seed's model-seed means; ``spread`` over the protocol
    seeds; ``data``, ``per_seed`` and ``ordering_seeds`` joined. One result is returned as it is.
    """
    if len(results) == 1:
        return results[0]
    first = results[0]
    out = {k: v for k, v in first.items() if k not in TABLE_KEYS}
    spread = {}
    for key in TABLE_KEYS:
        if any(key in r for r in results):
            out[key], spread[key] = aggregate([r.get(key) for r in results])
    out["seeds"] = {"protocol": [s for r in results for s in r["seeds"]["protocol"]], "model": first["seeds"]["model"]}
    out["spread"] = spread
    out["spread_over"] = "protocol seeds"
    out["data"] = [r.get("data") for r in results]
    out["per_seed"] = {k: v for r in results for k, v in r["per_seed"].items()}
    holds, _ = _set_orderings(out, orderings(out))
    table = {}
    for claim in holds:
        rows = [r["ordering_seeds"][claim] for r in results if claim in r.get("ordering_seeds", {})]
        table[claim] = {
            "held": sum(row["held"] for row in rows),
            "n": sum(row["n"] for row in rows),
            **{
                k: {s: v for row in rows for s, v in row[k].items()}
                for k in ("margins_pct", "model_seed_margins_pct", "model_seed_spread_pct", "beyond_spread")
            },
            "held_runs": sum(row["held_runs"] for row in rows),
            "n_runs": sum(row["n_runs"] for row in rows),
        }
    out["ordering_seeds"] = table
    out["wall_time_s"] = {
        **{f"seed{r['seeds']['protocol'][0]}_total_s": r.get("wall_time_s", {}).get("total_s") for r in results},
        "total_s": sum(r.get("wall_time_s", {}).get("total_s") or 0.0 for r in results),
    }
    return out
