"""A made-up serial arm on a pseudo-terminal, for examples/serial_backend.py.

The device end of a pty: a thread answers ``R`` with the simulated arm's encoders and
integrates one tick of the arm for each ``T`` (the simulated plant: so the example
backend meets the same physics as the shipped ones).
"""
from __future__ import annotations

import os
import threading
import tty

import numpy as np

from rehab_plant.plant import SimulatedPlant


class FakeSerialArm:
    def __init__(self, cfg):
        self.plant = SimulatedPlant.from_config(cfg)
        self.master, slave = os.openpty()
        tty.setraw(self.master)
        self.port = os.ttyname(slave)
        self._slave = slave          # kept open so the pty lives until close()
        self.torques: list[tuple[float, float]] = []
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        buf = b''
        while True:
            try:
                chunk = os.read(self.master, 4096)
            except OSError:
                return
            if not chunk:
                return
            buf += chunk
            while b'\n' in buf:
                line, buf = buf.split(b'\n', 1)
                self._answer(line.split())

    def _answer(self, words: list[bytes]) -> None:
        if words == [b'R']:
            self.plant.sample()
            q = self.plant.position_rad
            os.write(self.master, b'P %.9f %.9f\n' % (q[0], q[1]))
        elif words and words[0] == b'T':
            tau = (float(words[1]), float(words[2]))
            self.torques.append(tau)
            if self.plant._force_now is not None:     # a write after a read: one tick
                self.plant.step(((self.plant.dt_s, np.array(tau)),))

    def close(self) -> None:
        """Close the device end once its reader thread has ended: with every slave fd
        closed (the backend's included) a read on the master fails, the thread returns,
        and only then may the master's fd number be reused (a thread still reading it
        would steal the next file opened)."""
        os.close(self._slave)
        self._thread.join(timeout=5.0)
        if not self._thread.is_alive():
            os.close(self.master)
