"""Sensor models: Hall joint-angle sensors, MPU6050-like IMU in the head, ground-truth odometry.

Hall sensor:  theta_m = res * round((theta + n) / res),  res = 2 pi / 2^bits,  n ~ N(0, s_h^2)
Gyro z:       w_m = omega_head + b_g + n_g                                  (rad/s)
Accelerometer: f_m = R^T a_imu + b_a + n_a  (x forward, y left; m/s^2). The robot moves in a
horizontal plane, so gravity is along z and the x/y specific force equals the x/y acceleration
of the IMU point.
All noise comes from one numpy Generator seeded at construction / reset.
"""

from dataclasses import dataclass
import math

import numpy as np

from .params import SensorParams


@dataclass
class SensorReading:
    """One sample of every sensor.

    t (s); joint_angles (rad, quantised Hall readings); gyro_z (rad/s); accel (2,) specific
    force in base_link (m/s^2); odom_pose (x, y, psi) and odom_twist (vx, vy, omega in
    base_link) are noise-free ground truth of the head centre of mass.
    """

    t: float
    joint_angles: np.ndarray
    gyro_z: float
    accel: np.ndarray
    odom_pose: np.ndarray
    odom_twist: np.ndarray


class SensorModel:
    """Noise and quantisation of the robot's sensors."""

    def __init__(self, params: SensorParams, seed: int = 0) -> None:
        self.p = params
        self.res = 2.0 * math.pi / (2 ** params.hall_bits)
        self.reset(seed)

    def reset(self, seed: int) -> None:
        """Re-seed the noise generators: one stream per sensor (numpy SeedSequence.spawn), so
        a sensor's noise depends only on the seed and on how often that sensor was read (the
        sweep reads the Hall sensors alone, the simulator node every sensor, and both see the
        same joint angles)."""
        hall, gyro, accel = np.random.SeedSequence(seed).spawn(3)
        self.rng_hall = np.random.default_rng(hall)
        self.rng_gyro = np.random.default_rng(gyro)
        self.rng_accel = np.random.default_rng(accel)

    def hall(self, theta: np.ndarray) -> np.ndarray:
        """Quantised noisy joint angles (rad)."""
        z = self.rng_hall.standard_normal(np.shape(theta))
        if z.ndim == 1 and z.size <= 8:
            # A few joints as plain floats (numpy's per-call cost dominates on a handful of
            # elements); round() and np.round both round half to even: the same values.
            res, sigma = self.res, self.p.hall_noise
            try:
                return np.array([res * round((float(t) + sigma * float(e)) / res)
                                 for t, e in zip(theta, z)])
            except (ValueError, OverflowError):
                pass  # a NaN or inf angle: numpy's path below passes it through
        return self.res * np.round((theta + self.p.hall_noise * z) / self.res)

    def gyro(self, omega: float) -> float:
        """Gyro z reading (rad/s)."""
        return float(omega + self.p.gyro_bias
                     + self.p.gyro_noise * self.rng_gyro.standard_normal())

    def accel(self, acc_body: np.ndarray) -> np.ndarray:
        """Accelerometer x/y reading (m/s^2) from the true base_link acceleration."""
        return (acc_body + np.asarray(self.p.accel_bias)
                + self.p.accel_noise * self.rng_accel.standard_normal(2))

    def measure(self, t: float, theta: np.ndarray, omega: float, acc_body: np.ndarray,
                pose: np.ndarray, twist: np.ndarray) -> SensorReading:
        """Sample all sensors from ground truth."""
        return SensorReading(t, self.hall(theta), self.gyro(omega), self.accel(acc_body),
                             np.array(pose, dtype=float), np.array(twist, dtype=float))
