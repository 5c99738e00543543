"""Quiet import of MuJoCo MJX.

``from mujoco import mjx`` prints "Failed to import warp: ..." to stdout when the optional Warp backend
is absent (it is not used: jaxglove runs MJX's JAX backend). The lines are filtered here; any other
output of the import is passed through unchanged.
"""

import contextlib
import io
import sys

_buf = io.StringIO()
with contextlib.redirect_stdout(_buf):
    from mujoco import mjx  # noqa: E402  pylint: disable=g-import-not-at-top

for _line in _buf.getvalue().splitlines():
    if not _line.startswith(("Failed to import warp", "Failed to import mujoco_warp")):
        print(_line, file=sys.stdout)

__all__ = ["mjx"]
