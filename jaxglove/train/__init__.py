"""Training and evaluation: `train`, orbax run directories, `load_run`, `predict`, `evaluate`.

See ``docs/train.md``. The public API, one name a line:
"""

from jaxglove.train.config import TrainConfig, load_config
from jaxglove.train.evaluation import Predictions, Run, evaluate, load_run, predict
from jaxglove.train.loop import TrainingDiverged, TrainResult, make_epoch_fn, make_eval_fn, optimizer, train

__all__ = [
    "Predictions",
    "Run",
    "TrainConfig",
    "TrainResult",
    "TrainingDiverged",
    "evaluate",
    "load_config",
    "load_run",
    "make_epoch_fn",
    "make_eval_fn",
    "optimizer",
    "predict",
    "train",
]
