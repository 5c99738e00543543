"""Results over seeds: the aggregation and the k-of-n orderings against hand-computed values."""

import math

import pytest

from jaxglove.train.seeds import aggregate, combine_model_seeds, combine_protocol_seeds


def test_aggregate_matches_keys_and_list_elements_by_hand():
    a = {"m": {"rmse": 1.0, "n": 10, "unit": "N", "per": [{"lo": 0, "r": 2.0}]}, "only_a": 5.0}
    b = {"m": {"rmse": 3.0, "n": 10, "unit": "N", "per": [{"lo": 0, "r": None}]}}
    c = {"m": {"rmse": 8.0, "n": 10, "unit": "N", "per": [{"lo": 0, "r": 4.0}]}}
    mean, spread = aggregate([a, b, c])
    assert mean == {"m": {"rmse": 4.0, "n": 10, "unit": "N", "per": [{"lo": 0, "r": 3.0}]}, "only_a": 5.0}
    assert isinstance(mean["m"]["n"], int)  # equal integers stay integers
    s = spread["m"]["rmse"]
    assert s["std"] == pytest.approx(math.sqrt((9 + 1 + 16) / 2)) and (s["min"], s["max"], s["n"]) == (1.0, 8.0, 3)
    assert spread["m"]["per"][0]["r"]["n"] == 2 and spread["m"]["unit"] is None  # None skipped; strings no spread
    assert spread["only_a"]["n"] == 1 and spread["only_a"]["std"] is None
    assert aggregate([{"s": "x"}, {"s": "y"}])[0] == {"s": None}
    assert aggregate([[1.0, 2.0], [1.0]]) == (None, None)  # lists of different lengths
    bins = aggregate([[{"lo": 0, "r": 1.0}], [{"lo": 0, "r": 3.0}, {"lo": 1, "r": 5.0}]])[0]
    assert bins == [{"lo": 0, "r": 2.0}, {"lo": 1, "r": 5.0}]  # bins matched by their lower edge
    assert aggregate([True, True]) == (True, None)


def _orderings(r):
    """A two-claim paper: b < a (strict), and a diagnostic c < a."""
    m = r["models"]
    claim = lambda x, y: (m[x]["rmse"] < m[y]["rmse"], 100 * (m[x]["rmse"] - m[y]["rmse"]) / m[y]["rmse"])
    h, g = claim("b", "a"), claim("c", "a")
    return {"orderings": ({"b < a": h[0]}, {"b < a": h[1]}), "diagnostics": ({"c < a": g[0]}, {"c < a": g[1]})}


def _run(a, b, c, t=1.0):
    return {
        "paper": "x",
        "models": {"a": {"rmse": a}, "b": {"rmse": b}, "c": {"rmse": c}},
        "data": "d",
        "wall_time_s": {"total_s": t},
    }


def test_model_seeds_then_protocol_seeds_by_hand():
    # protocol seed 0: model seeds 0, 1; b < a holds on both runs, c < a on one
    p0 = combine_model_seeds({0: _run(1.0, 0.8, 0.9), 1: _run(1.2, 0.9, 1.5)}, 0, _orderings)
    assert p0["models"]["a"]["rmse"] == pytest.approx(1.1) and p0["models"]["b"]["rmse"] == pytest.approx(0.85)
    assert p0["spread_over"] == "model seeds" and p0["seeds"] == {"protocol": [0], "model": [0, 1]}
    o = p0["ordering_seeds"]["b < a"]
    runs = [100 * (0.8 - 1.0) / 1.0, 100 * (0.9 - 1.2) / 1.2]  # -20 %, -25 %
    assert o["margins_pct"]["0"] == pytest.approx(100 * (0.85 - 1.1) / 1.1)
    assert o["model_seed_margins_pct"]["0"] == pytest.approx({"0": runs[0], "1": runs[1]})
    assert o["model_seed_spread_pct"]["0"] == pytest.approx(abs(runs[0] - runs[1]) / math.sqrt(2))
    assert o["beyond_spread"]["0"] is True and (o["held"], o["n"], o["held_runs"], o["n_runs"]) == (1, 1, 2, 2)
    d = p0["ordering_seeds"]["c < a"]
    assert p0["diagnostics"] == {"c < a": False} and "c < a" not in p0["orderings"]  # 1.2 vs 1.1 on the means
    assert (d["held"], d["held_runs"]) == (0, 1) and d["beyond_spread"]["0"] is False
    assert p0["per_seed"]["0"]["rmse_by_model_seed"]["a"] == {"0": 1.0, "1": 1.2}
    assert p0["per_seed"]["0"]["model_seed_spread"]["a"]["std"] == pytest.approx(0.2 / math.sqrt(2))

    # protocol seed 1: b < a holds, but by less than the model-seed spread
    p1 = combine_model_seeds({0: _run(1.0, 0.5, 0.7), 1: _run(1.0, 1.3, 0.8)}, 1, _orderings)
    assert p1["ordering_seeds"]["b < a"]["beyond_spread"]["1"] is False
    assert combine_protocol_seeds([p0], _orderings) is p0

    top = combine_protocol_seeds([p0, p1], _orderings)
    assert top["spread_over"] == "protocol seeds" and top["seeds"] == {"protocol": [0, 1], "model": [0, 1]}
    assert top["models"]["a"]["rmse"] == pytest.approx((1.1 + 1.0) / 2)
    s = top["spread"]["models"]["b"]["rmse"]
    assert s["std"] == pytest.approx(0.05 / math.sqrt(2)) and (s["min"], s["max"]) == pytest.approx((0.85, 0.9))
    o = top["ordering_seeds"]["b < a"]
    assert (o["held"], o["n"], o["held_runs"], o["n_runs"]) == (2, 2, 3, 4)
    assert o["beyond_spread"] == {"0": True, "1": False} and set(o["margins_pct"]) == {"0", "1"}
    assert top["orderings"] == {"b < a": True}
    assert top["ordering_margins_pct"]["b < a"] == pytest.approx(100 * (0.875 - 1.05) / 1.05)
    assert top["wall_time_s"] == {"seed0_total_s": 1.0, "seed1_total_s": 1.0, "total_s": 2.0}
    assert top["data"] == ["d", "d"] and set(top["per_seed"]) == {"0", "1"}
