"""Fixtures of the training tests: one tiny synthetic dataset and one tiny trained run, shared."""

import pytest

from jaxglove.data import save
from jaxglove.train.synthetic import synthetic_dataset

# One tiny LSTM configuration for every test, so that its epoch function compiles once per session.
TINY_LSTM = {"name": "lstm", "hidden_size": 8, "window": 8, "num_features": 7}
TINY = {"epochs": 3, "batch_size": 16, "seed": 0}


@pytest.fixture(scope="session")
def tiny_cfg():
    """``(model table, train options)`` of the shared tiny LSTM."""
    return dict(TINY_LSTM), dict(TINY)


@pytest.fixture(scope="session")
def tiny_ds():
    return synthetic_dataset(n_objects=3, trials_per_object=6, test_per_object=2, length=60)


@pytest.fixture(scope="session")
def tiny_ds_dir(tmp_path_factory, tiny_ds):
    return save(tiny_ds, tmp_path_factory.mktemp("data") / "tiny")


@pytest.fixture(scope="session")
def tiny_toml(tmp_path_factory):
    path = tmp_path_factory.mktemp("cfg") / "lstm.toml"
    path.write_text(
        'protocol = "sata"\nepochs = 3\nbatch_size = 16\nseed = 0\n\n[model]\nname = "lstm"\n'
        "hidden_size = 8\nwindow = 8\nnum_features = 7\n"
    )
    return path


@pytest.fixture(scope="session")
def tiny_run(tmp_path_factory, tiny_ds):
    """A 3-epoch tiny LSTM run directory (and its TrainResult)."""
    from jaxglove.train import train

    run_dir = tmp_path_factory.mktemp("runs") / "lstm"
    res = train(tiny_ds, model=TINY_LSTM, run_dir=run_dir, **TINY)
    return run_dir, res
