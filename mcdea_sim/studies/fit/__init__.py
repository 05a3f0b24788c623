"""Fit the device to measurements: identify parameters by nonlinear least squares.

Two kinds of measurement:

* **a recording** (:func:`read_measurements`): any rosbag2 MCAP (a bag
  directory or a bare ``.mcap`` file) with ``std_msgs/msg/Float64`` voltage
  commands and ``sensor_msgs/msg/Range`` laser readings, read with the
  ``mcap`` library's reader and the ``mcap_ros2`` decoder. A recording of
  ours (metadata record ``mcdea_sim``) is re-simulated as
  :mod:`mcdea_sim.recording.replay` does: its scene, integrator, sample
  period and the accepted commands of ``/mcdea/applied_command`` at their
  float64 sim times, readings at their log times (sim time). A recording
  made by anyone else (no metadata of ours) needs the scene (``--scene``):
  the device starts at rest at 0 V at the first message, each command is
  applied at its log time, and each reading is placed at its header stamp
  (at its log time when the stamps are on another clock). REP 117 readings
  (``+-Inf``, ``NaN``) are skipped.
* **resonance peaks** (:func:`fit_peaks`): the drive frequencies of the four
  case-(a) sweep peaks (super/primary, in-phase/antiphase), the paper's
  modelled ones by default.

:func:`fit` (time series) and :func:`fit_peaks` run scipy's bounded
``least_squares`` (trust region reflective) on parameters scaled by their
start values. Every evaluation simulates the trial point and one lane per
parameter, moved by ``RELATIVE_STEP``, so the forward-difference Jacobian
comes with each residual (``runs`` counts the lanes). Sweeps run their
lanes as one :class:`~mcdea_sim.ensemble.Ensemble` call; a recording's
commands are applied to every lane at the same float64 times, either as an
ensemble advanced command by command (``advance(t, exact=True)``, then each
lane's ``set_command``) or lane by lane with ``set_command(..., at_time=t)``
as replay does: the same samples bit for bit; :func:`simulate_lanes` says
which it takes and why. Standard errors come from the Jacobian at the
optimum, ``cov = s^2 (J^T J)^-1`` with ``s^2`` the residual variance, so
they assume independent reading errors (laser noise); for noise-free
recordings (ours: float32 readings) they come out too small.

One module per job: :mod:`.measurements` (reading a recording),
:mod:`.parameters` (the keys, their ranges and the ``--bounds``),
:mod:`.problem` (the least-squares problem and its solution),
:mod:`.time_series` (simulating a recording's commands, the residuals,
:func:`fit`), :mod:`.peaks` (the sweep-peak features mode), :mod:`.report`
(the text report and the plot); :mod:`.result` holds what they share
(:class:`FitError`, :class:`FitResult`).
"""

from .measurements import (
    FLOAT64_TYPE,
    MAX_SAMPLE_PERIOD,
    RANGE_TYPE,
    STAMP_CLOCK_TOLERANCE,
    TOPIC_ROLES,
    Measurements,
    parse_topics,
    parse_window,
    read_measurements,
)
from .parameters import (
    DEFAULT_BOUND_FACTOR,
    parameter_range,
    parameter_value,
    parse_bounds,
    scenes_at,
    unique_keys,
)
from .peaks import (
    PAPER_MODEL_PEAKS_HZ,
    PEAK_KINDS,
    PEAK_RELATIVE_STEP,
    SWEEP_FROM_HZ,
    SWEEP_RATE,
    SWEEP_TO_HZ,
    fit_peaks,
    parse_peaks,
    sweep_peaks,
)
from .problem import AT_BOUND, MAX_EVALUATIONS, LeastSquaresProblem
from .report import PLOT_SUFFIXES, check_plot_path, format_report, plot_time_series
from .result import NOISE_FACTOR, FitError, FitResult
from .time_series import (
    FAILED_RESIDUAL_M,
    RELATIVE_STEP,
    SIGNAL_FRACTION,
    TOGETHER_MAX_ROUNDS,
    fit,
    predicted_ranges,
    residual_allowed,
    series,
    simulate_lanes,
    time_series_residuals,
)

__all__ = [
    "AT_BOUND", "DEFAULT_BOUND_FACTOR", "FAILED_RESIDUAL_M", "FLOAT64_TYPE", "MAX_EVALUATIONS",
    "MAX_SAMPLE_PERIOD", "NOISE_FACTOR", "PAPER_MODEL_PEAKS_HZ", "PEAK_KINDS",
    "PEAK_RELATIVE_STEP", "PLOT_SUFFIXES", "RANGE_TYPE", "RELATIVE_STEP", "SIGNAL_FRACTION",
    "STAMP_CLOCK_TOLERANCE", "SWEEP_FROM_HZ", "SWEEP_RATE", "SWEEP_TO_HZ",
    "TOGETHER_MAX_ROUNDS", "TOPIC_ROLES", "FitError", "FitResult", "LeastSquaresProblem",
    "Measurements", "check_plot_path", "fit", "fit_peaks", "format_report", "parameter_range",
    "parameter_value", "parse_bounds", "parse_peaks", "parse_topics", "parse_window",
    "plot_time_series", "predicted_ranges", "read_measurements", "residual_allowed",
    "scenes_at", "series", "simulate_lanes", "sweep_peaks", "time_series_residuals",
    "unique_keys",
]
