"""The virtual drone's rigid body: four rotors at their real positions and spin directions
driving a 6-DOF body, with a motor lag, the ground, and an optional test bench.

Frames (documented here once):
- world: x north, y west, z up (z up, as the paper's eq. (9) is written);
- body: x forward (nose), y left, z up: the raw axes of the navigation board's sensors
  (fact: ardrone2.md, "the raw axes are x forward, y left, z up").
Angles follow from the right-hand rule about the body axes: a positive roll (about +x) puts the
right wing down, a positive pitch (about +y, to the left) puts the nose down, a positive yaw
(about +z) turns the nose left. A rotor spinning clockwise seen from above pushes on the air with
a torque about -z, so the air turns the body the other way: a reaction torque about +z.
The attitude is a unit quaternion body -> world; the state is integrated with RK4.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..config import Motors, Vehicle
from . import facts


def thrust_curve(vehicle: Vehicle, motors: Motors | None = None):
    """PWM -> steady rotor speed (rad/s), and the thrust coefficient kf (N per (rad/s)^2).

    One curve: the configuration's [motors] table when it has one (F = thrust_k2 pwm^2 +
    thrust_k1 pwm, read by the firmware too; unverified: from the configuration), else rotor
    speed proportional to PWM (unverified: chosen) through the fact that the vehicle hovers at
    about PWM 330 (fact: ardrone2.md), with the configuration's kf and mass."""
    kf = vehicle.kf
    if motors is not None:

        def table_speed(pwm):
            f = np.maximum(
                motors.thrust_k2 * np.square(pwm) + motors.thrust_k1 * np.asarray(pwm), 0.0
            )
            return np.sqrt(f / kf)

        return table_speed, kf
    hover_thrust = vehicle.m * vehicle.g / 4.0
    omega_per_pwm = float(np.sqrt(hover_thrust / kf)) / facts.PWM_HOVER

    def speed(pwm):
        return omega_per_pwm * np.asarray(pwm, dtype=float)

    return speed, kf


def quat_mul(a, b):
    w1, x1, y1, z1 = a
    w2, x2, y2, z2 = b
    return np.array(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ]
    )


def rotation(q):
    """Body -> world rotation matrix of the unit quaternion q = (w, x, y, z)."""
    w, x, y, z = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def euler(q):
    """Roll, pitch, yaw (Z-Y-X) of q, in the frames above."""
    w, x, y, z = q
    roll = np.arctan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = np.arcsin(np.clip(2 * (w * y - z * x), -1.0, 1.0))
    yaw = np.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.array([roll, pitch, yaw])


def from_euler(roll, pitch, yaw):
    cr, sr = np.cos(roll / 2), np.sin(roll / 2)
    cp, sp = np.cos(pitch / 2), np.sin(pitch / 2)
    cy, sy = np.cos(yaw / 2), np.sin(yaw / 2)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


@dataclass
class Bench:
    """The test bench of the paper's section 4.2: position held, altitude held at `height` by
    a stiff mount, rotation free about the axes in `free` (0 roll, 1 pitch, 2 yaw).

    The mount is a spring and a damper (unverified: chosen; the paper gives no figures): a
    rigid one would leave the firmware's altitude loop, which keeps running on the bench, an
    error it can never remove, and its adaptation would wind up. At 300 N/m a newton of thrust
    moves the drone 3 mm."""

    height: float = 1.0
    free: tuple[int, ...] = (0, 1)
    stiffness: float = 300.0  # N/m
    damping: float = 15.0  # N s/m: about 0.7 of critical for 0.42 kg


@dataclass
class Plant:
    vehicle: Vehicle
    bench: Bench | None = None
    motors: Motors | None = None  # the configuration's [motors] table, if it has one
    p: np.ndarray = field(default_factory=lambda: np.zeros(3))
    v: np.ndarray = field(default_factory=lambda: np.zeros(3))
    q: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    w: np.ndarray = field(default_factory=lambda: np.zeros(3))  # body rates
    omega: np.ndarray = field(default_factory=lambda: np.zeros(4))  # rotor speeds, rad/s
    disturbance_torque: np.ndarray = field(default_factory=lambda: np.zeros(3))  # body, N m
    acc_world: np.ndarray = field(default_factory=lambda: np.zeros(3))
    on_ground: bool = True

    def __post_init__(self):
        veh = self.vehicle
        self.speed_of_pwm, self.kf = thrust_curve(veh, self.motors)
        self.J = np.diag([veh.Jx, veh.Jy, veh.Jz])
        self.J_inv = np.linalg.inv(self.J)
        a = veh.L / np.sqrt(2.0)  # L is centre to rotor axis; the rotors sit on the diagonals
        self.rotor_xy = np.array([[sx * a, sy * a] for sx, sy in facts.MOTOR_POSITION_SIGNS])
        # +1 for a counter-clockwise rotor (angular velocity +z), -1 for a clockwise one.
        self.spin = np.array([-1.0 if cw else 1.0 for cw in facts.MOTOR_CLOCKWISE])
        self.drag = np.array([veh.kx, veh.ky, veh.kz])
        self._rotor_x = self.rotor_xy[:, 0].tolist()
        self._rotor_y = self.rotor_xy[:, 1].tolist()
        self._spin = self.spin.tolist()
        if self.bench is not None:
            self.p = np.array([0.0, 0.0, self.bench.height])
            self.on_ground = False

    # -- forces ------------------------------------------------------------------------------
    def rotor_thrusts(self, omega):
        return self.kf * omega * omega

    def body_torque(self, thrusts):
        """Torque of the rotors on the body (body frame): arm x thrust, and the reaction of
        each rotor's drag, f * thrust about +z for a clockwise rotor (configuration's f)."""
        x, y = self.rotor_xy[:, 0], self.rotor_xy[:, 1]
        roll = np.sum(y * thrusts)
        pitch = -np.sum(x * thrusts)
        yaw = np.sum(-self.spin * self.vehicle.f * thrusts)
        return np.array([roll, pitch, yaw])

    def _derivative(self, s, thrusts, h_rotor, tau_ext):
        """d/dt of the state s = (px, py, pz, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz), plain
        floats (this runs 1600 times per simulated second)."""
        veh = self.vehicle
        _, _, _, vx, vy, vz, qw, qx, qy, qz, wx, wy, wz = s
        T = thrusts[0] + thrusts[1] + thrusts[2] + thrusts[3]
        # Thrust along body z, in the world: the third column of R(q), times T.
        fx = 2 * (qx * qz + qw * qy) * T - self.drag[0] * vx
        fy = 2 * (qy * qz - qw * qx) * T - self.drag[1] * vy
        fz = (1 - 2 * (qx * qx + qy * qy)) * T - self.drag[2] * vz
        if self.bench is not None:  # the mount: x and y held, z on its spring
            b = self.bench
            fx = fy = 0.0
            fz -= b.stiffness * (s[2] - b.height) + b.damping * vz
        m = veh.m
        ax, ay, az = fx / m, fy / m, fz / m - veh.g
        tx, ty, tz = self._rotor_torque
        tx += tau_ext[0]
        ty += tau_ext[1]
        tz += tau_ext[2]
        Jx, Jy, Jz = veh.Jx, veh.Jy, veh.Jz
        hx, hy, hz = Jx * wx, Jy * wy, Jz * wz + h_rotor
        # Euler's equation: J dw = tau - w x (J w + h_rotors)
        dwx = (tx - (wy * hz - wz * hy)) / Jx
        dwy = (ty - (wz * hx - wx * hz)) / Jy
        dwz = (tz - (wx * hy - wy * hx)) / Jz
        dqw = 0.5 * (-qx * wx - qy * wy - qz * wz)
        dqx = 0.5 * (qw * wx + qy * wz - qz * wy)
        dqy = 0.5 * (qw * wy - qx * wz + qz * wx)
        dqz = 0.5 * (qw * wz + qx * wy - qy * wx)
        return (vx, vy, vz, ax, ay, az, dqw, dqx, dqy, dqz, dwx, dwy, dwz)

    # -- integration -------------------------------------------------------------------------
    def step(self, dt, pwm):
        """Advance dt seconds with the four board motors at `pwm` (held over the step)."""
        if (
            self.on_ground
            and not pwm.any()
            and not self.omega.any()
            and not self.disturbance_torque.any()
        ):
            self.acc_world = np.zeros(3)
            return  # resting on the ground, motors stopped: nothing moves
        target = self.speed_of_pwm(pwm)
        # First-order motor lag, exact over the step; a rotor slower than 1e-3 rad/s is stopped.
        decay = math.exp(-dt / facts.MOTOR_TAU_S)
        omega = self.omega = np.where(
            np.abs(target + (self.omega - target) * decay) < 1e-3,
            0.0,
            target + (self.omega - target) * decay,
        )
        o = omega.tolist()
        kf = self.kf
        thrusts = [kf * x * x for x in o]
        x, y = self._rotor_x, self._rotor_y
        sp = self._spin
        fy = self.vehicle.f
        self._rotor_torque = [
            sum(y[i] * thrusts[i] for i in range(4)),
            -sum(x[i] * thrusts[i] for i in range(4)),
            sum(-sp[i] * fy * thrusts[i] for i in range(4)),
        ]
        h_rotor = self.vehicle.Jr * sum(sp[i] * o[i] for i in range(4))
        tau = self.disturbance_torque.tolist()
        s0 = [*map(float, self.p), *map(float, self.v), *map(float, self.q), *map(float, self.w)]
        f = self._derivative
        k1 = f(s0, thrusts, h_rotor, tau)
        k2 = f([a + 0.5 * dt * b for a, b in zip(s0, k1)], thrusts, h_rotor, tau)
        k3 = f([a + 0.5 * dt * b for a, b in zip(s0, k2)], thrusts, h_rotor, tau)
        k4 = f([a + dt * b for a, b in zip(s0, k3)], thrusts, h_rotor, tau)
        s1 = np.array(
            [a + dt / 6 * (b + 2 * c + 2 * d + e) for a, b, c, d, e in zip(s0, k1, k2, k3, k4)]
        )
        p, v, q, w = s1[0:3], s1[3:6], s1[6:10], s1[10:13]
        q = q / np.linalg.norm(q)
        acc = (v - self.v) / dt
        if self.bench is not None:
            p = np.array([0.0, 0.0, p[2]])
            v = np.array([0.0, 0.0, v[2]])
            acc = np.array([0.0, 0.0, acc[2]])
            held = [i for i in range(3) if i not in self.bench.free]
            if held:
                w = w.copy()
                w[held] = 0.0
                if 2 in held:  # hold the heading: remove the yaw of q
                    r, pch, _ = euler(q)
                    q = from_euler(r, pch, 0.0)
        elif p[2] <= 0.0:
            # The ground: no sinking; while the rotors carry less than the weight, friction
            # holds the drone still and level.
            if sum(thrusts) < self.vehicle.m * self.vehicle.g:
                p, v, w, acc = np.array([p[0], p[1], 0.0]), np.zeros(3), np.zeros(3), np.zeros(3)
                q = from_euler(0.0, 0.0, euler(q)[2])
            else:
                p = np.array([p[0], p[1], 0.0])
                v = np.array([v[0], v[1], max(v[2], 0.0)])
            self.on_ground = True
        else:
            self.on_ground = False
        self.p, self.v, self.q, self.w, self.acc_world = p, v, q, w, acc

    # -- sensing -----------------------------------------------------------------------------
    def specific_force_body(self):
        """What an accelerometer measures, in the body frame: acceleration minus gravity."""
        R = rotation(self.q)
        return R.T @ (self.acc_world + np.array([0.0, 0.0, self.vehicle.g]))

    def height(self):
        """The sonar's range: straight down from the body to the ground (level floor)."""
        R = rotation(self.q)
        down = R[2, 2]  # cosine of the tilt
        return self.p[2] / down if down > 0.1 else float("inf")

    def attitude(self):
        return euler(self.q)
