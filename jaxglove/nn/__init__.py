"""Estimators as pure functions: cells, temporal attention and the nine models of the papers.

Every model is a `Model` of pure ``init(key) -> params`` and unbatched ``apply(params, x [T, F])``
(``jax.vmap`` over a batch); build one with ``get_model(name, **overrides)``::

    model = get_model("sata_lstm")
    params = model.init(jax.random.key(0))
    out = jax.jit(jax.vmap(model.apply, (None, 0)))(params, x)   # x [B, 40, 7]
"""

from jaxglove.nn.attention import TemporalAttention, temporal_attention, temporal_attention_init
from jaxglove.nn.bt import (
    BTLSTMConfig,
    BTLSTMLayer,
    BTLSTMParams,
    bending_gradient,
    bending_term,
    bt_lstm,
    bt_lstm_cell,
    bt_lstm_layer,
)
from jaxglove.nn.classic import LRConfig, RFConfig, lstsq_fit
from jaxglove.nn.core import Dense, ForceStiffness, Model, dense, dense_init, mlp, num_params
from jaxglove.nn.lstm import (
    LSTMBoAConfig,
    LSTMConfig,
    LSTMLayer,
    LSTMRegressor,
    LSTMState,
    lstm_cell,
    lstm_layer,
    lstm_regressor,
    stacked_lstm,
    stacked_lstm_init,
    wavefront_lstm,
)
from jaxglove.nn.mlp import SGPN_TARGETS, FCConfig, SGPNConfig
from jaxglove.nn.registry import MODELS, build_model, get_model, model_config_class
from jaxglove.nn.sata import (
    LSTMStiffnessConfig,
    LSTMStiffnessParams,
    SATAConfig,
    SATAParams,
    joint_loss,
    lstm_stiffness,
    sata_lstm,
    stiffness_aware_lstm,
)

__all__ = [
    "MODELS",
    "SGPN_TARGETS",
    "BTLSTMConfig",
    "BTLSTMLayer",
    "BTLSTMParams",
    "Dense",
    "FCConfig",
    "ForceStiffness",
    "LRConfig",
    "LSTMBoAConfig",
    "LSTMConfig",
    "LSTMLayer",
    "LSTMRegressor",
    "LSTMState",
    "LSTMStiffnessConfig",
    "LSTMStiffnessParams",
    "Model",
    "RFConfig",
    "SATAConfig",
    "SATAParams",
    "SGPNConfig",
    "TemporalAttention",
    "bending_gradient",
    "bending_term",
    "bt_lstm",
    "bt_lstm_cell",
    "bt_lstm_layer",
    "build_model",
    "dense",
    "dense_init",
    "get_model",
    "joint_loss",
    "lstm_cell",
    "lstm_layer",
    "lstm_regressor",
    "lstm_stiffness",
    "lstsq_fit",
    "mlp",
    "model_config_class",
    "num_params",
    "sata_lstm",
    "stacked_lstm",
    "stacked_lstm_init",
    "stiffness_aware_lstm",
    "temporal_attention",
    "temporal_attention_init",
    "wavefront_lstm",
]
