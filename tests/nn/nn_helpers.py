"""Small versions of the nine estimators, shared by the tests of jaxglove.nn."""

import jax
import numpy as np

from jaxglove.nn import get_model

SMALL = {  # one layer except lstm and bt_lstm; stacking is covered by test_nn_cells and test_nn_grads
    "lstm": dict(num_features=3, window=6, hidden_size=8, num_layers=2),
    "lstm_stiffness": dict(
        num_features=3, window=6, hidden_size=8, num_layers=1, stiffness_hidden_size=4, stiffness_num_layers=1
    ),
    "sata_lstm": dict(
        num_features=3,
        window=6,
        hidden_size=8,
        num_layers=1,
        stiffness_hidden_size=4,
        stiffness_num_layers=1,
        query_size=3,
    ),
    "fc": dict(num_features=3, window=6, hidden_sizes=(8, 4)),
    "lr": dict(num_features=3, window=6),
    "rf": dict(num_features=3, window=6, n_estimators=5),
    "bt_lstm": dict(num_features=3, window=6, hidden_size=8, num_layers=2, bending_index=2),
    "lstm_boa": dict(num_features=3, window=6, hidden_size=8, num_layers=1),
    "sgpn": dict(hidden_size=8, num_layers=3),
}
TRAINED = ("lstm", "lstm_stiffness", "sata_lstm", "fc", "bt_lstm", "lstm_boa", "sgpn")


def make_data(model, n, seed=0, dtype=np.float32):
    rng = np.random.default_rng(seed)
    c = model.config
    x = rng.normal(size=(n, c.window, c.num_features)).astype(dtype)
    y = rng.normal(size=(n, len(model.targets))).astype(dtype)
    return x, y


class Built:
    """A small model with its params and jitted unbatched / batched predict."""

    def __init__(self, name):
        self.model = get_model(name, **SMALL[name])
        self.params = self.model.init(jax.random.key(0))
        if self.model.fit is not None:
            self.params = self.model.fit(*make_data(self.model, 40, seed=1))
        if name != "rf":
            self.predict = jax.jit(self.model.predict)
            self.batch = jax.jit(jax.vmap(self.model.predict, (None, 0)))
