"""Three baseline laws a control engineer would pick instead of the paper's network.

Each is a :class:`rehab_controller.laws.ControlLaw`, registered in the config's ``laws``
table like the paper's laws, with its gains under ``controller.gains.<profile>.<mode>``
(config/rehab.yaml; docs/guides/baselines.md has the rules behind the numbers):

* :class:`PIDLaw` (``pid``): joint-space PID plus gravity compensation from the nominal
  model, tau = Kp e + Kd e' + u_I + G_nom(q), e = q_d - q, with an integrator clamped
  (anti-windup, see :meth:`PIDLaw.step`); Kp, Kd, Ki from a bandwidth rule
  (:func:`pid_gains`).  Measured velocity.
* :class:`ComputedTorqueLaw` (``computed_torque``): law (21) with the nominal Table 1
  model, never told of a mass change, and no force measurement.  Measured velocity.
* :class:`SlotineLiLaw` (``slotine_li``): tau = Y(q, v, q_r', q_r'') theta_hat - K_D s,
  theta_hat' = -Gamma Y^T s, projected onto a box around the nominal theta; Y is
  :func:`rehab_plant.dynamics.regressor`, s and q_r the backstepping errors (z2 = s,
  alpha1 = q_r', alpha1' = q_r'' with Lambda = K1).  Output feedback: v is the
  high-gain observer's estimate (``uses_velocity_estimate``), as for law (42).

Pure numpy/math, no rclpy.  The state of a law (the integral, theta_hat) is a float per
component, in ``per_run``: the batch stacks it into (B,) arrays like the gains, so the
one ``step`` runs on floats and on arrays.  None of them ``adapts`` in the registry's
sense (network weights): their weight_norm and nn_torque_nm logs are zeros.
"""
from __future__ import annotations

from rehab_config.errors import ConfigError
from rehab_config.schema import ConfigSection, GainSet, Pair, PositivePair, StackConfig, Vector
from rehab_controller.controller import limit_torque
from rehab_controller.laws import (
    BacksteppingErrors,
    ControlLaw,
    LawOutput,
    ModelBasedLaw,
    backstepping,
)
from rehab_plant.dynamics import FLOATS, ArmConstants, base_parameters, regressor, rigid_body_terms

__all__ = ['PIDGains', 'pid_gains', 'PIDLaw', 'ComputedTorqueLaw', 'SlotineLiGains',
           'SlotineLiLaw', 'nominal_inertia']


def nominal_inertia(robot, q_rad) -> tuple[float, float]:
    """(M_11, M_22) [kg m^2] of the model ``robot`` at the joint positions ``q_rad``."""
    m11, _, m22, _, _ = rigid_body_terms(FLOATS, ArmConstants.of(robot), float(q_rad[0]),
                                         float(q_rad[1]), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    return m11, m22


def _zeros(x):
    return (0.0 * x, 0.0 * x)                  # 0.0, or (B,) zeros


# ------------------------------------------------------------------------------ PID
class PIDGains(ConfigSection):
    """controller.gains.<profile>.pid: the rule's inputs, per joint (:func:`pid_gains`)."""

    bandwidth_radps: PositivePair       # w [rad/s]
    damping_ratio: PositivePair         # zeta [1]
    integral_ratio: PositivePair        # n [1]: Ki = Kp w / n
    integral_limit_nm: PositivePair     # |u_I| <= this [N m]
    operating_point_rad: Pair           # q where the nominal M_ii is taken [rad]


def pid_gains(inertia_kgm2: float, bandwidth_radps: float, damping_ratio: float,
              integral_ratio: float) -> tuple[float, float, float]:
    """(Kp [N m/rad], Kd [N m s/rad], Ki [N m/(rad s)]) of one joint on inertia M:
    Kp = M w^2, Kd = 2 zeta M w, Ki = Kp w / n.  The closed loop M s^3 + Kd s^2 + Kp s +
    Ki is then s^3 + 2 zeta w s^2 + w^2 s + w^3 / n (stable for 2 zeta n > 1)."""
    m, w = inertia_kgm2, bandwidth_radps
    kp = m * w * w
    return kp, 2.0 * damping_ratio * m * w, kp * w / integral_ratio


class PIDLaw(ControlLaw):
    """tau_i = Kp_i e_i + Kd_i (q_d' - v)_i + u_I,i + G_nom,i(q), e = q_d - q.

    The integral torque u_I,i = Ki_i int e_i (explicit Euler at the loop period) has
    two guards against windup: it is clamped to |u_I,i| <= ``integral_limit_nm``, and
    it stops integrating (holds) on a tick where the command exceeds the torque limit
    and the error would push it further out (conditional integration, "clamping").
    """

    label = 'PID + gravity compensation'
    style = ('#E69F00', (0, (1, 1)))
    Gains = PIDGains
    per_run = ('kp1', 'kp2', 'kd1', 'kd2', 'ki1', 'ki2', 'ilim1', 'ilim2', 'ui1', 'ui2')

    def __init__(self, gains: PIDGains, nominal_robot, torque_limit_nm):
        self.gains = gains
        self.arm = ArmConstants.of(nominal_robot)
        inertia = nominal_inertia(nominal_robot, gains.operating_point_rad)
        (self.kp1, self.kd1, self.ki1), (self.kp2, self.kd2, self.ki2) = (
            pid_gains(inertia[i], float(gains.bandwidth_radps[i]),
                      float(gains.damping_ratio[i]), float(gains.integral_ratio[i]))
            for i in range(2))
        self.ilim1, self.ilim2 = (float(v) for v in gains.integral_limit_nm)
        self.limit1, self.limit2 = (float(v) for v in torque_limit_nm)
        self.ui1 = self.ui2 = 0.0            # the integral torques u_I [N m]

    @classmethod
    def from_config(cls, cfg: StackConfig) -> PIDLaw:
        return cls(cfg.gain_set, cfg.robot, cfg.safety.torque_limit_nm)

    def step(self, ops, t_s, dt_s, q, v, ref, force, adapt) -> LawOutput:
        """The torque with this tick's integral, then the integral's update."""
        (q1, q2), (v1, v2) = q, v
        (qd1, qd2), (vd1, vd2), (ad1, ad2) = ref
        e1, e2, de1, de2 = qd1 - q1, qd2 - q2, vd1 - v1, vd2 - v2
        zero = _zeros(e1)
        _, _, _, g1, g2 = rigid_body_terms(ops, self.arm, q1, q2, *zero, *zero, *zero)
        u1 = self.kp1 * e1 + self.kd1 * de1 + self.ui1 + g1
        u2 = self.kp2 * e2 + self.kd2 * de2 + self.ui2 + g2
        update = adapt & ops.isfinite(u1) & ops.isfinite(u2)
        self.ui1 = self._integrate(ops, update, self.ui1, self.ki1 * dt_s * e1, u1, e1,
                                   self.limit1, self.ilim1)
        self.ui2 = self._integrate(ops, update, self.ui2, self.ki2 * dt_s * e2, u2, e2,
                                   self.limit2, self.ilim2)
        return LawOutput((u1, u2), BacksteppingErrors((-e1, -e2), (vd1, vd2), (-de1, -de2),
                                                      (ad1, ad2)), zero, zero, zero)

    @staticmethod
    def _integrate(ops, update, ui, increment, command, error, limit, integral_limit):
        """u_I + increment, clamped to +-integral_limit, where ``update`` and the command
        ``command`` is within +-limit or the error ``error`` drives it back; else u_I."""
        free = (((command <= limit) | (error <= 0.0))
                & ((command >= -limit) | (error >= 0.0)))
        return ops.where(update & free, limit_torque(ops, ui + increment, integral_limit), ui)


# ------------------------------------------------------------------- computed torque
class ComputedTorqueLaw(ModelBasedLaw):
    """Law (21) with the nominal Table 1 model (never the scenario's changed masses) and
    no handle force (J^T f left out): what a computed-torque user has without a force
    sensor and with the catalogue's model.  Gains: K1, K2 as law (21)'s."""

    label = 'computed torque, nominal model'
    style = ('#56B4E9', (0, (3, 1, 1, 1, 1, 1)))
    uses_force = False

    @classmethod
    def from_config(cls, cfg: StackConfig) -> ComputedTorqueLaw:
        return cls(cfg.gain_set, cfg.robot)          # no mass change: it is never told

    def step(self, ops, t_s, dt_s, q, v, ref, force, adapt) -> LawOutput:
        return super().step(ops, t_s, dt_s, q, v, ref, _zeros(q[0]), adapt)


# ------------------------------------------------------------------------ Slotine-Li
class SlotineLiGains(GainSet):
    """controller.gains.<profile>.slotine_li: k1 = Lambda [1/s], k2 = K_D [N m s/rad]
    (diagonals, per joint), Gamma's diagonal per base parameter (a1, a2, a3, g1, g2) and
    the box theta_hat_j in [low, high] x theta_nom_j."""

    adaptation_gain: Vector(positive=True, length=5)    # Gamma_jj [SI: theta_j^2 / (J s)]
    parameter_box: Vector(positive=True)                # (low, high) x the nominal theta


class SlotineLiLaw(ControlLaw):
    """tau = Y(q, v, q_r', q_r'') theta_hat - K_D s, theta_hat' = -Gamma Y^T s (explicit
    Euler), each theta_hat_j then clipped to its box (projection: bounded estimates
    whatever the excitation).  theta_hat starts at the nominal model's theta.

    s = z2 = v - q_r', q_r' = alpha1 = q_d' - Lambda (q - q_d), q_r'' = alpha1' of
    :func:`rehab_controller.laws.backstepping` with K1 = Lambda.  A non-finite torque
    skips the update (as the network laws do).
    """

    label = 'Slotine-Li adaptive (output feedback)'
    style = ('#999999', (0, (8, 2)))
    uses_velocity_estimate = True
    Gains = SlotineLiGains
    _THETA = tuple(f'theta{j}' for j in range(1, 6))        # theta_hat_j [SI]
    _GAMMA = tuple(f'gamma{j}' for j in range(1, 6))
    _LOW = tuple(f'low{j}' for j in range(1, 6))
    _HIGH = tuple(f'high{j}' for j in range(1, 6))
    per_run = ('k11', 'k12', 'k21', 'k22', *_THETA, *_GAMMA, *_LOW, *_HIGH)

    def __init__(self, gains: SlotineLiGains, nominal_robot):
        self.gains = gains
        (self.k11, self.k12), (self.k21, self.k22) = gains.k1.tolist(), gains.k2.tolist()
        low, high = gains.parameter_box.tolist()
        if not low <= 1.0 <= high:
            raise ConfigError(f'slotine_li.parameter_box: expected low <= 1 <= high (the '
                             f'nominal model inside the box), got {[low, high]}')
        nominal = base_parameters(ArmConstants.of(nominal_robot))
        for j, theta in enumerate(nominal):
            setattr(self, self._THETA[j], float(theta))
            setattr(self, self._GAMMA[j], float(gains.adaptation_gain[j]))
            setattr(self, self._LOW[j], low * float(theta))
            setattr(self, self._HIGH[j], high * float(theta))

    @classmethod
    def from_config(cls, cfg: StackConfig) -> SlotineLiLaw:
        return cls(cfg.gain_set, cfg.robot)

    @property
    def theta(self) -> tuple:
        """theta_hat = (a1, a2, a3, g1, g2): floats, or (B,) arrays batched."""
        return tuple(getattr(self, name) for name in self._THETA)

    def step(self, ops, t_s, dt_s, q, v, ref, force, adapt) -> LawOutput:
        (q1, q2), (v1, v2) = q, v
        (qd1, qd2), (vd1, vd2), (ad1, ad2) = ref
        z1a, al1, s1, ald1 = backstepping(self.k11, q1, v1, qd1, vd1, ad1)
        z1b, al2, s2, ald2 = backstepping(self.k12, q2, v2, qd2, vd2, ad2)
        row1, row2 = regressor(ops, q1, q2, v1, v2, al1, al2, ald1, ald2)
        theta = self.theta
        t1 = sum(y * th for y, th in zip(row1, theta, strict=True)) - self.k21 * s1
        t2 = sum(y * th for y, th in zip(row2, theta, strict=True)) - self.k22 * s2
        update = adapt & ops.isfinite(t1) & ops.isfinite(t2)
        for j, (y1, y2) in enumerate(zip(row1, row2, strict=True)):
            new = theta[j] - dt_s * getattr(self, self._GAMMA[j]) * (y1 * s1 + y2 * s2)
            new = ops.minimum(ops.maximum(new, getattr(self, self._LOW[j])),
                              getattr(self, self._HIGH[j]))
            setattr(self, self._THETA[j], ops.where(update, new, theta[j]))
        zero = _zeros(z1a)
        return LawOutput((t1, t2), BacksteppingErrors((z1a, z1b), (al1, al2), (s1, s2),
                                                      (ald1, ald2)), zero, zero, zero)
