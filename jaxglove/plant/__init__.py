"""Glove plants: the tendon-sheath glove in MJX (``glove``) and its building blocks.

Thin re-export list; implementation in the submodules.
"""

from jaxglove.plant import drives, objects, sensors, tsm  # noqa: F401
from jaxglove.plant import pneumatic  # noqa: F401  (SGPN pneumatic glove)
from jaxglove.plant.glove import GloveModel  # noqa: F401
from jaxglove.plant.glove import GloveParams  # noqa: F401
from jaxglove.plant.glove import GloveState  # noqa: F401
from jaxglove.plant.glove import PARAMS  # noqa: F401
from jaxglove.plant.glove import SENSOR_CHANNELS  # noqa: F401
from jaxglove.plant.glove import VARIANTS  # noqa: F401
from jaxglove.plant.glove import default_params  # noqa: F401
from jaxglove.plant.glove import init_state  # noqa: F401
from jaxglove.plant.glove import make_model  # noqa: F401
from jaxglove.plant.glove import rollout  # noqa: F401
from jaxglove.plant.glove import sample_step  # noqa: F401
from jaxglove.plant.glove import simulate  # noqa: F401
