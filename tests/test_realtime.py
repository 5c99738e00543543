"""Streaming estimator, jax.export artifact and the latency command (jaxglove.realtime)."""

import json
import subprocess
import sys
import zipfile

import jax.numpy as jnp
import numpy as np
import pytest

from jaxglove import realtime
from jaxglove.cli import main
from jaxglove.errors import JaxgloveError

TINY_SATA = {
    "name": "sata_lstm",
    "hidden_size": 8,
    "stiffness_hidden_size": 8,
    "window": 8,
    "num_features": 7,
    "query_size": 4,
}
RTOL, ATOL = 1e-5, 1e-5  # float32 round-off between the batched (predict) and unbatched (stream) programs


@pytest.fixture(scope="module")
def data():
    from jaxglove.train.synthetic import synthetic_dataset

    return synthetic_dataset(n_objects=2, trials_per_object=3, test_per_object=1, length=40)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory, data):
    from jaxglove.train import train

    d = tmp_path_factory.mktemp("rt") / "sata"
    train(data, model=TINY_SATA, run_dir=d, epochs=1, batch_size=16)
    return d


@pytest.fixture(scope="module")
def est(run_dir):
    return realtime.Estimator(run_dir)


def _trial(data, i):
    sl = data.trial_slice(int(data.trial_indices("test")[i]))
    return data.x[sl]


def test_stream_equals_predict(run_dir, data, est):
    from jaxglove.train import load_run, predict

    i = int(data.trial_indices("test")[0])
    x = data.x[data.trial_slice(i)]
    est.reset()
    out = est.run(x)  # [S, Y]
    p = predict(load_run(run_dir), data, [i])
    t = est.window
    assert out.shape == (x.shape[0], 2)
    np.testing.assert_allclose(out[t - 1 :], p.y_pred, rtol=RTOL, atol=ATOL, err_msg="stream != predict")
    assert est.count == x.shape[0]


@pytest.mark.parametrize(
    "name,overrides",
    [
        ("bt_lstm", {"hidden_size": 6, "num_layers": 2, "window": 5, "rho_init": 1.7}),
        ("lstm", {"hidden_size": 5, "num_layers": 3, "window": 4}),
        ("sata_lstm", {"hidden_size": 6, "stiffness_hidden_size": 5, "window": 5, "query_size": 3}),
    ],
)
def test_pipelined_stream_equals_predict_on_every_window(name, overrides):
    # Against an independent reference: model.predict on the window that window_push holds, from
    # the first sample (warm-up windows padded with the first sample) to well past T.
    import jax

    from jaxglove.data.windows import Normalizer
    from jaxglove.nn import get_model

    model = get_model(name, **overrides)
    params = model.init(jax.random.key(1))
    f, t = model.config.num_features, model.config.window
    rng = np.random.default_rng(3)
    xs = np.cumsum(rng.standard_normal((3 * t + 2, f)), 0).astype(np.float32)  # smooth-ish, BT gradients vary
    norm = Normalizer.fit(xs, rng.standard_normal((10, 2 if name == "sata_lstm" else 1)))
    assert name in realtime.PIPELINED
    stream = realtime.make_stream(model, norm)
    step = jax.jit(lambda st, x: stream.step(params, st, x))
    state = stream.init(params)
    buf, cnt = realtime.window_init(t, f)
    predict = jax.jit(model.predict)
    for k, x in enumerate(xs):
        state, y = step(state, x)
        buf, cnt = realtime.window_push(buf, cnt, (jnp.asarray(x) - norm.x_mean) / norm.x_std)
        ref = predict(params, buf) * norm.y_std + norm.y_mean
        np.testing.assert_allclose(np.asarray(y), np.asarray(ref), rtol=RTOL, atol=ATOL, err_msg=f"{name} sample {k}")
    np.testing.assert_allclose(np.asarray(state.window), np.asarray(buf), rtol=1e-6, atol=1e-6)


def test_pipeline_advance_is_the_stacked_lstm():
    # T windows in flight fed one sample each equal stacked_lstm from the zero state on each window.
    import jax

    from jaxglove.nn import LSTMState, lstm_cell, stacked_lstm, stacked_lstm_init

    t, f, h = 4, 3, 5
    layers = stacked_lstm_init(jax.random.key(0), f, h, 2)
    xs = jnp.asarray(np.random.default_rng(0).standard_normal((3 * t, f)), jnp.float32)
    states = tuple(LSTMState(jnp.zeros((t, h)), jnp.zeros((t, h))) for _ in layers)
    advance = jax.jit(lambda s, x: realtime.pipeline_advance(lstm_cell, layers, s, x))
    reference = jax.jit(lambda w: stacked_lstm(layers, w)[-1])
    for k in range(xs.shape[0]):
        states, top = advance(states, xs[k])
        if k >= t - 1:
            ref = reference(xs[k - t + 1 : k + 1])
            np.testing.assert_allclose(np.asarray(top), np.asarray(ref), rtol=1e-6, atol=1e-6)
    assert all(float(jnp.abs(s.h[0]).max()) == 0.0 for s in states)  # row 0: the next window's zero state


def test_warmup_repeats_first_sample(est, data):
    x = _trial(data, 1)
    est.reset()
    first = est.update_all(x[0])
    norm = est.normalizer
    win = jnp.broadcast_to((jnp.asarray(x[0]) - norm.x_mean) / norm.x_std, (est.window, x.shape[1]))
    ref = np.asarray(est.model.predict(est.params, win) * norm.y_std + norm.y_mean)
    np.testing.assert_allclose(first, ref, rtol=RTOL, atol=ATOL)
    # a reset forgets: the same first sample gives the same estimate again
    est.update(x[1])
    est.reset()
    assert est.update(x[0]) == pytest.approx(float(first[0]), rel=1e-6, abs=1e-6)


def test_window_push_shifts():
    buf, cnt = realtime.window_init(3, 2)
    rows = [jnp.array([1.0, 10.0]), jnp.array([2.0, 20.0]), jnp.array([3.0, 30.0]), jnp.array([4.0, 40.0])]
    buf, cnt = realtime.window_push(buf, cnt, rows[0])
    np.testing.assert_array_equal(np.asarray(buf), [[1, 10]] * 3)
    for r in rows[1:]:
        buf, cnt = realtime.window_push(buf, cnt, r)
    np.testing.assert_array_equal(np.asarray(buf), [[2, 20], [3, 30], [4, 40]])
    assert int(cnt) == 4


def test_bad_sample_and_run(est, tmp_path):
    with pytest.raises(JaxgloveError, match="7 values"):
        est.update([1.0, 2.0])
    with pytest.raises(JaxgloveError):
        realtime.Estimator(tmp_path / "missing")
    (tmp_path / "foreign").mkdir()
    (tmp_path / "foreign" / "run.json").write_text('{"hello": 1}')
    with pytest.raises(JaxgloveError):
        realtime.Estimator(tmp_path / "foreign")


_CHILD = r"""
import sys, numpy as np
from jaxglove.realtime import load_exported
est = load_exported(sys.argv[1])
x = np.load(sys.argv[2])
out = est.run(x)
bad = [m for m in sys.modules if m.startswith(("jaxglove.train", "jaxglove.nn", "jaxglove.data", "jaxglove.plant"))]
assert not bad, bad
ref = np.load(sys.argv[3])
np.testing.assert_allclose(out, ref, rtol=1e-5, atol=1e-5)
print("OK", out.shape, est.meta["model"], ",".join(est.inputs))
"""


def test_export_runs_without_training_code(run_dir, est, data, tmp_path):
    pytest.importorskip("flatbuffers")  # jax.export serialization needs it
    art = tmp_path / "sata.jgx"
    assert main(["export", str(run_dir), "--out", str(art)]) == 0
    with zipfile.ZipFile(art) as z:
        meta = json.loads(z.read("meta.json"))
    assert meta["format"] == realtime.EXPORT_FORMAT and meta["inputs"] == list(est.inputs)
    assert meta["window"] == est.window and meta["targets"] == ["force", "stiffness"]
    x = _trial(data, 0)
    est.reset()
    np.save(tmp_path / "x.npy", x)
    np.save(tmp_path / "ref.npy", est.run(x))
    proc = subprocess.run(
        [sys.executable, "-c", _CHILD, str(art), str(tmp_path / "x.npy"), str(tmp_path / "ref.npy")],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert proc.stdout.startswith("OK")


def test_load_exported_rejects_bad_files(tmp_path, capsys):
    bad = tmp_path / "bad.jgx"
    bad.write_bytes(b"not a zip at all")
    with pytest.raises(JaxgloveError, match="not a jaxglove export"):
        realtime.load_exported(bad)
    other = tmp_path / "other.jgx"
    with zipfile.ZipFile(other, "w") as z:
        z.writestr("meta.json", json.dumps({"format": "something-else"}))
        z.writestr("step.jaxexport", b"")
    with pytest.raises(JaxgloveError, match="format tag"):
        realtime.load_exported(other)
    with pytest.raises(JaxgloveError, match="no such export"):
        realtime.load_exported(tmp_path / "nope.jgx")
    assert main(["export", str(tmp_path / "no_run"), "--out", str(tmp_path / "x.jgx")]) == 2
    assert "jaxglove: error:" in capsys.readouterr().err


def test_latency_cli_json(run_dir, capsys):
    # jax is loaded in this process, so the command measures in a fresh, pinned process.
    assert main(["latency", str(run_dir), "--json", "-n", "50", "--warmup", "5", "--unroll", "2"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["p50_ms"] > 0 and res["p99_ms"] >= res["p50_ms"]
    assert res["window"] == TINY_SATA["window"] and res["model"] == "sata_lstm"
    assert "xla_cpu_multi_thread_eigen=false" in res["xla_flags"]


def test_latency_cli_missing_run(tmp_path, capsys):
    assert main(["latency", str(tmp_path / "none"), "--json"]) == 2
    assert "no such run directory" in capsys.readouterr().err
