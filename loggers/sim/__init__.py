"""The warehouse simulator (a data producer): a walker with a phone on the belt and a UWB blinker,
with ground truth. Modules follow the simulation's stages: :mod:`~loggers.sim.params` (inputs and
plans), :mod:`~loggers.sim.gait`, :mod:`~loggers.sim.body` (body and phone sensors),
:mod:`~loggers.sim.uwb`, :mod:`~loggers.sim.simulator`, :mod:`~loggers.sim.recording` (output and
truth), :mod:`~loggers.sim.scenarios` and :mod:`~loggers.sim.writing`; the public names are
importable from this package.

What it simulates (``simulate(scenario, seed) -> Recording``):

- A walker following a plan of legs (:class:`Walk` to a point at a speed, :class:`Stop`,
  :class:`Turn` in place). Consecutive walks are one walking bout: corners are walked as circular
  arcs, speed changes within and between legs, start and stop steps are shorter. Each step is one
  period of a peaked vertical pelvis acceleration (a peak then a valley, two harmonics and a heel-strike
  transient) whose smooth peak-to-valley D relates to the step's true length L by the hidden Weinberg
  coefficient: ``L = beta * D**0.25 * (1 + mismatch)`` (paper Eq. 4). Forward surge at step frequency,
  lateral sway, pelvis yaw and roll at stride frequency, pitch at step frequency; standing still
  keeps a tiny sway; turns in place rotate the body with no steps.
- A phone rigidly mounted (belt upright, the paper's z-up, a trouser pocket with thigh swing, held
  in the hand with wobble, or in a swinging hand), or hand-held to be read (``handheld``:
  :class:`HandHold`, a grip's yaw offset from the walking direction and pitch that change at
  re-grips, sway, shake, the arm's damping of the gait's accelerations), reporting Android-frame specific force (``+9.81`` along the up axis at
  rest), angular rate (rad/s, right hand), and magnetic field (µT) with hard and soft iron and steel
  rack dipoles; own sample times per sensor with rate error, jitter and common gaps; biases (gyro
  bias random walk) and white noise. ``gravity_mode`` ``total`` gives one ``totalacceleration``
  stream; ``split`` gives ``accelerometer`` (gravity removed) + ``gravity`` like Sensor Logger, with
  an Android-like fused gravity estimate that leaks a little linear acceleration.
- UWB ranges from the anchors to a blinker on the back of the belt (lever arm behind the body
  centre) with Gaussian noise, body shadowing of anchors in front of the walker, rack NLOS (3D
  segment-box test), dropouts, rare outliers and outages; stamped in the UWB master clock (phone
  clock + offset, optional drift). A simulated master multilaterates each epoch with its own plain
  least squares (>= 3 anchors), as a cheap real master does; optionally its fixes carry extra
  white or correlated noise (``fix_sigma_m``, ``fix_noise_corr_s``), an along-track body-shadow
  bias and a master latency
  (``fix_lag_s``: a fix reports where the blinker was that long before its time stamp).
- Ground truth: the body centre at 100 Hz (phone clock), heading, activity, per-step times and
  lengths, per-range flags, and the hidden parameters.

Everything is drawn from ``numpy.random.Generator`` streams derived from the seed (one stream per
component), so a seed reproduces a recording bit for bit. The scenario factories (:data:`SCENARIOS`)
take their own seed, which picks the person (β, step law), the phone (biases, iron, mount tilt) and
the day (declination, clock offset).

Frames: GF as DESIGN.md (x from anchor 1 to anchor 2, z up); body frame x forward, y left, z up;
phone frame Android axes, given by the mount as a rotation from phone to body axes.
"""

from loggers.sim.params import (
    DEFAULT_START_EPOCH_NS,
    GRAVITY,
    GRID_HZ,
    MOUNTS,
    TRUTH_HZ,
    EarthField,
    HandHold,
    Leg,
    Mount,
    PhoneParams,
    Scenario,
    Stop,
    Turn,
    UwbParams,
    Walk,
    WalkerParams,
)
from loggers.sim.recording import AnchorRanges, RangeTruth, Recording, StepTruth, Truth
from loggers.sim.scenarios import (
    PERSON_BETA,
    PERSON_D_AT_REF,
    PERSON_REF_SPEED,
    PERSON_STEP_PER_SPEED_S,
    PERSON_SWAY_YAW_DEG,
    SCENARIOS,
    correlated_fixes,
    handheld_loop,
    handheld_sparse,
    lagging_fixes,
    paper_line,
    paper_loop,
    paper_site,
    warehouse_aisles,
    warehouse_site,
)
from loggers.sim.simulator import simulate
from loggers.sim.uwb import master_solve
from loggers.sim.writing import TRUTH_HEADER, TRUTH_STEPS_HEADER, write_recording

__all__ = [
    "AnchorRanges",
    "DEFAULT_START_EPOCH_NS",
    "EarthField",
    "GRAVITY",
    "GRID_HZ",
    "HandHold",
    "Leg",
    "MOUNTS",
    "Mount",
    "PERSON_BETA",
    "PERSON_D_AT_REF",
    "PERSON_REF_SPEED",
    "PERSON_STEP_PER_SPEED_S",
    "PERSON_SWAY_YAW_DEG",
    "PhoneParams",
    "RangeTruth",
    "Recording",
    "SCENARIOS",
    "Scenario",
    "StepTruth",
    "Stop",
    "TRUTH_HEADER",
    "TRUTH_HZ",
    "TRUTH_STEPS_HEADER",
    "Truth",
    "Turn",
    "UwbParams",
    "Walk",
    "WalkerParams",
    "correlated_fixes",
    "handheld_loop",
    "handheld_sparse",
    "lagging_fixes",
    "master_solve",
    "paper_line",
    "paper_loop",
    "paper_site",
    "simulate",
    "warehouse_aisles",
    "warehouse_site",
    "write_recording",
]
