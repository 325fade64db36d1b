"""A toy law for the tests: PD on the joint errors, tau = -Kp (q - q_d) - Kd (v - q_d').

Registered from outside ``src/`` by a config entry (tests/laws/toy_pd_law.yaml):
``laws: {toy_pd: toy_pd_law:ToyPDLaw}`` with its folder on PYTHONPATH.  No gravity
compensation: it tracks the paper's circle to about Kp^-1 |G| (~25 mrad).
"""
from __future__ import annotations

from rehab_config.schema import ConfigSection, PositivePair
from rehab_controller.laws import BacksteppingErrors, ControlLaw, LawOutput


class ToyPDGains(ConfigSection):
    """controller.gains.<profile>.toy_pd."""

    kp: PositivePair        # [N m / rad]
    kd: PositivePair        # [N m s / rad]


class ToyPDLaw(ControlLaw):
    label = 'PD (toy, tests)'
    style = ('#CC79A7', ':')
    Gains = ToyPDGains
    per_run = ('kp1', 'kp2', 'kd1', 'kd2')

    def __init__(self, gains: ToyPDGains):
        (self.kp1, self.kp2), (self.kd1, self.kd2) = gains.kp.tolist(), gains.kd.tolist()

    @classmethod
    def from_config(cls, cfg) -> ToyPDLaw:
        return cls(cfg.gain_set)

    def step(self, ops, t_s, dt_s, q, v, ref, force, adapt) -> LawOutput:
        (q1, q2), (v1, v2) = q, v
        (qd1, qd2), (vd1, vd2), (ad1, ad2) = ref
        e1, e2, de1, de2 = q1 - qd1, q2 - qd2, v1 - vd1, v2 - vd2
        torque = (-self.kp1 * e1 - self.kd1 * de1, -self.kp2 * e2 - self.kd2 * de2)
        zero = (0.0 * e1, 0.0 * e2)                 # no network: floats or (B,) zeros
        return LawOutput(torque, BacksteppingErrors((e1, e2), (vd1, vd2), (de1, de2),
                                                    (ad1, ad2)), zero, zero, zero)
