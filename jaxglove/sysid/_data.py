"""Recorded trials -> simulator inputs: the commands, bending and plant parameters of each trial.

The parameters sysid fits and fixes (`fittable_params`), and what the data say about each trial:
the command and sheath bending that drove it (`trial_inputs`) and the plant it was recorded with
(`trial_plant`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from jaxglove import gloves
from jaxglove.errors import JaxgloveError
from jaxglove.plant import drives, glove

#: Sensor-noise parameters: zero while fitting (deterministic model), never fitted.
NOISE_PARAMS = ("loadcell_noise", "current_noise", "force_noise", "force_noise_rel", "bending_noise", "position_noise")
#: Parameters that are not fitted: the noise levels and the encoder quantisation step.
FIXED_PARAMS = NOISE_PARAMS + ("encoder_resolution",)
#: Parameters of the grasped object: one value per object (see the module docstring).
OBJECT_PARAMS = ("object_stiffness", "object_damping", "object_span")
#: Object-table / trial-metadata keys that give object parameters (SATA: ``stiffness``, ``span``,
#: ``diameter``; BT: ``size``).
_OBJECT_KEYS = {
    "stiffness": "object_stiffness",
    "damping": "object_damping",
    "span": "object_span",
    "size": "object_span",
    "diameter": "object_span",
    **{n: n for n in OBJECT_PARAMS},
}
#: Keys of the plant's own contact stiffness where it differs from the labelled ``stiffness``.
_CONTACT_KEYS = {"contact_stiffness": "object_stiffness"}
#: Residual channels per glove variant (sensor channels the plant simulates; BoA bending is an input).
RESIDUAL_CHANNELS = {g.name: g.fit_channels for g in gloves.GLOVES.values() if g.fit_channels}
#: Grasp-command keywords that a trial's metadata may carry (gloves whose command is the standard grasp).
_GRASP_COMMAND_KEYS = ("pull", "ext_release", "start_s", "grasp_s", "hold_s", "release_s", "rest_s")


def fittable_params() -> tuple[str, ...]:
    """Names that ``fit`` accepts: every ``glove.PARAMS`` name except ``FIXED_PARAMS``."""
    return tuple(n for n in glove.PARAMS if n not in FIXED_PARAMS)


def list_params() -> list[dict]:
    """The fittable parameters with unit, bounds and description (for ``jaxglove sysid --list-params``).

    Returns:
      One dict per name: ``name``, ``unit``, ``lower``, ``upper``, ``description``, ``per_object``.
    """
    out = []
    for name in fittable_params():
        unit, (lo, hi), desc = glove.PARAMS[name]
        out.append(
            {
                "name": name,
                "unit": unit,
                "lower": lo,
                "upper": hi,
                "description": desc,
                "per_object": name in OBJECT_PARAMS,
            }
        )
    return out


def glove_of(dataset) -> gloves.Glove:
    """The dataset's glove, one of the tendon gloves whose plant sysid fits.

    Raises:
      JaxgloveError: a protocol without a fittable plant (sgpn).
    """
    if dataset.protocol not in RESIDUAL_CHANNELS:
        raise JaxgloveError(f"sysid fits the tendon gloves (protocols sata, bt); this dataset is '{dataset.protocol}'")
    return gloves.get(dataset.protocol)


def _fit_length(a: np.ndarray, n: int) -> np.ndarray:
    """Truncate ``a [S, ...]`` to ``n`` rows, or pad by holding its last row."""
    if a.shape[0] >= n:
        return a[:n]
    return np.concatenate([a, np.repeat(a[-1:], n - a.shape[0], axis=0)], axis=0)


def _pair(v: Any) -> np.ndarray:
    a = np.asarray(v, np.float64).reshape(-1)
    if a.size == 1:
        return np.array([a[0], a[0]])
    if a.size != 2:
        raise JaxgloveError(f"trial theta must be a number or [flexion, extension], got {v!r}")
    return a


def trial_inputs(dataset, i: int) -> tuple[np.ndarray, np.ndarray]:
    """The command and sheath bending that drove trial ``i``, reconstructed from the dataset.

    SATA: the standard grasp command `jaxglove.plant.drives.sata_grasp_command` at the dataset rate,
    with its phase durations from ``dataset.meta["trial_timing_s"]``, ``pull`` / ``ext_release`` from
    ``dataset.meta["command"]`` (``pull_m``, ``ext_release_m``), any keyword (``pull``, ``ext_release``,
    ``start_s``, ``grasp_s``, ``hold_s``, ``release_s``, ``rest_s``) overridden by the trial metadata,
    cut or held to the trial length. The sheaths are fixed (SATA Sec. III.A): theta from channels
    ``theta_flex``/``theta_ext`` if the data have them, else the trial metadata ``theta`` (a number or
    [flexion, extension], rad) or ``theta_flex``/``theta_ext``, else 0 (the protocol simulates 0 and
    leaves the routing to the plant's ``theta_offset``).

    BT: the flexion command is the input channel ``cmd_position`` (m); the extension command is
    ``-ext_ratio * cmd_position`` (channel ``cmd_ext`` if present; ``ext_ratio`` from the trial metadata
    or ``dataset.meta["command"]``, default the glove's, `jaxglove.gloves.BT_EXT_RATIO`). Theta: constant
    ``[theta, theta_ext]`` from the trial metadata for trials with a fixed sheath (the protocol records
    the bending it simulated), else the BoA channels ``flex_bending``, ``ext_bending`` (rad; measured,
    so with the sensor's noise), e.g. for ``dynamic`` trials (metadata ``theta_amplitude``).

    Args:
      dataset: A ``sata`` or ``bt`` `Dataset`.
      i: Trial index.

    Returns:
      ``(command [S, 2] m, theta [S, 2] rad)`` as float32 numpy arrays, S the trial length.

    Raises:
      JaxgloveError: a protocol other than sata/bt, or a BT dataset without the channels needed.
    """
    g = glove_of(dataset)
    sl = dataset.trial_slice(i)
    n = sl.stop - sl.start
    meta = dataset.trials[i].meta
    names = set(dataset.input_names) | set(dataset.target_names)
    dmeta = dataset.meta
    cmd_meta = dmeta.get("command") if isinstance(dmeta.get("command"), dict) else {}
    if not g.command_channel:  # the standard grasp command, rebuilt from its recorded settings
        kw = {"pull": gloves.SATA_PULL, "ext_release": gloves.SATA_EXT_RELEASE}
        timing = dmeta.get("trial_timing_s")
        if isinstance(timing, dict):
            kw.update({k: float(v) for k, v in timing.items() if k in _GRASP_COMMAND_KEYS})
        for k in ("pull", "ext_release"):
            if f"{k}_m" in cmd_meta:
                kw[k] = float(cmd_meta[f"{k}_m"])
        kw.update({k: float(meta[k]) for k in _GRASP_COMMAND_KEYS if k in meta})
        cmd = _fit_length(np.asarray(drives.sata_grasp_command(float(dataset.rate_hz), **kw)), n)
        if {"theta_flex", "theta_ext"} <= names:
            theta = np.stack([dataset.channel("theta_flex")[sl], dataset.channel("theta_ext")[sl]], -1)
        else:
            if "theta" in meta:
                pair = _pair(meta["theta"])
            else:
                pair = np.array([float(meta.get("theta_flex", 0.0)), float(meta.get("theta_ext", 0.0))])
            theta = np.broadcast_to(pair, (n, 2))
    else:
        missing = [c for c in (g.command_channel, "flex_bending", "ext_bending") if c not in names]
        if missing:
            raise JaxgloveError(f"{g.name} data need channels {', '.join(missing)} to re-simulate a trial")
        flex = dataset.channel(g.command_channel)[sl]
        if "cmd_ext" in names:
            ext = dataset.channel("cmd_ext")[sl]
        else:
            ext = -float(meta.get("ext_ratio", cmd_meta.get("ext_ratio", g.ext_ratio))) * flex
        cmd = np.stack([flex, ext], -1)
        if "theta" in meta and "theta_amplitude" not in meta:
            pair = np.array([float(meta["theta"]), float(meta.get("theta_ext", meta["theta"]))])
            theta = np.broadcast_to(pair, (n, 2))
        else:
            theta = np.stack([dataset.channel("flex_bending")[sl], dataset.channel("ext_bending")[sl]], -1)
    return np.asarray(cmd, np.float32), np.asarray(theta, np.float32)


def trial_plant(dataset, i: int) -> dict[str, float]:
    """The plant parameters trial ``i`` was recorded with, as far as the data say.

    Defaults of the variant, updated by ``dataset.meta["plant"]``, by the object table
    ``dataset.meta["objects"][object]`` (``stiffness``, ``damping``, ``radius``, ``span`` or the full
    parameter names; ``contact_stiffness``, where a rigid object's labelled stiffness is not the
    plant's, wins over ``stiffness``), and by the trial's metadata (the same object keys, any plant
    parameter by its name, e.g. the SATA protocol's per-trial ``hand_stiffness``, and a ``plant`` dict).

    Returns:
      name -> value for every ``glove.PARAMS`` name (SI units).
    """
    base = glove.default_params(glove_of(dataset).name)
    values = {k: float(getattr(base, k)) for k in glove.PARAMS}

    def take(src: Any, keys: dict | None = None):
        if not isinstance(src, dict):
            return
        for k, v in src.items():
            name = (keys or {}).get(k, k if keys is None else None)
            if name in values and isinstance(v, (int, float)) and not isinstance(v, bool):
                values[name] = float(v)

    trial = dataset.trials[i]
    take(dataset.meta.get("plant"))
    objects = dataset.meta.get("objects")
    for src in (objects.get(trial.object) if isinstance(objects, dict) else None, trial.meta):
        take(src, _OBJECT_KEYS)
        take(src, _CONTACT_KEYS)  # after ``stiffness``: a rigid object's label is not its contact stiffness
    take(trial.meta)
    take(trial.meta.get("plant"))
    return values
