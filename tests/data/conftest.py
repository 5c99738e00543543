"""Fixtures of the data tests: small hand-built datasets, and quick protocol simulations (once each)."""

import numpy as np
import pytest

from jaxglove.data import Dataset, Trial, protocols


def hand_built(protocol: str = "sata", lengths=(45, 50, 41), seed: int = 0) -> Dataset:
    """A small dataset of the protocol's channels with random values, 3 trials of 3 splits."""
    mod = protocols.get_protocol(protocol)
    rng = np.random.default_rng(seed)
    rate = protocols.rate_hz(protocol)
    n = int(sum(lengths))
    x = rng.normal(0.0, 3.0, size=(n, len(mod.INPUTS))).astype(np.float32)
    y = rng.normal(2.0, 1.0, size=(n, len(mod.TARGETS))).astype(np.float32)
    offsets = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    time = np.concatenate([np.arange(m) / rate for m in lengths]).astype(np.float64)
    names = ["O1", "O7", "letter_cup", "O2", "O3"]
    splits = ["train", "test", "daily", "repeat", "train"]
    trials = []
    for i in range(len(lengths)):
        meta = {}
        if "stiffness" in mod.TARGETS:
            k = np.float32(500.0 + 100.0 * i + rng.random())
            y[offsets[i] : offsets[i + 1], mod.TARGETS.index("stiffness")] = k
            meta["stiffness"] = float(k)
        trials.append(Trial(names[i % 5], splits[i % 5], meta))
    return Dataset(
        protocol=protocol,
        rate_hz=rate,
        input_names=tuple(mod.INPUTS),
        target_names=tuple(mod.TARGETS),
        units=dict(mod.UNITS),
        x=x,
        y=y,
        time=time,
        offsets=offsets,
        trials=tuple(trials),
        meta={"seed": seed, "source": "hand-built"},
    )


@pytest.fixture
def make_dataset():
    return hand_built


@pytest.fixture
def sata_small():
    return hand_built("sata")


@pytest.fixture
def bt_small():
    return hand_built("bt", lengths=(40, 44))


#: The quick SATA protocol of ``sata_real``: O1 (softest) and O7 (rigid), seed 0.
SATA_REAL_ARGV = ("simulate", "sata", "--quick", "--objects", "O1,O7", "--seed", "0", "--quiet")


def simulate_sata_real(out):
    """`SATA_REAL_ARGV` through the CLI into ``out`` on the real MJX plant, with one vmapped chunk
    (16 trials) instead of two: 4 train, 2 test, 2 repeat per object during this run only (the quick
    protocol's first trials: draws depend on the trial index, not the count)."""
    from jaxglove.cli import main
    from jaxglove.data.protocols import sata

    saved = dict(sata.COUNTS)
    sata.COUNTS.update(train=(80, 4), test=(20, 2), repeat=(20, 2))
    try:
        assert main([*SATA_REAL_ARGV, "--out", str(out)]) == 0
    finally:
        sata.COUNTS.clear()
        sata.COUNTS.update(saved)
    return out


@pytest.fixture
def sata_real_simulate():
    """`simulate_sata_real` (for a second run of the same protocol)."""
    return simulate_sata_real


@pytest.fixture(scope="session")
def sata_real_dir(tmp_path_factory):
    """The directory of `simulate_sata_real`, simulated once per session (the MJX compile dominates)."""
    return simulate_sata_real(tmp_path_factory.mktemp("sata_real") / "ds")


@pytest.fixture(scope="session")
def sata_real(sata_real_dir):
    """The quick SATA protocol for O1 (softest) and O7 (rigid) on the real MJX plant, loaded from disk."""
    from jaxglove.data import load

    return load(sata_real_dir)
