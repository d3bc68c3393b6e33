"""Run an exported throw on a UR robot: ``python -m np_throw.deploy --trajectory FILE --robot-ip IP [--dry-run]``.

:mod:`~np_throw.deploy.streamer` holds the control loop (start move, 500 Hz ``speedJ`` on an
absolute schedule, clean stop, the measured log); :mod:`~np_throw.deploy.robots` the robot
interfaces: ur_rtde's RTDE control / receive pair (optional extra ``pip install -e ".[robot]"``)
and the simulated robot of ``--dry-run``.
"""

from np_throw.deploy.robots import SimulatedRobot, UrRtdeRobot, connect
from np_throw.deploy.streamer import (
    DeployError,
    MonotonicClock,
    RefusedBeforeMotion,
    StreamResult,
    VirtualClock,
    stream,
)

__all__ = ["stream", "StreamResult", "DeployError", "RefusedBeforeMotion", "MonotonicClock", "VirtualClock",
           "UrRtdeRobot", "SimulatedRobot", "connect"]
