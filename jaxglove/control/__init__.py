"""Closed-loop force control of the simulated tendon glove, and SGPN position control.

Force control (the SATA paper's IV.G, the BT paper's IV.G): a PID (`pid_step`) on the *estimated*
fingertip force writes the flexion drive's position command; the trained estimator runs in the loop
at the sensor rate on the window of the glove's input channels (`closed_loop`, one jitted
``lax.scan``). `tune_gains` tunes the gains by gradient through the rollout; `force_control` runs the
papers' `CASES`; `training_dataset` simulates data for the loop's estimators; `plot_control` draws a
run. SGPN position control (`solve_pressures`, `position_control`) solves the five pressures for
target fingertip positions through the trained SGPN.

Modules: ``_pid`` (the controller), ``_loop`` (the closed loop and its metrics), ``_tuning``,
``_cases`` (experiments), ``_data`` (training data), ``_plotting``, ``_position`` (SGPN).
"""

from jaxglove.control._cases import BT_THETA as BT_THETA
from jaxglove.control._cases import CASES as CASES
from jaxglove.control._cases import DEFAULT_CASE as DEFAULT_CASE
from jaxglove.control._cases import Case as Case
from jaxglove.control._cases import ForceRun as ForceRun
from jaxglove.control._cases import case_pid as case_pid
from jaxglove.control._cases import case_setup as case_setup
from jaxglove.control._cases import compiled_simulate as compiled_simulate
from jaxglove.control._cases import contact_command as contact_command
from jaxglove.control._cases import force_control as force_control
from jaxglove.control._cases import load_force_run as load_force_run
from jaxglove.control._cases import object_params as object_params
from jaxglove.control._data import grasp_commands as grasp_commands
from jaxglove.control._data import hold_trials as hold_trials
from jaxglove.control._data import training_dataset as training_dataset
from jaxglove.control._loop import BT_INPUTS as BT_INPUTS
from jaxglove.control._loop import EXT_RATIO as EXT_RATIO
from jaxglove.control._loop import FEEDBACKS as FEEDBACKS
from jaxglove.control._loop import INPUTS as INPUTS
from jaxglove.control._loop import MOVING_THRESHOLD as MOVING_THRESHOLD
from jaxglove.control._loop import SATA_INPUTS as SATA_INPUTS
from jaxglove.control._loop import LoopSpec as LoopSpec
from jaxglove.control._loop import channels as channels
from jaxglove.control._loop import closed_loop as closed_loop
from jaxglove.control._loop import control_metrics as control_metrics
from jaxglove.control._loop import loop_fn as loop_fn
from jaxglove.control._loop import make_closed_loop as make_closed_loop
from jaxglove.control._loop import step_target as step_target
from jaxglove.control._loop import trial_channels as trial_channels
from jaxglove.control._pid import HAND_GAINS as HAND_GAINS
from jaxglove.control._pid import PID_CONFIGS as PID_CONFIGS
from jaxglove.control._pid import PIDConfig as PIDConfig
from jaxglove.control._pid import PIDGains as PIDGains
from jaxglove.control._pid import PIDState as PIDState
from jaxglove.control._pid import as_gains as as_gains
from jaxglove.control._pid import gains_dict as gains_dict
from jaxglove.control._pid import pid_init as pid_init
from jaxglove.control._pid import pid_step as pid_step
from jaxglove.control._plotting import plot_control as plot_control
from jaxglove.control._position import FINGERS as FINGERS
from jaxglove.control._position import PRESSURE_MAX as PRESSURE_MAX
from jaxglove.control._position import PSI as PSI
from jaxglove.control._position import position_control as position_control
from jaxglove.control._position import positions_from_trial as positions_from_trial
from jaxglove.control._position import read_positions as read_positions
from jaxglove.control._position import solve_pressures as solve_pressures
from jaxglove.control._position import tip_columns as tip_columns
from jaxglove.control._tuning import control_loss as control_loss
from jaxglove.control._tuning import tune_gains as tune_gains

__all__ = [
    "BT_INPUTS",
    "BT_THETA",
    "CASES",
    "DEFAULT_CASE",
    "EXT_RATIO",
    "FEEDBACKS",
    "FINGERS",
    "HAND_GAINS",
    "INPUTS",
    "MOVING_THRESHOLD",
    "PID_CONFIGS",
    "PRESSURE_MAX",
    "PSI",
    "SATA_INPUTS",
    "Case",
    "ForceRun",
    "LoopSpec",
    "PIDConfig",
    "PIDGains",
    "PIDState",
    "as_gains",
    "case_pid",
    "case_setup",
    "channels",
    "closed_loop",
    "compiled_simulate",
    "contact_command",
    "control_loss",
    "control_metrics",
    "force_control",
    "gains_dict",
    "grasp_commands",
    "hold_trials",
    "load_force_run",
    "loop_fn",
    "make_closed_loop",
    "object_params",
    "pid_init",
    "pid_step",
    "plot_control",
    "position_control",
    "positions_from_trial",
    "read_positions",
    "solve_pressures",
    "step_target",
    "tip_columns",
    "trial_channels",
    "training_dataset",
    "tune_gains",
]
