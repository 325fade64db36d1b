#!/usr/bin/env python3
"""A straightforward implementation of the paper's equations: the yardstick of the
offline engine's speed (bench/benchmark_offline.py times it against simulate.py).

Output feedback, (40)-(43) with the dynamics (10), (66)-(70), written as one would from
the paper with numpy: M, C, G and J as 2x2 matrices, q'' by np.linalg.solve, classic
RK4 on the state vector, S(Z) = exp(-||Z - mu_k||^2 / eta^2) over all centres, W' =
-Gamma (S z2^T + sigma W) by explicit Euler, the observer discretized exactly
(scipy.linalg.expm, the newest sample held).  Parameters from config/ (the same file
as simulate.py), the same noise streams, the torque limit; no safety stops, end stops
or latency (none act in the paper's circle run).  It is independent of src/'s
arithmetic on purpose: the benchmark also reports how far its trajectory is from
simulate.py's, which shows both compute the same run.

    .venv/bin/python bench/paper_reference.py --duration 40 [--out trajectory.npz]
"""
from __future__ import annotations

import _venv  # noqa: F401  (re-executes in .venv/ before the imports below)
import argparse
import itertools
import sys
import time
from pathlib import Path

import numpy as np
import scipy.linalg

from rehab_config.schema import load_config


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='paper_reference.py',
                                     description=__doc__.split('\n')[0])
    parser.add_argument('--duration', type=float, default=40.0, metavar='S',
                        help='simulated seconds (default 40)')
    parser.add_argument('--seed', type=int, default=0, help='plant.seed (default 0)')
    parser.add_argument('--out', type=Path, metavar='NPZ', help='write t, q, dq, tau here')
    return parser


def parse_args(argv=None) -> argparse.Namespace:
    return build_parser().parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(argv)
    cfg = load_config(overrides={'/**': {'run': {
        'mode': 'output_feedback', 'scenario': 'circle', 'duration_s': args.duration,
        'settle_s': min(5.0, args.duration / 2.0)}}, 'plant': {'seed': args.seed}})
    start = time.perf_counter()
    robot, sc, uf, nn = cfg.robot, cfg.scenario, cfg.plant.user_force, cfg.controller.nn
    m1, m2 = robot.link_mass_kg
    l1, l2 = robot.link_length_m
    lc1, lc2 = robot.com_length_m
    i1, i2 = robot.inertia_kgm2
    g = robot.gravity_mps2
    dt, n = cfg.dt_s, cfg.ticks

    def mass(q):                                                   # (67)
        c2 = np.cos(q[1])
        m11 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * c2) + i1 + i2
        m12 = m2 * (lc2**2 + l1 * lc2 * c2) + i2
        return np.array([[m11, m12], [m12, m2 * lc2**2 + i2]])

    def coriolis(q, dq):                                           # (68)
        h = m2 * l1 * lc2 * np.sin(q[1])
        return np.array([[-h * dq[1], -h * (dq[0] + dq[1])], [h * dq[0], 0.0]])

    def gravity(q):                                                # (66), l_c1 in link 1
        return np.array([(m1 * lc1 + m2 * l1) * g * np.cos(q[0])
                         + m2 * lc2 * g * np.cos(q[0] + q[1]),
                         m2 * lc2 * g * np.cos(q[0] + q[1])])

    def jacobian(q):                                               # (69)-(70)
        return np.array([[-l1 * np.sin(q[0]) - l2 * np.sin(q[0] + q[1]),
                          -l2 * np.sin(q[0] + q[1])],
                         [l1 * np.cos(q[0]) + l2 * np.cos(q[0] + q[1]),
                          l2 * np.cos(q[0] + q[1])]])

    def dynamics(x, tau, f):                                       # (10) as x' = F(x)
        q, dq = x[:2], x[2:]
        rhs = tau - jacobian(q).T @ f - coriolis(q, dq) @ dq - gravity(q)
        return np.concatenate((dq, np.linalg.solve(mass(q), rhs)))

    # observer (40)-(41) per joint: pi' = A pi + B x1, exact discretization, x1 held
    eps = cfg.observer.epsilon
    phis, gammas = [], []
    for lam in cfg.observer.lambda1:
        block = np.zeros((3, 3))
        block[:2, :2] = np.array([[0.0, 1.0 / eps], [-1.0 / eps, -lam / eps]]) * dt
        block[:2, 2] = np.array([0.0, 1.0 / eps]) * dt
        e = scipy.linalg.expm(block)
        phis.append(e[:2, :2])
        gammas.append(e[:2, 2])

    centres = np.array(list(itertools.product((-nn.center_magnitude, nn.center_magnitude),
                                              repeat=8)))
    k1, k2 = np.diag(cfg.gain_set.k1), np.diag(cfg.gain_set.k2)
    gamma, sigma = np.asarray(nn.gamma), np.asarray(nn.sigma)
    limit = np.asarray(cfg.safety.torque_limit_nm)
    w = np.zeros((len(centres), 2))
    pi = np.zeros((2, 2))
    force_rng, position_rng = (np.random.default_rng(s)
                               for s in np.random.SeedSequence(cfg.plant.seed).spawn(2))
    x = np.concatenate((cfg.plant.initial_position_rad, cfg.plant.initial_velocity_radps))
    log_t, log_q, log_dq, log_tau = [], [], [], []
    for k in range(n):
        t = k * dt
        d = force_rng.normal(0.0, uf.noise_std_n) if uf.noise_std_n > 0.0 else 0.0
        f = (uf.bias_n + uf.sin_amplitude_n * np.sin(uf.frequency_radps * t)
             + uf.cos_amplitude_n * np.cos(uf.frequency_radps * t) + d)
        x1 = x[:2].copy()
        if cfg.plant.position_noise_std_rad > 0.0:
            x1 += position_rng.normal(0.0, cfg.plant.position_noise_std_rad, size=2)
        if k > 0:
            for j in range(2):
                pi[j] = phis[j] @ pi[j] + gammas[j] * x1[j]
        x2_hat = pi[:, 1] / eps
        arg = sc.frequency_radps * t + sc.phase_rad
        qd = sc.offset_rad + sc.amplitude_rad * np.sin(arg)
        dqd = sc.amplitude_rad * sc.frequency_radps * np.cos(arg)
        ddqd = -sc.amplitude_rad * sc.frequency_radps**2 * np.sin(arg)
        z1 = x1 - qd                                               # (14)-(16)
        alpha1 = -k1 @ z1 + dqd
        z2 = x2_hat - alpha1
        alpha1_dot = -k1 @ (x2_hat - dqd) + ddqd
        z = np.concatenate((x1, x2_hat, alpha1, alpha1_dot))
        s = np.exp(-np.sum((z - centres) ** 2, axis=1) / nn.eta_squared)
        tau = np.clip(-z1 - k2 @ z2 + w.T @ s, -limit, limit)      # (42)
        w = w + dt * (-(np.outer(s, z2) + sigma * w) * gamma)      # (43)
        log_t.append(t)
        log_q.append(x[:2].copy())
        log_dq.append(x[2:].copy())
        log_tau.append(tau)
        k1_ = dynamics(x, tau, f)                                  # RK4, tau and f held
        k2_ = dynamics(x + 0.5 * dt * k1_, tau, f)
        k3_ = dynamics(x + 0.5 * dt * k2_, tau, f)
        k4_ = dynamics(x + dt * k3_, tau, f)
        x = x + dt / 6.0 * (k1_ + 2 * k2_ + 2 * k3_ + k4_)
    q = np.array(log_q)
    t = np.array(log_t)
    arg = sc.frequency_radps * t[:, None] + sc.phase_rad
    error = q - (sc.offset_rad + sc.amplitude_rad * np.sin(arg))
    after = t >= cfg.run.settle_s
    rms = np.sqrt(np.mean(error[after] ** 2, axis=0))
    print(f'reference run: {n} ticks in {time.perf_counter() - start:.2f} s, rms error '
          f'after {cfg.run.settle_s:g} s {rms.tolist()} rad')
    if args.out is not None:
        np.savez(args.out, t_s=t, position_rad=q, velocity_radps=np.array(log_dq),
                 torque_nm=np.array(log_tau))
    return 0


if __name__ == '__main__':
    sys.exit(main())
