"""Small estimators built, initialised (lr, rf fitted) and jitted once per session."""

import pytest
from nn_helpers import Built

from jaxglove.nn import MODELS


@pytest.fixture(scope="session")
def built():
    return {name: Built(name) for name in MODELS}
