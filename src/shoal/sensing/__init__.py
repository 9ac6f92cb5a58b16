"""What a vehicle measures, and the navigation filter that turns it into a state estimate.

* :mod:`shoal.sensing.params` -- the documented parameter set (position fixes, compass and
  gyro, DVL) with sourced defaults, and the EKF's tuning.
* :mod:`shoal.sensing.sensors` -- seeded draws (one stream per vehicle, no global generator)
  and the pure sensor step ``(params, state, truth, draws) -> (state, measurement)``.
* :mod:`shoal.sensing.ekf` -- an extended Kalman filter on the 3-DOF kinematics
  (state ``x, y, psi, u, v, r``) with chi-square gating, vectorised over agents, in plain
  array arithmetic (no scipy in a step).

See docs/environment-and-sensing.md.
"""

from shoal.sensing.ekf import EkfParams, ekf_init, ekf_predict, ekf_step, ekf_update, wrap_angle
from shoal.sensing.params import DvlParams, HeadingParams, PositionFixParams, SensorSuite
from shoal.sensing.sensors import Measurement, SensorDraws, SensorState, draw_sensor_noise, sense, sensor_init

__all__ = [
    "DvlParams",
    "EkfParams",
    "HeadingParams",
    "Measurement",
    "PositionFixParams",
    "SensorDraws",
    "SensorState",
    "SensorSuite",
    "draw_sensor_noise",
    "ekf_init",
    "ekf_predict",
    "ekf_step",
    "ekf_update",
    "sense",
    "sensor_init",
    "wrap_angle",
]
