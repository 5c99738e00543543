"""PyTorch interop: a trained nn.LSTM ported in two lines gives the same hidden states and forces."""

import jax
import numpy as np
import pytest

torch = pytest.importorskip("torch")

from jaxglove.errors import JaxgloveError  # noqa: E402
from jaxglove.interop import (  # noqa: E402
    from_torch_linear,
    from_torch_lstm,
    from_torch_lstm_model,
    to_torch_linear,
    to_torch_lstm,
    to_torch_lstm_model,
)
from jaxglove.nn import get_model, stacked_lstm  # noqa: E402

F, H, L, T, B = 4, 8, 2, 6, 5


class Net(torch.nn.Module):
    def __init__(self):
        super().__init__()
        self.lstm = torch.nn.LSTM(F, H, num_layers=L, batch_first=True)
        self.fc = torch.nn.Linear(H, 1)

    def forward(self, x):
        hs, _ = self.lstm(x)
        return hs, self.fc(hs[:, -1])


@pytest.fixture(scope="module")
def trained():
    torch.manual_seed(0)
    net = Net()
    opt = torch.optim.Adam(net.parameters(), lr=1e-2)
    x = torch.randn(16, T, F)
    y = x[:, -1, :1] * 2.0
    for _ in range(5):
        opt.zero_grad()
        loss = ((net(x)[1] - y) ** 2).mean()
        loss.backward()
        opt.step()
    return net


def test_ported_lstm_equals_torch(trained):
    x = torch.randn(B, T, F, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        hs, force = trained(x)
    params = from_torch_lstm(trained.lstm.state_dict())
    got = jax.jit(jax.vmap(stacked_lstm, (None, 0)))(params, x.numpy())
    np.testing.assert_allclose(got, hs.numpy(), rtol=1e-5, atol=1e-5, err_msg="hidden states")

    model = get_model("lstm", num_features=F, hidden_size=H, num_layers=L, window=T)
    full = from_torch_lstm_model(trained.state_dict(), lstm="lstm", head="fc")
    out = jax.jit(jax.vmap(model.apply, (None, 0)))(full, x.numpy())
    np.testing.assert_allclose(out, force.numpy(), rtol=1e-5, atol=1e-5, err_msg="force head")
    assert jax.tree.structure(full) == jax.tree.structure(jax.eval_shape(model.init, jax.random.key(0)))


def test_round_trip_and_load_state_dict(trained):
    sd = trained.lstm.state_dict()
    back = to_torch_lstm(from_torch_lstm(sd))
    assert set(back) == set(sd)
    for k in sd:
        np.testing.assert_array_equal(back[k], sd[k].numpy(), err_msg=k)
        assert back[k].dtype == np.float32
    fresh = torch.nn.LSTM(F, H, num_layers=L, batch_first=True)
    fresh.load_state_dict({k: torch.from_numpy(v) for k, v in back.items()})
    net = Net()
    net.load_state_dict(
        {k: torch.from_numpy(v) for k, v in to_torch_lstm_model(from_torch_lstm_model(trained.state_dict())).items()}
    )
    for k, v in trained.state_dict().items():
        np.testing.assert_array_equal(net.state_dict()[k].numpy(), v.numpy(), err_msg=k)
    lin = trained.fc.state_dict()
    for k, v in to_torch_linear(from_torch_linear(lin)).items():
        np.testing.assert_array_equal(v, lin[k].numpy(), err_msg=k)
    numpy_sd = {k: v.numpy() for k, v in sd.items()}
    jax.tree.map(np.testing.assert_array_equal, from_torch_lstm(numpy_sd), from_torch_lstm(sd))


def test_bad_state_dicts_name_the_key(trained):
    sd = {k: v.numpy() for k, v in trained.lstm.state_dict().items()}
    missing = dict(sd)
    del missing["bias_hh_l1"]
    with pytest.raises(JaxgloveError, match="bias_hh_l1"):
        from_torch_lstm(missing)
    wrong = dict(sd, weight_ih_l1=np.zeros((4 * H, H + 1), np.float32))
    with pytest.raises(JaxgloveError, match=r"weight_ih_l1.*shape"):
        from_torch_lstm(wrong)
    with pytest.raises(JaxgloveError, match="weight_hh_l0"):
        from_torch_lstm(dict(sd, weight_hh_l0=np.zeros((3 * H, H), np.float32)))
    with pytest.raises(JaxgloveError, match="weight_ih_l0_reverse"):
        from_torch_lstm(dict(sd, weight_ih_l0_reverse=sd["weight_ih_l0"]))
    with pytest.raises(JaxgloveError, match="weight_ih_l0"):
        from_torch_lstm({})
    with pytest.raises(JaxgloveError, match="fc.bias"):
        from_torch_linear({"fc.weight": np.zeros((1, H))}, "fc")
    with pytest.raises(JaxgloveError, match="bias"):
        from_torch_linear({"weight": np.zeros((1, H)), "bias": np.zeros(2)})
    full = {k: v.numpy() for k, v in trained.state_dict().items()}
    with pytest.raises(JaxgloveError, match="fc.weight"):
        from_torch_lstm_model(dict(full, **{"fc.weight": np.zeros((1, H + 1))}))
