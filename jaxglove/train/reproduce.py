"""``reproduce``: one paper's experiments end to end: data, every model, tables and figures.

For a paper (``sata``, ``bt`` or ``sgpn``) this simulates the protocol (or reuses a dataset), trains
every model of the paper from ``configs/<model>.toml``, evaluates each on the paper's splits and
writes::

    DIR/data/            the dataset (unless --data was given)
    DIR/runs/<model>/    one run directory per model (usable by ``jaxglove evaluate``)
    DIR/results.json     models -> name -> {rmse, mae, mape, ...} and the paper's extra experiments
    DIR/tables.md        the paper's tables, from this run
    DIR/*.png            the figures

Seeds (`jaxglove.train.seeds`): ``model_seeds`` trains every model once per seed (other than the
config's own into ``runs/<model>_seed<M>``) and reports means and spreads over them; several
protocol seeds (``seeds``) give one such directory per seed, ``DIR/seed<S>/``, and ``DIR`` the means
over the seeds, their spread, each ordering as held on k of n seeds and ``fig_seeds.png``. One
protocol seed and one model seed is the special case of the same format.

Quick mode (``quick=True``) is the same pipeline scaled to a 2-core CPU in minutes: the protocol's
quick dataset, fewer epochs, a larger stride between training windows, a larger batch with a larger
learning rate, smaller networks, and a smaller T study; `QUICK` lists every change, and they are
written into ``results.json`` (``quick_changes``). The full protocol (the papers' epochs and sizes) is
meant for a GPU.

This module is impure host code (files, timing, plots).
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from jaxglove._plot import pyplot, save_png
from jaxglove.config import CONFIG_DIR, read_toml
from jaxglove.data.dataset import Dataset
from jaxglove.errors import JaxgloveError
from jaxglove.train.seeds import combine_model_seeds, combine_protocol_seeds, is_summary

# paper -> (results key, config file) in table order, the splits evaluated, the table labels. sata's
# lstm_oracle is no model of the paper: the LSTM given the true stiffness, a diagnostic.
PAPERS: dict[str, dict[str, Any]] = {
    "sata": {
        "models": [
            ("lr", "lr"),
            ("rf", "rf"),
            ("fc", "fc"),
            ("lstm", "lstm"),
            ("lstm_stiffness", "lstm_stiffness"),
            ("sata_lstm", "sata_lstm"),
            ("lstm_oracle", "lstm_oracle"),
        ],
        "splits": ("test", "daily", "repeat"),
        "labels": {
            "lr": "LR",
            "rf": "RF",
            "fc": "FC",
            "lstm": "LSTM",
            "lstm_stiffness": "LSTM+Stiffness",
            "sata_lstm": "SATA-LSTM",
            "lstm_oracle": "LSTM + true stiffness (diagnostic)",
        },
    },
    "bt": {
        "models": [("lstm", "lstm_bt"), ("lstm_boa", "lstm_boa"), ("bt_lstm", "bt_lstm")],
        "splits": ("test", "dynamic", "repeat"),
        "labels": {"lstm": "LSTM", "lstm_boa": "LSTM+BoA", "bt_lstm": "BT-LSTM"},
    },
    "sgpn": {
        "models": [("sgpn", "sgpn")],
        "splits": ("test",),
        "labels": {"sgpn": "SGPN"},
    },
}

# Quick mode: config overrides per paper (all models) and per model, in --set syntax.
QUICK: dict[str, dict[str, list[str]]] = {
    "sata": {
        "*": ["stride=4", "batch_size=64", "learning_rate=5e-3", "val_fraction=0.15", "checkpoint_every=5"],
        "lr": ["fit_max_windows=20000"],
        "rf": ["fit_max_windows=4000", "model.n_estimators=30", "model.max_depth=12", "model.max_features=0.3"],
        "fc": ["epochs=30"],
        "lstm": ["epochs=30", "model.hidden_size=16"],
        "lstm_stiffness": ["epochs=30", "model.hidden_size=16", "model.stiffness_hidden_size=16"],
        "sata_lstm": ["epochs=30", "model.hidden_size=16", "model.stiffness_hidden_size=16"],
        "lstm_oracle": ["epochs=30", "model.hidden_size=16"],
        "t_study": ["epochs=8", "stride=8"],
    },
    "bt": {
        "*": [
            "stride=4",
            "batch_size=64",
            "learning_rate=5e-3",
            "val_fraction=0.15",
            "epochs=15",
            "checkpoint_every=5",
            "model.hidden_size=16",
            "model.num_layers=2",
        ],
    },
    "sgpn": {
        "*": ["epochs=100", "checkpoint_every=20"],
    },
}
T_STUDY = (20, 40, 60)
EXTREMES_K = 5000
QUICK_EXTREMES_K = 500


def _model_key(override: str) -> str | None:
    """``K`` of a ``model.K=V`` override, else None."""
    k = override.split("=", 1)[0].strip()
    return k[len("model.") :] if k.startswith("model.") else None


def _applies(override: str, model_name: str) -> bool:
    """Whether ``override`` reaches model ``model_name``: ``model.K=V`` only where its config has ``K``."""
    from jaxglove.nn.registry import model_config_class

    k = _model_key(override)
    return k is None or k in model_config_class(model_name).__dataclass_fields__


def _overrides(paper: str, key: str, quick: bool, extra: Sequence[str], model_name: str) -> list[str]:
    out: list[str] = []
    if quick:
        out += QUICK[paper].get("*", []) + QUICK[paper].get(key, [])
    return out + [o for o in extra if _applies(o, model_name)]


def _check_model_overrides(extra: Sequence[str], model_names: Sequence[str]) -> None:
    """A ``model.K`` override that no selected model has is a typo: say so (not silently dropped)."""
    for o in extra:
        if not any(_applies(o, m) for m in model_names):
            raise JaxgloveError(f"--set {o}: no model among {', '.join(model_names)} has config key '{_model_key(o)}'")


def _sub(d: dict, keys: Sequence[str]) -> dict:
    return {k: d.get(k) for k in keys}


def _time_per_estimate(run, n: int = 200) -> float:
    """Mean wall time (s) of one jitted single-window estimate on this machine."""
    import jax
    import jax.numpy as jnp

    model, params, _, _ = run
    t = int(getattr(model.config, "window", 1) or 1)
    f = len(run.config.inputs)
    fn = jax.jit(model.predict)
    x = jnp.zeros((t, f), jnp.float32)
    fn(params, x).block_until_ready()
    t0 = time.perf_counter()
    for _ in range(n):
        fn(params, x).block_until_ready()
    return (time.perf_counter() - t0) / n


def _seed_list(flag: str, seeds: Sequence[int]) -> list[int]:
    """The seeds as a list of distinct integers >= 0, else a one-line error naming ``flag``."""
    out = list(seeds)
    if not out:
        raise JaxgloveError(f"{flag}: give at least one seed")
    bad = [s for s in out if not isinstance(s, int) or isinstance(s, bool) or s < 0]
    if bad:
        raise JaxgloveError(f"{flag}: seeds are integers >= 0, got {bad[0]!r}")
    if len(set(out)) != len(out):
        raise JaxgloveError(f"{flag}: seed {next(s for s in out if out.count(s) > 1)} is given twice")
    return out


def reproduce(
    paper: str,
    out: str | Path,
    *,
    quick: bool = False,
    data: str | Path | None = None,
    models: Sequence[str] | None = None,
    overrides: Sequence[str] = (),
    seed: int = 0,
    seeds: Sequence[int] | None = None,
    model_seeds: Sequence[int] | None = None,
    t_study: bool = True,
    config_dir: str | Path | None = None,
    progress_fn: Callable[[str, dict], None] | None = None,
) -> dict:
    """Reproduces one paper's results on jaxglove's simulated plant (impure host driver).

    With several protocol seeds each one's complete output goes to ``out/seed<S>/`` (data, runs,
    results, tables, figures) and ``out`` gets the results over the seeds (`jaxglove.train.seeds`);
    with one, ``out`` is that seed's directory. Model seeds other than a config's own ``seed`` train
    into ``runs/<model>_seed<M>`` beside ``runs/<model>``.

    Args:
      paper: ``sata``, ``bt`` or ``sgpn``.
      out: output directory.
      quick: the CPU-sized version (see `QUICK`).
      data: a dataset directory to use instead of simulating the protocol (one protocol seed only).
      models: results keys to run (default: all of the paper's models).
      overrides: extra ``--set`` overrides applied to every model's config (after quick's).
      seed: protocol seed when simulating (when ``seeds`` is not given).
      seeds: protocol seeds: one simulated dataset each.
      model_seeds: the training ``seed`` of every model, one run per value (default: the configs').
      t_study: run the SATA T = 20/40/60 study (on the first protocol seed and model seed).
      config_dir: where ``<model>.toml`` live (default: the repository's ``configs/``).
      progress_fn: called as ``progress_fn(stage, info)`` (``stage`` ``"model"``, ``"epoch"``...).

    Returns:
      The ``results.json`` dict (`jaxglove.train.seeds` describes the seed keys).

    Raises:
      JaxgloveError: unknown paper or model, a bad override or seed list, ``data`` with several
        protocol seeds, ``model_seeds`` with a ``seed=`` override.
    """
    if paper not in PAPERS:
        raise JaxgloveError(f"unknown paper '{paper}' (choose from {', '.join(PAPERS)})")
    spec = PAPERS[paper]
    out = Path(out)
    config_dir = Path(config_dir) if config_dir else CONFIG_DIR
    progress = progress_fn or (lambda stage, info: None)
    protocol_seeds = _seed_list("--seeds", seeds) if seeds is not None else [seed]
    mseeds = _seed_list("--model-seeds", model_seeds) if model_seeds is not None else None
    if data is not None and len(protocol_seeds) > 1:
        raise JaxgloveError("--data is one dataset: several --seeds need the protocol simulated, one dataset each")
    if mseeds is not None and any(o.split("=", 1)[0].strip() == "seed" for o in overrides):
        raise JaxgloveError("--model-seeds and --set seed=... both set the model seed: give one of them")
    if models is not None:
        unknown = sorted(set(models) - {k for k, _ in spec["models"]})
        if unknown:
            raise JaxgloveError(
                f"unknown model '{unknown[0]}' for {paper} (choose from {', '.join(k for k, _ in spec['models'])})"
            )
    selected = [(k, c) for k, c in spec["models"] if models is None or k in models]
    names = {k: read_toml(config_dir / f"{c}.toml").get("model", {}).get("name", k) for k, c in selected}
    _check_model_overrides(overrides, list(names.values()))

    t_all = time.perf_counter()
    per = []
    for i, p in enumerate(protocol_seeds):
        pdir = out if len(protocol_seeds) == 1 else out / f"seed{p}"
        progress("seed", {"seed": p, "index": i, "of": len(protocol_seeds)})
        per.append(
            _reproduce_seed(
                paper,
                pdir,
                selected=selected,
                names=names,
                quick=quick,
                data=data,
                overrides=overrides,
                seed=p,
                model_seeds=mseeds,
                t_study=t_study and i == 0,
                config_dir=config_dir,
                progress=progress,
            )
        )
    if len(per) == 1:
        return per[0]
    results = combine_protocol_seeds(per, lambda r: _orderings(paper, r))
    results["wall_time_s"]["total_s"] = round(time.perf_counter() - t_all, 2)
    _write(results, out)
    try:
        seeds_figure(results, out)
    except Exception as err:  # noqa: BLE001 - a plotting failure must not lose the results
        results["figures_error"] = f"{type(err).__name__}: {err}"
        _write(results, out)
    return results


def _write(results: dict, out: Path) -> None:
    (out / "results.json").write_text(json.dumps(results, indent=1) + "\n")
    (out / "tables.md").write_text(tables_markdown(results))


def _reproduce_seed(
    paper: str,
    out: Path,
    *,
    selected: list[tuple[str, str]],
    names: dict[str, str],
    quick: bool,
    data: str | Path | None,
    overrides: Sequence[str],
    seed: int,
    model_seeds: Sequence[int] | None,
    t_study: bool,
    config_dir: Path,
    progress: Callable[[str, dict], None],
) -> dict:
    """One protocol seed: data, every model for every model seed, results, tables and figures in ``out``."""
    from jaxglove.data import load, save

    out.mkdir(parents=True, exist_ok=True)
    t_all = time.perf_counter()
    t0 = time.perf_counter()
    if data is not None:
        ds = load(data)
        data_dir = Path(data)
    elif (out / "data" / "dataset.json").exists():
        ds = load(out / "data")
        data_dir = out / "data"
    else:
        from jaxglove.data.protocols import get_protocol

        progress("simulate", {"protocol": paper, "seed": seed})
        ds = get_protocol(paper).simulate(seed=seed, quick=quick, progress=False)
        data_dir = save(ds, out / "data", overwrite=True)
    if ds.protocol != paper:
        raise JaxgloveError(f"{data_dir}: a '{ds.protocol}' dataset, not '{paper}'")
    data_s = time.perf_counter() - t0

    runs_results, first = {}, None
    for m in model_seeds if model_seeds is not None else [None]:
        wall = {"data_s": data_s} if first is None else {}
        res, evals, runs = _run_models(
            paper, ds, data_dir, out, selected, names, quick, overrides, m, config_dir, progress, wall
        )
        if first is None:
            first = (res, evals, runs)
            if paper == "sata" and t_study and "sata_lstm" in names:
                res["t_study"] = _t_study(ds, out, config_dir, quick, overrides, progress, wall, m)
        res["wall_time_s"] = {k: round(v, 2) for k, v in wall.items()}
        runs_results[res["configs"][selected[0][0]]["seed"] if m is None else m] = res
    results = combine_model_seeds(runs_results, seed, lambda r: _orderings(paper, r))
    if len(runs_results) > 1:
        results["wall_time_s"] = {
            (k if i == 0 else f"seed{m}_{k}"): v
            for i, (m, r) in enumerate(runs_results.items())
            for k, v in r["wall_time_s"].items()
        }
    results["wall_time_s"]["total_s"] = round(time.perf_counter() - t_all, 2)
    _write(results, out)
    try:
        figures(paper, results, first[1], ds, first[2], out)
        seeds_figure(results, out)
    except Exception as err:  # noqa: BLE001 - a plotting failure must not lose the results
        results["figures_error"] = f"{type(err).__name__}: {err}"
        (out / "results.json").write_text(json.dumps(results, indent=1) + "\n")
    return results


def _run_models(
    paper: str,
    ds: Dataset,
    data_dir: Path,
    out: Path,
    selected: list[tuple[str, str]],
    names: dict[str, str],
    quick: bool,
    overrides: Sequence[str],
    model_seed: int | None,
    config_dir: Path,
    progress: Callable[[str, dict], None],
    wall: dict[str, float],
) -> tuple[dict, dict, dict]:
    """Trains (or reuses) and evaluates every selected model with one model seed: ``(results, evals, runs)``."""
    from jaxglove.train import evaluate, load_run, train
    from jaxglove.train.config import load_config, to_dict

    splits = [s for s in PAPERS[paper]["splits"] if len(ds.trial_indices(s))]
    results: dict[str, Any] = {
        "paper": paper,
        "quick": quick,
        "data": str(data_dir),
        "num_trials": {s: int(len(ds.trial_indices(s))) for s in sorted({t.split for t in ds.trials})},
        "quick_changes": {k: v for k, v in QUICK[paper].items()} if quick else {},
        "models": {},
        "configs": {},
    }
    evals: dict[str, dict[str, dict]] = {}
    runs = {}
    for key, cfg_name in selected:
        t0 = time.perf_counter()
        extra = _overrides(paper, key, quick, overrides, names[key])
        own_seed = load_config(config_dir / f"{cfg_name}.toml", extra).seed
        seed_set = [] if model_seed is None else [f"seed={model_seed}"]
        cfg = load_config(config_dir / f"{cfg_name}.toml", extra + seed_set)
        run_dir = out / "runs" / (key if cfg.seed == own_seed else f"{key}_seed{cfg.seed}")
        progress("model", {"model": key, "epochs": cfg.epochs, "model_seed": cfg.seed})
        if not _complete(run_dir, cfg.epochs):
            opts = {k: v for k, v in to_dict(cfg).items() if k not in ("model", "epochs", "protocol")}
            train(
                ds,
                model=cfg.model,
                epochs=cfg.epochs,
                protocol=cfg.protocol,
                run_dir=run_dir,
                resume=run_dir.exists(),
                progress_fn=lambda e, rec, k=key: progress("epoch", {"model": k, **rec}),
                **opts,
            )
        wall[f"train_{key}_s"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        run = load_run(run_dir)
        runs[key] = run
        k_ext = QUICK_EXTREMES_K if quick else EXTREMES_K
        evals[key] = {s: evaluate(run, ds, s, extremes_k=k_ext) for s in splits}
        wall[f"eval_{key}_s"] = time.perf_counter() - t0
        test = evals[key]["test"]
        results["models"][key] = {
            **_sub(test, ("rmse", "mae", "mape", "unit", "n_windows")),
            "epochs": cfg.epochs,
            "train_time_s": round(wall[f"train_{key}_s"], 2),
        }
        results["configs"][key] = to_dict(cfg)
        progress("done", {"model": key, "rmse": test["rmse"]})
    extra_fn = {"sata": _sata_extras, "bt": _bt_extras, "sgpn": _sgpn_extras}[paper]
    extra_fn(results, evals, ds, quick=quick)
    return results, evals, runs


def _complete(run_dir: Path, epochs: int) -> bool:
    path = run_dir / "metrics.jsonl"
    if not path.exists():
        return False
    lines = [l for l in path.read_text().splitlines() if l.strip()]
    if not lines:
        return False
    try:
        last = json.loads(lines[-1])
    except json.JSONDecodeError:
        return False
    return bool(last.get("fit_windows")) or last.get("epoch") == epochs - 1


def _metrics3(ev: dict) -> dict:
    return _sub(ev, ("rmse", "mae", "mape"))


def _rigid_objects(ds: Dataset) -> set[str]:
    rigid = {t.object for t in ds.trials if t.meta.get("rigid")}
    for name, info in (ds.meta.get("objects") or {}).items():
        if isinstance(info, dict) and info.get("rigid"):
            rigid.add(name)
    return rigid


def _pooled_rmse(per_object: dict, keep) -> float | None:
    num = sum(v["n"] * v["rmse"] ** 2 for o, v in per_object.items() if keep(o) and v.get("rmse") is not None)
    den = sum(v["n"] for o, v in per_object.items() if keep(o) and v.get("rmse") is not None)
    return math.sqrt(num / den) if den else None


def stiffness_summary(st: dict, rigid: set[str]) -> dict:
    """`evaluate`'s ``stiffness`` block plus ``worst_deformable``, the worst deformable object.

    ``worst_deformable[w]`` for ``w`` in ``all``, ``in_contact``: the largest per-object ``mae_pct`` and
    ``rmse_pct`` over the objects not in ``rigid``, and which objects (``mae_pct_object``...). The
    SATA paper's "within 7.1 %" (Sec. IV-B) is such a largest ``rmse_pct`` (67.368 N/m at 950 N/m).
    """
    worst = {}
    for w in ("all", "in_contact"):
        per = {o: v for o, v in st[w]["per_object"].items() if o not in rigid}
        worst[w] = {}
        for key in ("mae_pct", "rmse_pct"):
            vals = {o: v[key] for o, v in per.items() if v[key] is not None}
            o = max(vals, key=vals.get) if vals else None
            worst[w][key] = vals.get(o)
            worst[w][f"{key}_object"] = o
    return {**st, "worst_deformable": worst}


def _sata_extras(results: dict, evals: dict, ds: Dataset, quick: bool) -> None:
    rigid = _rigid_objects(ds)
    if rigid:
        results["rigid_objects"] = sorted(rigid)
        for k, e in evals.items():
            results["models"][k]["rmse_deformable"] = _pooled_rmse(e["test"]["per_object"], lambda o: o not in rigid)
    results["per_object"] = {k: {o: v["rmse"] for o, v in e["test"]["per_object"].items()} for k, e in evals.items()}
    results["stiffness"] = {
        k: stiffness_summary(e["test"]["stiffness"], rigid) for k, e in evals.items() if "stiffness" in e["test"]
    }
    results["repeat"] = {k: _metrics3(e["repeat"]) for k, e in evals.items() if "repeat" in e}
    results["daily"] = {
        k: {o: v["rmse"] for o, v in e["daily"]["per_object"].items()} for k, e in evals.items() if "daily" in e
    }
    results["worst_trials"] = {k: e["test"]["worst_trials"] for k, e in evals.items()}


def _bt_extras(results: dict, evals: dict, ds: Dataset, quick: bool) -> None:
    results["per_size"] = {k: {o: v["rmse"] for o, v in e["test"]["per_object"].items()} for k, e in evals.items()}
    results["per_angle_range"] = {k: e["test"].get("per_angle_range", []) for k, e in evals.items()}
    results["per_force_range"] = {k: e["test"]["per_force_range"] for k, e in evals.items()}
    results["bending_change"] = {k: e["test"].get("bending_change") for k, e in evals.items()}
    if quick:
        results["bending_change_note"] = f"quick mode: {QUICK_EXTREMES_K} windows instead of the paper's {EXTREMES_K}"
    results["dynamic"] = {k: _metrics3(e["dynamic"]) for k, e in evals.items() if "dynamic" in e}
    results["repeat"] = {
        k: {**_metrics3(e["repeat"]), "std": e["repeat"].get("abs_error_std")}
        for k, e in evals.items()
        if "repeat" in e
    }
    results["worst_trials"] = {k: e["test"]["worst_trials"] for k, e in evals.items()}


def _sgpn_extras(results: dict, evals: dict, ds: Dataset, quick: bool) -> None:
    e = evals.get("sgpn")
    if e:
        results["table2"] = e["test"].get("fingertips", {})
        results["table2_unit"] = e["test"].get("fingertip_unit")


def _t_study(ds, out: Path, config_dir: Path, quick: bool, overrides, progress, wall, model_seed=None) -> dict:
    """SATA IV-C: SATA-LSTM at T = 20, 40, 60 (T = 40 reuses the main run): RMSE and time per estimate."""
    from jaxglove.train import evaluate, load_run, train
    from jaxglove.train.config import load_config, to_dict

    study = {}
    for t in T_STUDY:
        t0 = time.perf_counter()
        extra = _overrides("sata", "sata_lstm", quick, overrides, "sata_lstm")
        if quick:  # a smaller study: all three T trained alike, with fewer epochs and windows
            extra = extra + QUICK["sata"]["t_study"]
        extra = extra + [f"model.window={t}"]
        own_seed = load_config(config_dir / "sata_lstm.toml", extra).seed
        cfg = load_config(config_dir / "sata_lstm.toml", extra + ([] if model_seed is None else [f"seed={model_seed}"]))
        # Full mode: T = 40 is the main SATA-LSTM run (the same config); the others are trained alike.
        name = "sata_lstm" if t == 40 and not quick else f"sata_lstm_T{t}"
        run_dir = out / "runs" / (name if cfg.seed == own_seed else f"{name}_seed{cfg.seed}")
        progress("model", {"model": f"sata_lstm T={t}", "epochs": cfg.epochs})
        if not _complete(run_dir, cfg.epochs):
            opts = {k: v for k, v in to_dict(cfg).items() if k not in ("model", "epochs", "protocol")}
            train(
                ds,
                model=cfg.model,
                epochs=cfg.epochs,
                protocol=cfg.protocol,
                run_dir=run_dir,
                resume=run_dir.exists(),
                progress_fn=lambda e, rec, t=t: progress("epoch", {"model": f"T={t}", **rec}),
                **opts,
            )
        run = load_run(run_dir)
        ev = evaluate(run, ds, "test")
        study[str(t)] = {
            "rmse": ev["rmse"],
            "mae": ev["mae"],
            "time_per_estimate_s": _time_per_estimate(run),
            "epochs": cfg.epochs,
            "run": str(run_dir.relative_to(out)),
        }
        wall[f"t_study_T{t}_s"] = time.perf_counter() - t0
        if t != 40 or quick:
            progress("t_done", {"T": t})
    return study


_SATA_CLAIMS = ("sata_lstm < lstm", "lstm_stiffness < lstm", "lstm < lr", "sata_lstm < lstm_stiffness")
# Not a claim of the paper: how much the true stiffness value helps the same LSTM (the paper's
# LSTM -> LSTM+Stiffness, with an estimated stiffness, is 21 %).
_SATA_DIAGNOSTICS = ("lstm_oracle < lstm",)


def _claims(paper: str, results: dict, diagnostic: bool = False) -> list[tuple[str, str, str, str, bool]]:
    """The paper's orderings (or diagnostics) as ``(claim, model a, model b, RMSE key, a <= b suffices)``."""
    if paper == "sata":
        claims = _SATA_DIAGNOSTICS if diagnostic else _SATA_CLAIMS
        out = [(c, *c.split(" < "), "rmse", False) for c in claims]
        if any("rmse_deformable" in v for v in results["models"].values()):
            out += [(f"{c} (deformable objects only)", *c.split(" < "), "rmse_deformable", False) for c in claims]
        return out
    if paper == "bt" and not diagnostic:
        return [
            ("bt_lstm <= lstm_boa", "bt_lstm", "lstm_boa", "rmse", True),
            ("bt_lstm < lstm", "bt_lstm", "lstm", "rmse", False),
            ("lstm_boa < lstm", "lstm_boa", "lstm", "rmse", False),
        ]
    return []


def _orderings(paper: str, results: dict) -> dict[str, tuple[dict, dict]]:
    """``{"orderings" | "diagnostics": ({claim: holds}, {claim: 100 (RMSE_a - RMSE_b) / RMSE_b})}``.

    None where a model is missing; a group without claims is left out.
    """
    groups = {}
    for group, diagnostic in (("orderings", False), ("diagnostics", True)):
        holds, margins = {}, {}
        for claim, a, b, key, le in _claims(paper, results, diagnostic):
            ra, rb = (results["models"].get(k, {}).get(key) for k in (a, b))
            if ra is None or rb is None:
                holds[claim] = margins[claim] = None
                continue
            holds[claim] = bool(ra <= rb) if le else bool(ra < rb)
            margins[claim] = 100.0 * (ra - rb) / rb
        if holds or not diagnostic:
            groups[group] = (holds, margins)
    return groups


# ----------------------------------------------------------------------------------------------------
# Tables


class _Spread(float):
    """A mean that carries its spread over seeds (a `metrics.summary`), for the table cells."""

    def __new__(cls, mean: float, summary: dict):
        obj = super().__new__(cls, mean)
        obj.summary = summary
        return obj


def _with_spread(mean: Any, spread: Any) -> Any:
    """The tree ``mean`` with each number that varies over the seeds as a `_Spread`."""
    if isinstance(mean, dict) and isinstance(spread, dict) and not is_summary(spread):
        return {k: _with_spread(v, spread.get(k)) for k, v in mean.items()}
    if isinstance(mean, list) and isinstance(spread, list):
        return [_with_spread(a, b) for a, b in zip(mean, spread)]
    if isinstance(mean, (int, float)) and is_summary(spread) and spread["n"] > 1 and spread["min"] != spread["max"]:
        return _Spread(mean, spread)
    return mean


def _n(v, nd=3) -> str:
    """A table cell: the value, or for a `_Spread` ``mean ± std [min, max]``."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    if isinstance(v, _Spread):
        s = v.summary
        return f"{float(v):.{nd}f} ± {s['std']:.{nd}f} [{s['min']:.{nd}f}, {s['max']:.{nd}f}]"
    return f"{v:.{nd}f}"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join("---" for _ in header) + " |"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines) + "\n"


def tables_markdown(results: dict) -> str:
    """The paper's tables from a ``results.json`` dict, as Markdown.

    Over several seeds every cell is ``mean ± std [min, max]`` over the seeds that ``spread_over``
    names (a number equal on every seed is printed alone).
    """
    spread = results.get("spread") or {}
    results = {**results, **{k: _with_spread(v, spread.get(k)) for k, v in results.items() if k in spread}}
    paper = results["paper"]
    labels = PAPERS[paper]["labels"]
    mode = "quick mode (CPU-sized; see quick_changes in results.json)" if results["quick"] else "full protocol"
    parts = [f"# {paper.upper()} reproduction on jaxglove's simulated plant ({mode})\n"]
    seeds = results.get("seeds") or {"protocol": [], "model": []}
    several = len(seeds["protocol"]) > 1 or len(seeds["model"]) > 1
    if several:
        parts.append(
            f"Protocol seeds {', '.join(map(str, seeds['protocol']))}; model seeds "
            f"{', '.join(map(str, seeds['model']))}. Cells: mean ± std [min, max] over the "
            f"{results.get('spread_over')}"
            + (" of each protocol seed's mean over the model seeds" if len(seeds["protocol"]) > 1 else "")
            + " (std: sample std).\n"
        )
    models = results["models"]
    unit = next((v.get("unit") for v in models.values()), "")
    if paper in ("sata", "bt"):
        parts.append("## Fingertip force estimation, test split (SATA Table III / BT Table I)\n")
        extra = any("rmse_deformable" in v for v in models.values())
        head = ["model", f"RMSE ({unit})", f"MAE ({unit})", "MAPE (%)"]
        if extra:
            head.append(f"RMSE without rigid {', '.join(results.get('rigid_objects', []))} ({unit})")
        parts.append(
            _table(
                head,
                [
                    [
                        labels.get(k, k),
                        _n(v["rmse"]),
                        _n(v["mae"]),
                        _n(v["mape"], 1),
                        *([_n(v.get("rmse_deformable"))] if extra else []),
                    ]
                    for k, v in models.items()
                ],
            )
        )
    if paper == "sata":
        objs = sorted({o for d in results["per_object"].values() for o in d})
        parts.append("\n## RMSE (N) per object (Table IV)\n")
        parts.append(
            _table(
                ["model", *objs],
                [[labels.get(k, k), *(_n(d.get(o), 2) for o in objs)] for k, d in results["per_object"].items()],
            )
        )
        if results.get("stiffness"):
            parts.append(_stiffness_tables(results["stiffness"], labels))
        if results.get("repeat"):
            parts.append("\n## Repeatability: re-assembled system (Table V)\n")
            parts.append(
                _table(
                    ["model", "RMSE (N)", "MAE (N)", "MAPE (%)"],
                    [
                        [labels.get(k, k), _n(v["rmse"]), _n(v["mae"]), _n(v["mape"], 1)]
                        for k, v in results["repeat"].items()
                    ],
                )
            )
        if results.get("daily"):
            dobjs = sorted({o for d in results["daily"].values() for o in d})
            parts.append("\n## Untrained daily objects, RMSE (N) (Section IV-E)\n")
            parts.append(
                _table(
                    ["model", *dobjs],
                    [[labels.get(k, k), *(_n(d.get(o)) for o in dobjs)] for k, d in results["daily"].items()],
                )
            )
        if results.get("t_study"):
            which = f" (protocol seed {seeds['protocol'][0]}, model seed {seeds['model'][0]})" if several else ""
            parts.append(f"\n## Sequence length T (Section IV-C), SATA-LSTM{which}\n")
            parts.append(
                _table(
                    ["T", "RMSE (N)", "MAE (N)", "time per estimate (ms, this CPU)", "epochs"],
                    [
                        [t, _n(v["rmse"]), _n(v["mae"]), _n(1e3 * v["time_per_estimate_s"], 3), str(v["epochs"])]
                        for t, v in results["t_study"].items()
                    ],
                )
            )
    if paper == "bt":
        sizes = sorted({o for d in results["per_size"].values() for o in d})
        parts.append("\n## RMSE (N) per object size (Fig. 6(a))\n")
        parts.append(
            _table(
                ["model", *sizes],
                [[labels.get(k, k), *(_n(d.get(o), 2) for o in sizes)] for k, d in results["per_size"].items()],
            )
        )
        for key, title, fmt in (
            ("per_angle_range", "RMSE (N) per flexion sheath bending range at t = T, degrees (Fig. 6(b))", "{:g}"),
            ("per_force_range", "RMSE (N) per true force range, N (Fig. 6(c))", "{:g}"),
        ):
            bins = next((b for b in results[key].values() if b), [])
            cols = [f"[{fmt.format(b['lo'] or 0)}, {'inf' if b['hi'] is None else fmt.format(b['hi'])})" for b in bins]
            keep = [
                i for i in range(len(bins)) if any(results[key][k][i]["n"] for k in results[key] if results[key][k])
            ]
            parts.append(f"\n## {title}\n")
            parts.append(
                _table(
                    ["model", *(cols[i] for i in keep)],
                    [[labels.get(k, k), *(_n(b[i]["rmse"], 2) for i in keep)] for k, b in results[key].items() if b],
                )
            )
            parts.append("windows per bin: " + ", ".join(f"{cols[i]} {bins[i]['n']}" for i in keep) + "\n")
        bc = {k: v for k, v in results["bending_change"].items() if v}
        if bc:
            k0 = next(iter(bc.values()))["k"]
            parts.append(f"\n## {k0} windows with the smallest / largest cumulative bending change (Section IV-E)\n")
            if results.get("bending_change_note"):
                parts.append(results["bending_change_note"] + "\n\n")
            parts.append(
                _table(
                    ["model", "RMSE smallest (N)", "RMSE largest (N)"],
                    [[labels.get(k, k), _n(v["smallest"]), _n(v["largest"])] for k, v in bc.items()],
                )
            )
        if results.get("dynamic"):
            parts.append("\n## Continuously changing bending (dynamic split, Section IV-E)\n")
            parts.append(
                _table(
                    ["model", "RMSE (N)", "MAE (N)", "MAPE (%)"],
                    [
                        [labels.get(k, k), _n(v["rmse"]), _n(v["mae"]), _n(v["mape"], 1)]
                        for k, v in results["dynamic"].items()
                    ],
                )
            )
        if results.get("repeat"):
            parts.append("\n## Repeatability (Table II)\n")
            parts.append(
                _table(
                    ["model", "MAE (N)", "STDV (N)", "RMSE (N)"],
                    [
                        [labels.get(k, k), _n(v["mae"]), _n(v.get("std")), _n(v["rmse"])]
                        for k, v in results["repeat"].items()
                    ],
                )
            )
    if paper == "sgpn":
        parts.append("## SGPN position estimation, test split (all 78 channels)\n")
        parts.append(
            _table(
                ["model", f"RMSE ({unit})", f"MAE ({unit})"],
                [[labels.get(k, k), _n(v["rmse"], 5), _n(v["mae"], 5)] for k, v in models.items()],
            )
        )
        t2 = results.get("table2") or {}
        if t2:
            u = results.get("table2_unit") or ""
            fingers = list(t2)
            parts.append(f"\n## Fingertip position estimation (Table 2), {u}\n")
            rows = [
                ["Max error"] + [_n(t2[f]["max_error"], 2) for f in fingers],
                ["RMSE"] + [_n(t2[f]["rmse"], 2) for f in fingers],
                ["Euclidean distance"] + [_n(t2[f]["distance"], 2) for f in fingers],
                ["NRMSE (%)"] + [_n(t2[f]["nrmse"], 2) for f in fingers],
            ]
            parts.append(_table(["test error", *(f.capitalize() for f in fingers)], rows))
    for group, title in (
        ("orderings", "Orderings of the paper"),
        (
            "diagnostics",
            "Stiffness value (diagnostic: the LSTM given the true stiffness as an input, not a paper model)",
        ),
    ):
        if results.get(group):
            parts.append(f"\n## {title}\n")
            parts.append(_orderings_table(results, group, several))
    if several:
        parts.append(_seeds_table(results, labels))
    w = results.get("wall_time_s", {})
    parts.append("\n## Wall time (s)\n")
    parts.append(_table(["stage", "s"], [[k, _n(v, 1)] for k, v in w.items()]))
    return "\n".join(parts)


def _stiffness_tables(stiffness: dict, labels: dict) -> str:
    """Section IV-B: stiffness errors on all and on the in-contact test windows, pooled and per object."""
    first = next(iter(stiffness.values()))
    thr = first.get("contact_force_n")
    objs = sorted({o for d in stiffness.values() for o in d["all"]["per_object"]})
    parts = [
        "\n## Stiffness estimation, test split (Section IV-B)\n\n",
        f"In contact: windows whose force target at the last sample is above {thr:g} N; a window before "
        "contact cannot know the object. The paper's \"within 7.1 %\" is its worst object's RMSE in % of "
        "that object's stiffness (docs/train.md).\n\n",
    ]
    rows = []
    for k, d in stiffness.items():
        a, c, w = d["all"], d["in_contact"], d.get("worst_deformable", {})
        rows.append(
            [
                labels.get(k, k),
                _n(a["mae"], 1),
                _n(c["mae"], 1),
                _n(a["mae_pct"], 1),
                _n(c["mae_pct"], 1),
                _n(c["rmse_pct"], 1),
                _n(w.get("in_contact", {}).get("mae_pct"), 1),
                _n(w.get("in_contact", {}).get("rmse_pct"), 1),
                f"{_n(c['n'], 0)} of {_n(a['n'], 0)}",
            ]
        )
    parts.append(
        _table(
            [
                "model",
                "MAE all (N/m)",
                "MAE in contact (N/m)",
                "MAE all (%)",
                "MAE in contact (%)",
                "RMSE in contact (%)",
                "worst deformable object, MAE in contact (%)",
                "worst deformable object, RMSE in contact (%)",
                "windows in contact",
            ],
            rows,
        )
    )
    for w, key, what in (
        ("in_contact", "mae_pct", "MAE in % of the object's stiffness, in-contact windows"),
        ("in_contact", "rmse_pct", "RMSE in % of the object's stiffness, in-contact windows"),
        ("all", "mae_pct", "MAE in % of the object's stiffness, all windows"),
    ):
        parts.append(f"\n{what}\n\n")
        parts.append(
            _table(
                ["model", *objs],
                [
                    [labels.get(k, k), *(_n(d[w]["per_object"].get(o, {}).get(key), 1) for o in objs)]
                    for k, d in stiffness.items()
                ],
            )
        )
    return "".join(parts)


def _orderings_table(results: dict, group: str, several: bool) -> str:
    """One seed: claim, holds, margin. Several: held on k of n, margins per seed, the model-seed spread."""
    holds = results[group]
    margins = results.get("ordering_margins_pct" if group == "orderings" else "diagnostic_margins_pct", {})
    yes = lambda v: "-" if v is None else ("yes" if v else "NO")
    if not several:
        return _table(
            ["claim", "holds", "RMSE a vs b (%)"], [[k, yes(v), _n(margins.get(k), 1)] for k, v in holds.items()]
        )
    rows = []
    per = results.get("ordering_seeds", {})
    for claim, h in holds.items():
        o = per.get(claim, {})
        seeds = list(o.get("margins_pct", {}))
        rows.append(
            [
                claim,
                f"{o['held']} of {o['n']}" if o.get("n") else "-",
                " / ".join(_n(o["margins_pct"][p], 1) for p in seeds),
                " / ".join(_n(o["model_seed_spread_pct"][p], 1) for p in seeds),
                " / ".join(yes(o["beyond_spread"][p]) for p in seeds),
                f"{o['held_runs']} of {o['n_runs']}" if o.get("n_runs") else "-",
                _n(margins.get(claim), 1),
                yes(h),
            ]
        )
    return (
        _table(
            [
                "claim",
                "held on (protocol seeds)",
                "margin per seed (%)",
                "model-seed spread of the margin (%)",
                "held by more than that spread",
                "held on (runs)",
                "margin of the means (%)",
                "holds on the means",
            ],
            rows,
        )
        + "\nMargins: 100 (RMSE_a - RMSE_b) / RMSE_b of each protocol seed's model-seed means, in seed order; "
        "spread: the sample std over the model seeds of the same margin (a and b of one model seed); "
        "runs: every protocol seed x model seed.\n"
    )


def _seeds_table(results: dict, labels: dict) -> str:
    """Test RMSE per protocol seed: each seed's model-seed mean ± std [min, max]."""
    per = results.get("per_seed", {})
    seeds = list(per)
    unit = next((v.get("unit") for v in results["models"].values()), "")
    nd = 5 if unit == "m" else 3
    rows = []
    for k in results["models"]:
        cells = []
        for p in seeds:
            s = per[p]["model_seed_spread"].get(k) or {}
            cells.append(_n(_Spread(s["mean"], s) if s.get("n", 0) > 1 else s.get("mean"), nd))
        rows.append([labels.get(k, k), *cells, _n(results["models"][k].get("rmse"), nd)])
    return f"\n## Test RMSE ({unit}) per protocol seed (mean ± std [min, max] over the model seeds)\n\n" + _table(
        ["model", *(f"seed {p}" for p in seeds), "mean over the seeds"], rows
    )


# ----------------------------------------------------------------------------------------------------
# Figures


def figures(paper: str, results: dict, evals: dict, ds: Dataset, runs: dict, out: Path) -> list[Path]:
    """Writes the paper's figures as PNG into ``out``; returns their paths."""
    from jaxglove.train import predict

    plt = pyplot()

    labels = PAPERS[paper]["labels"]
    written = []

    def save(fig, name):
        written.append(save_png(fig, out / name))

    test_ids = ds.trial_indices("test")
    if paper in ("sata", "bt"):
        # estimation traces: one test trial per object for up to 4 objects (SATA Fig. 5, BT Fig. 5)
        trace_models = [
            k
            for k in (("lstm", "lstm_stiffness", "sata_lstm") if paper == "sata" else ("lstm", "lstm_boa", "bt_lstm"))
            if k in runs
        ]
        if not trace_models:
            trace_models = list(runs)[:3]
        objs = []
        for i in test_ids:
            o = ds.trials[i].object
            if o not in [ds.trials[j].object for j in objs]:
                objs.append(int(i))
        if len(objs) > 4:
            objs = [objs[int(round(j))] for j in np.linspace(0, len(objs) - 1, 4)]
        if objs and trace_models:
            fig, axes = plt.subplots(len(objs), 1, figsize=(8, 2.2 * len(objs)), squeeze=False)
            for ax, i in zip(axes[:, 0], objs):
                sl = ds.trial_slice(i)
                t = ds.time[sl]
                ax.plot(t, ds.channel("force")[sl], "k", lw=2, label="ground truth")
                for k in trace_models:
                    p = predict(runs[k], ds, [i])
                    ax.plot(ds.time[p.ends], p.y_pred[:, 0], lw=1, label=labels.get(k, k))
                ax.set_title(f"{ds.trials[i].object} (trial {i})", fontsize=9)
                ax.set_ylabel("force (N)")
            axes[-1, 0].set_xlabel("time (s)")
            axes[0, 0].legend(fontsize=7, ncol=4)
            save(fig, "fig_traces.png")
        # per-object RMSE bars
        key = "per_object" if paper == "sata" else "per_size"
        per = results.get(key, {})
        if per:
            objs_ = sorted({o for d in per.values() for o in d})
            fig, ax = plt.subplots(figsize=(max(6, len(objs_) * 1.1), 3.2))
            w = 0.8 / max(len(per), 1)
            for j, (k, d) in enumerate(per.items()):
                ax.bar(np.arange(len(objs_)) + j * w, [d.get(o) or 0 for o in objs_], w, label=labels.get(k, k))
            ax.set_xticks(np.arange(len(objs_)) + 0.4 - w / 2, objs_)
            ax.set_ylabel("RMSE (N)")
            ax.legend(fontsize=7, ncol=3)
            save(fig, f"fig_{key}_rmse.png")
        # hysteresis: flexion tension vs fingertip force, from the data
        if "flex_tension" in ds.input_names:
            fig, ax = plt.subplots(figsize=(5, 4))
            shown = {}
            for i in ds.trial_indices("train"):
                o = ds.trials[i].object
                if o in shown or len(shown) >= 5:
                    continue
                shown[o] = i
                sl = ds.trial_slice(i)
                ax.plot(ds.channel("flex_tension")[sl], ds.channel("force")[sl], lw=1, label=o)
            ax.set_xlabel("flexion tension (N)")
            ax.set_ylabel("fingertip force (N)")
            ax.set_title("tension-force hysteresis (simulated data)", fontsize=9)
            ax.legend(fontsize=7)
            save(fig, "fig_hysteresis.png")
    if paper == "bt":
        fig, axes = plt.subplots(1, 2, figsize=(10, 3.2))
        for ax, key, xl in (
            (axes[0], "per_angle_range", "bending angle at t = T (deg, bin start)"),
            (axes[1], "per_force_range", "true force (N, bin start)"),
        ):
            for k, bins in results[key].items():
                if bins:
                    xs = [b["lo"] or 0 for b in bins if b["n"]]
                    ax.plot(xs, [b["rmse"] for b in bins if b["n"]], "o-", label=labels.get(k, k))
            ax.set_xlabel(xl)
            ax.set_ylabel("RMSE (N)")
            ax.legend(fontsize=7)
        save(fig, "fig_bt_ranges.png")
    if paper == "sgpn" and "sgpn" in runs:
        run = runs["sgpn"]
        p = predict(run, ds, test_ids)
        names = list(p.target_names)
        fig, (ax, ax2) = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
        t = np.arange(len(p.ends)) / ds.rate_hz
        for f in ("thumb", "index", "middle", "ring", "pinky"):
            cols = [names.index(f"{f}_tip_{a}") for a in "xyz"] if f"{f}_tip_x" in names else None
            if cols:
                e = np.linalg.norm(p.y_pred[:, cols] - p.y_true[:, cols], axis=1) * 1000.0
                ax.plot(t, e, lw=1, label=f)
        ax.set_ylabel("fingertip error (mm)")
        ax.legend(fontsize=7, ncol=5)
        for n in ds.input_names:
            ax2.plot(t, ds.channel(n)[p.ends] / 1000.0, lw=1, label=n)
        ax2.set_ylabel("pressure (kPa)")
        ax2.set_xlabel("time over the test split (s)")
        save(fig, "fig_sgpn_error.png")
    return written


def seeds_figure(results: dict, out: Path) -> Path:
    """Writes ``fig_seeds.png``: each model's test RMSE per protocol seed and over the seeds.

    Per protocol seed (colour) the model seeds as dots and their mean with a min-max bar; a black
    line at the mean over the protocol seeds.
    """
    plt = pyplot()
    labels = PAPERS[results["paper"]]["labels"]
    per = results["per_seed"]
    models = list(results["models"])
    fig, ax = plt.subplots(figsize=(max(6.0, 1.3 * len(models)), 3.6))
    w = 0.8 / max(len(per), 1)
    for j, (p, d) in enumerate(per.items()):
        for i, k in enumerate(models):
            vals = [v for v in d["rmse_by_model_seed"].get(k, {}).values() if v is not None]
            if not vals:
                continue
            x = i - 0.4 + w * (j + 0.5)
            mean = float(np.mean(vals))
            ax.scatter([x] * len(vals), vals, s=10, color=f"C{j}", alpha=0.5, lw=0)
            ax.errorbar(
                x,
                mean,
                yerr=[[mean - min(vals)], [max(vals) - mean]],
                fmt="o",
                ms=4,
                color=f"C{j}",
                capsize=2,
                label=f"protocol seed {p}" if i == 0 else None,
            )
    for i, k in enumerate(models):
        r = results["models"][k].get("rmse")
        if r is not None:
            ax.hlines(r, i - 0.42, i + 0.42, colors="k", lw=1)
    ax.set_xticks(range(len(models)), [labels.get(k, k) for k in models], fontsize=7, rotation=15)
    unit = next((v.get("unit") for v in results["models"].values()), "")
    ax.set_ylabel(f"test RMSE ({unit})")
    ms = results["seeds"]["model"]
    ax.set_title(
        f"colour: protocol seed; dots: model seeds {', '.join(map(str, ms))}, their mean and min-max; "
        "black: the mean over the protocol seeds",
        fontsize=8,
    )
    ax.legend(fontsize=7, ncol=min(len(per), 4))
    return save_png(fig, out / "fig_seeds.png")
