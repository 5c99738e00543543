import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np
import pytest

from jaxglove.cli import main
from jaxglove.train import TrainingDiverged, load_run, train


def _steps(run_dir: Path) -> list[int]:
    d = run_dir / "checkpoints"
    return sorted(int(n) for n in os.listdir(d) if n.isdigit()) if d.is_dir() else []


def _assert_same_params(a, b, atol=0.0):
    la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
    assert len(la) == len(lb)
    for x, y in zip(la, lb):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=0, atol=atol)


def _one_line_error(capsys, argv):
    rc = main(argv)
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert err.startswith("jaxglove: error: ") and "\n" not in err and "Traceback" not in err, err
    return err


def test_sigkill_then_resume_equals_uninterrupted_run(tmp_path, tiny_toml, tiny_ds, tiny_ds_dir):
    # Every epoch writes a checkpoint (~0.1 s), so 10 epochs leave time to kill the run mid-way.
    ds, data = tiny_ds, tiny_ds_dir
    epochs = 10
    run_dir = tmp_path / "killed"
    cmd = [
        sys.executable,
        "-m",
        "jaxglove",
        "train",
        "--config",
        str(tiny_toml),
        "--data",
        str(data),
        "--out",
        str(run_dir),
        "--set",
        f"epochs={epochs}",
        "--quiet",
    ]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=os.environ.copy())
    try:
        deadline = time.time() + 100
        while time.time() < deadline and proc.poll() is None:
            if any(s >= 1 for s in _steps(run_dir)):
                break
            time.sleep(0.005)
        assert proc.poll() is None, f"the run ended before it could be killed: {proc.stderr.read().decode()[-500:]}"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    killed_at = max(_steps(run_dir))
    assert 1 <= killed_at < epochs - 1

    from jaxglove.train.config import load_config

    cfg = load_config(tiny_toml, [f"epochs={epochs}"])
    opts = {k: v for k, v in cfg.to_dict().items() if k not in ("model", "epochs", "protocol")}
    res = train(ds, model=cfg.model, epochs=epochs, run_dir=run_dir, resume=True, **opts)
    assert res.history[0]["epoch"] == killed_at + 1
    whole = train(ds, model=cfg.model, epochs=epochs, run_dir=tmp_path / "whole", **opts)
    resumed = load_run(run_dir, which="latest")
    _assert_same_params(resumed.params, whole.params, atol=1e-6)
    _assert_same_params(load_run(run_dir).params, load_run(tmp_path / "whole").params, atol=1e-6)
    logged = [json.loads(l)["epoch"] for l in (run_dir / "metrics.jsonl").read_text().splitlines()]
    assert logged == list(range(epochs))


def test_nan_loss_stops_and_keeps_last_good_checkpoint(tmp_path, tiny_run, tiny_ds_dir, capsys):
    src, res = tiny_run
    run_dir = tmp_path / "run"
    shutil.copytree(src, run_dir)
    err = _one_line_error(
        capsys,
        [
            "train",
            "--data",
            str(tiny_ds_dir),
            "--out",
            str(run_dir),
            "--resume",
            "--set",
            "epochs=6",
            "--set",
            "learning_rate=1e30",
            "--quiet",
        ],
    )
    assert "diverged at epoch 3" in err and "epoch 2" in err
    assert max(_steps(run_dir)) == 2
    _assert_same_params(load_run(run_dir, which="latest").params, res.params)


def test_nan_loss_raises_in_python_api(tiny_ds, tiny_cfg):
    model, opts = tiny_cfg
    with pytest.raises(TrainingDiverged, match="diverged at epoch 0"):
        train(tiny_ds, model=model, **{**opts, "learning_rate": 1e30})


def test_corrupt_and_foreign_checkpoints_are_one_line_errors(tmp_path, tiny_run, tiny_ds_dir, tiny_toml, capsys):
    src, _ = tiny_run
    ev = lambda d: ["evaluate", str(d), "--data", str(tiny_ds_dir)]  # noqa: E731

    # truncated checkpoint files
    trunc = tmp_path / "trunc"
    shutil.copytree(src, trunc)
    for f in (trunc / "checkpoints").rglob("*"):
        if f.is_file() and "state" in f.parts and f.stat().st_size > 0:
            f.write_bytes(f.read_bytes()[: f.stat().st_size // 3])
    assert "corrupt" in _one_line_error(capsys, ev(trunc))

    # truncated run.json
    bad_json = tmp_path / "badjson"
    shutil.copytree(src, bad_json)
    (bad_json / "run.json").write_text((src / "run.json").read_text()[:40])
    assert "corrupt run.json" in _one_line_error(capsys, ev(bad_json))

    # a directory written by another tool
    other = tmp_path / "other"
    (other / "checkpoints" / "3").mkdir(parents=True)
    (other / "checkpoints" / "3" / "model.pt").write_bytes(b"\x80\x02not ours")
    assert "not a jaxglove run directory" in _one_line_error(capsys, ev(other))
    (other / "run.json").write_text('{"format": "something-else"}')
    assert "not a jaxglove run" in _one_line_error(capsys, ev(other))

    # our metadata, foreign checkpoint contents
    foreign = tmp_path / "foreign"
    shutil.copytree(src, foreign)
    shutil.rmtree(foreign / "checkpoints")
    (foreign / "checkpoints" / "2" / "state").mkdir(parents=True)
    (foreign / "checkpoints" / "2" / "state" / "garbage.bin").write_bytes(os.urandom(64))
    _one_line_error(capsys, ev(foreign))

    # a run of another model: the config says fc, the checkpoint holds an LSTM
    wrong = tmp_path / "wrong"
    shutil.copytree(src, wrong)
    for name in ("config.json", "run.json"):
        d = json.loads((wrong / name).read_text())
        if name == "run.json":
            d["model"] = "fc"
        else:
            d["model"] = {"name": "fc", "window": 8, "num_features": 7, "hidden_sizes": [8]}
        (wrong / name).write_text(json.dumps(d))
    _one_line_error(capsys, ev(wrong))

    # resuming a run with another model's config
    err = _one_line_error(
        capsys,
        [
            "train",
            "--config",
            str(tiny_toml),
            "--data",
            str(tiny_ds_dir),
            "--out",
            str(src),
            "--resume",
            "--set",
            "model.hidden_size=5",
            "--quiet",
        ],
    )
    assert "model.hidden_size" in err
    # and writing over an existing run without --resume
    assert "--resume" in _one_line_error(
        capsys, ["train", "--config", str(tiny_toml), "--data", str(tiny_ds_dir), "--out", str(src), "--quiet"]
    )
