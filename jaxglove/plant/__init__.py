"""Glove plants: the tendon-sheath glove in MJX (``glove``) and its building blocks.

Thin re-export list; implementation in the submodules.
"""

from jaxglove.plant import (  # noqa: F401
    drives,
    objects,
    pneumatic,  # noqa: F401  (SGPN pneumatic glove)
    sensors,
    tsm,
)
from jaxglove.plant.glove import (
    PARAMS,  # noqa: F401
    SENSOR_CHANNELS,  # noqa: F401
    VARIANTS,  # noqa: F401
    GloveModel,  # noqa: F401
    GloveParams,  # noqa: F401
    GloveState,  # noqa: F401
    default_params,  # noqa: F401
    init_state,  # noqa: F401
    make_model,  # noqa: F401
    rollout,  # noqa: F401
    sample_step,  # noqa: F401
    simulate,  # noqa: F401
)
