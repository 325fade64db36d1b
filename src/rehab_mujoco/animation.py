"""An animated GIF of the arm (matplotlib's PillowWriter), no rclpy.

Left: the arm in its plane, the end effector tracing its path against the reference's.
Right: the same in joint space, where the paper's reference is a circle
(q_d = 0.14 [sin 0.5 t, cos 0.5 t] rad): in the plane that circle is a thin arc, since
both joints swing the tip nearly the same way."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from rehab_config.schema import RobotParams
from rehab_mujoco.robot_description import frame_origins

__all__ = ['write_arm_animation']


def write_arm_animation(t_s: np.ndarray, position_rad: np.ndarray, reference_rad: np.ndarray,
                        robot: RobotParams, path: str | Path, title: str,
                        window_s: float = 12.566370614359172, fps: int = 10) -> Path:
    """Animate the last ``window_s`` of a run (default one period of the paper's
    circle, 4 pi s) at ``fps`` frames per second of sim time.

    Parameters
    ----------
    t_s : (n,) array
        Tick times [s].
    position_rad, reference_rad : (n, 2) arrays
        Joint positions q and q_d [rad].
    """
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    from matplotlib.animation import FuncAnimation, PillowWriter

    dt = float(t_s[1] - t_s[0])
    start = max(0, len(t_s) - int(round(window_s / dt)))
    frames = list(range(start, len(t_s), max(1, int(round(1.0 / (fps * dt))))))
    tip = np.array([frame_origins(robot, q)[-1] for q in position_rad[start:]])
    ref_tip = np.array([frame_origins(robot, q)[-1] for q in reference_rad[start:]])
    reach = float(np.sum(robot.link_length_m))
    q, q_ref = position_rad[start:], reference_rad[start:]
    fig, (ax, joints) = plt.subplots(1, 2, figsize=(9, 4.2))
    ax.plot(ref_tip[:, 0], ref_tip[:, 1], 'k--', lw=1, label='reference')
    ax.set_aspect('equal')
    ax.set_xlim(-0.1, reach + 0.05)
    ax.set_ylim(-0.35, 0.45)
    ax.set(xlabel='x [m]', ylabel='y [m] (up)')
    ax.set_title('the arm in its plane', fontsize=9)
    joints.plot(q_ref[:, 0], q_ref[:, 1], 'k--', lw=1, label='reference q_d')
    joints.set_aspect('equal')
    span = 1.15 * float(np.max(np.abs(q_ref))) + 0.01
    joints.set(xlim=(-span, span), ylim=(-span, span), xlabel='q1 [rad]', ylabel='q2 [rad]')
    joints.set_title('joint space', fontsize=9)
    for a in (ax, joints):
        a.grid(alpha=0.3)
    arm_line, = ax.plot([], [], 'o-', color='tab:blue', lw=4, ms=6)
    tip_trace, = ax.plot([], [], color='tab:red', lw=1.2, label='end effector')
    joint_trace, = joints.plot([], [], color='tab:red', lw=1.2, label='q')
    joint_dot, = joints.plot([], [], 'o', color='tab:red', ms=5)
    clock = ax.text(0.02, 0.95, '', transform=ax.transAxes, fontsize=9)
    ax.legend(fontsize=7, loc='lower left')
    joints.legend(fontsize=7, loc='lower right')
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()

    def draw(k: int):
        points = [(0.0, 0.0), *frame_origins(robot, position_rad[k])[1:]]
        arm_line.set_data([p[0] for p in points], [p[1] for p in points])
        upto = k - start + 1
        tip_trace.set_data(tip[:upto, 0], tip[:upto, 1])
        joint_trace.set_data(q[:upto, 0], q[:upto, 1])
        joint_dot.set_data([q[upto - 1, 0]], [q[upto - 1, 1]])
        clock.set_text(f't = {t_s[k]:.1f} s')
        return arm_line, tip_trace, joint_trace, joint_dot, clock

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    FuncAnimation(fig, draw, frames=frames, blit=True).save(path, writer=PillowWriter(fps=fps))
    plt.close(fig)
    return path
