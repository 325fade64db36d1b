"""A backend for a made-up serial arm: read() and write(), and nothing else.

The device speaks lines of ASCII: ``R`` asks for the encoders and is answered
``P <q1> <q2>`` [rad]; ``T <tau1> <tau2>`` [N m] sets the joint torques (no answer).
Everything else the robot side does for you (rehab_robot): the 1 kHz loop at
real-time priority, the clamp, the watchdog, the e-stop latch, the limits, the stop
with gravity compensation (from the robot description: this device gives no G(q)),
the lifecycle, the log and the summary.

    python scripts/bringup.py --plant serial_backend:SerialArm --clock wall
    (with examples/ on PYTHONPATH and ARM_PORT naming the device, e.g. /dev/ttyUSB0)
"""
import os
import tty

import numpy as np

from rehab_hardware.interface import HardwareFault, HardwareInterface, Reading


class SerialArm(HardwareInterface, name='serial arm'):
    def on_configure(self, cfg) -> None:
        port = os.environ.get('ARM_PORT', '/dev/ttyUSB0')
        self.device = open(port, 'r+b', buffering=0)     # closed in on_deactivate
        if self.device.isatty():
            tty.setraw(self.device.fileno())               # bytes as sent: no echo

    def read(self, t_s: float) -> Reading:
        self.device.write(b'R\n')
        answer = self.device.readline().split()
        if len(answer) != 3 or answer[0] != b'P':
            raise HardwareFault(f'unexpected answer to R: {answer!r}')
        return Reading(np.array([float(answer[1]), float(answer[2])]))

    def write(self, torque_nm: np.ndarray) -> None:
        self.device.write(b'T %.6f %.6f\n' % (torque_nm[0], torque_nm[1]))

    def on_deactivate(self) -> None:
        self.device.write(b'T 0 0\n')
        self.device.close()
