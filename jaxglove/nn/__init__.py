"""Estimators as pure functions: cells, temporal attention and the nine models of the papers.

Every model is a `Model` of pure ``init(key) -> params`` and unbatched ``apply(params, x [T, F])``;
build one with ``get_model(name, **overrides)``.
"""

from jaxglove.nn.core import Dense, ForceStiffness, Model, num_params
from jaxglove.nn.lstm import (
    LSTMBoAConfig,
    LSTMConfig,
    LSTMLayer,
    LSTMRegressor,
    LSTMState,
    lstm_cell,
    lstm_layer,
    stacked_lstm,
    stacked_lstm_init,
)
from jaxglove.nn.registry import MODELS, build_model, get_model, model_config_class

__all__ = [
    "MODELS",
    "Dense",
    "ForceStiffness",
    "LSTMBoAConfig",
    "LSTMConfig",
    "LSTMLayer",
    "LSTMRegressor",
    "LSTMState",
    "Model",
    "build_model",
    "get_model",
    "lstm_cell",
    "lstm_layer",
    "model_config_class",
    "num_params",
    "stacked_lstm",
    "stacked_lstm_init",
]
