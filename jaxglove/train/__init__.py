"""Training and evaluation: `train`, orbax run directories, `load_run`, `predict`, `evaluate`.

See ``docs/train.md``. Modules: ``setup`` (optimiser, keys, data preparation), ``driver`` (the epoch
loop `fit_epochs`, shared with fine-tuning and the sweeps), ``loop`` (the jitted epoch and `train`),
``checkpoint`` (run directories), ``evaluation``, ``metrics``, ``reproduce``. The public API, one
name a line:
"""

from jaxglove.train.config import TrainConfig as TrainConfig
from jaxglove.train.config import load_config as load_config
from jaxglove.train.driver import EpochStats as EpochStats
from jaxglove.train.driver import fit_epochs as fit_epochs
from jaxglove.train.evaluation import Predictions as Predictions
from jaxglove.train.evaluation import Run as Run
from jaxglove.train.evaluation import evaluate as evaluate
from jaxglove.train.evaluation import load_run as load_run
from jaxglove.train.evaluation import predict as predict
from jaxglove.train.loop import TrainingDiverged as TrainingDiverged
from jaxglove.train.loop import TrainResult as TrainResult
from jaxglove.train.loop import make_epoch_fn as make_epoch_fn
from jaxglove.train.loop import make_eval_fn as make_eval_fn
from jaxglove.train.loop import train as train
from jaxglove.train.setup import optimizer as optimizer

__all__ = [
    "EpochStats",
    "Predictions",
    "Run",
    "TrainConfig",
    "TrainResult",
    "TrainingDiverged",
    "evaluate",
    "fit_epochs",
    "load_config",
    "load_run",
    "make_epoch_fn",
    "make_eval_fn",
    "optimizer",
    "predict",
    "train",
]
