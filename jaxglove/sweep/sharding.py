"""Sharding a leading axis (models of a sweep, plant grid points) over all devices.

One 1-D `jax.sharding.Mesh` over ``jax.devices()`` (every process's devices under
``jax.distributed.initialize``); arrays with a leading axis padded to a multiple of the device count
get ``NamedSharding(mesh, PartitionSpec(AXIS))``, shared arrays are replicated. ``jax.jit`` then
partitions the vmapped program along that axis (members never talk to each other, so there is no
communication inside the program).
"""

from __future__ import annotations

from typing import Any

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

AXIS = "batch"


def device_mesh(devices: Any = None) -> Mesh:
    """A 1-D mesh named ``AXIS`` over ``devices`` (default: all of ``jax.devices()``)."""
    devs = np.asarray(jax.devices() if devices is None else devices)
    return Mesh(devs.reshape(-1), (AXIS,))


def padded_size(n: int, mesh: Mesh | None) -> int:
    """``n`` rounded up to a multiple of the mesh's device count."""
    d = 1 if mesh is None else mesh.devices.size
    return -(-n // d) * d


def pad_index(n: int, mesh: Mesh | None) -> np.ndarray:
    """Indices ``0..n-1`` padded (repeating the last) to `padded_size`."""
    m = padded_size(n, mesh)
    return np.minimum(np.arange(m), n - 1)


def shard_leading(tree: Any, mesh: Mesh | None) -> Any:
    """Places every leaf's leading axis over the mesh (no-op without a mesh)."""
    if mesh is None:
        return tree
    s = NamedSharding(mesh, PartitionSpec(AXIS))
    return jax.tree.map(lambda a: jax.device_put(a, s), tree)


def replicate(tree: Any, mesh: Mesh | None) -> Any:
    """Places every leaf whole on every device of the mesh (no-op without a mesh)."""
    if mesh is None:
        return tree
    s = NamedSharding(mesh, PartitionSpec())
    return jax.tree.map(lambda a: jax.device_put(a, s), tree)


def default_mesh() -> Mesh | None:
    """`device_mesh` over all devices when there are several, else None (plain single-device arrays)."""
    return device_mesh() if len(jax.devices()) > 1 else None
