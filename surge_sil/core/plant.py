"""The plant G(s) = T(s)/(m s): exact zero-order-hold state space, stepped one sample at a time.

State x = [x_T (thruster realisation), v (surge speed)]; input u_tot = u + d held over each step;
output y = v. The optional nonlinear surge balance and actuator limits (off in the paper presets)
replace the exact ZOH step by RK4 on the same continuous model.
"""

from __future__ import annotations

import functools

import numpy as np

from surge_sil.core.config import ActuatorConfig, PlantConfig
from surge_sil.core.lti import StateSpace, sample_system, tf2ss


def thruster_state_space(config: PlantConfig) -> StateSpace:
    """Continuous realisation of the thruster T(s) (controllable canonical form)."""
    return tf2ss(np.asarray(config.thruster_num), np.asarray(config.thruster_den))


def plant_state_space(config: PlantConfig) -> StateSpace:
    """Continuous realisation of G(s) = T(s)/(m s): the thruster force integrated by the vehicle mass."""
    thruster = thruster_state_space(config)
    n = thruster.order
    a = np.zeros((n + 1, n + 1))
    a[:n, :n] = thruster.a
    a[n, :n] = thruster.c[0] / config.mass
    b = np.zeros((n + 1, 1))
    b[:n, 0] = thruster.b[:, 0]
    b[n, 0] = thruster.d[0, 0] / config.mass
    c = np.zeros((1, n + 1))
    c[0, n] = 1.0
    return StateSpace(a, b, c, np.zeros((1, 1)))


@functools.lru_cache(maxsize=64)
def sampled_plant(config: PlantConfig) -> StateSpace:
    """The linear plant's exact ZOH discretisation at its rate, kept per configuration (designs check it)."""
    return sample_system(plant_state_space(config), config.dt)


def plant_transfer_function(config: PlantConfig) -> tuple[np.ndarray, np.ndarray]:
    """G(s) as (num, den) polynomials, highest power first: num_T / (m s den_T)."""
    num = np.asarray(config.thruster_num, dtype=float)
    den = np.polymul(np.asarray(config.thruster_den, dtype=float), [config.mass, 0.0])
    return num, den


class Actuator:
    """Command-side limits of the thruster: rate limit, then deadband, then force saturation."""

    def __init__(self, config: ActuatorConfig, dt: float) -> None:
        self.config = config
        self.dt = dt
        self.previous: float | None = None

    def reset(self) -> None:
        """Forget the previous command (the rate limit starts afresh)."""
        self.previous = None

    def apply(self, command: float) -> float:
        """The force the thruster actually receives for a commanded ``command``."""
        cfg = self.config
        value = command
        if cfg.rate_limit > 0 and self.previous is not None:
            step = cfg.rate_limit * self.dt
            value = min(max(value, self.previous - step), self.previous + step)
        self.previous = value
        if cfg.deadband > 0 and abs(value) < cfg.deadband:
            value = 0.0
        if cfg.saturation_enabled:
            value = min(max(value, cfg.min_force), cfg.max_force)
        return value


class Plant:
    """G(s) stepped at a fixed rate; ``step(u_tot)`` holds u_tot over one period and returns y_{k+1}."""

    #: RK4 sub-steps per sample for the nonlinear model (thruster poles at |s| ~ 120 rad/s).
    RK4_SUBSTEPS = 8

    def __init__(self, config: PlantConfig) -> None:
        self.config = config
        self.dt = config.dt
        self.continuous = plant_state_space(config)
        self.discrete = sample_system(self.continuous, self.dt)
        self._a = self.discrete.a
        self._b = self.discrete.b[:, 0]
        self._c = self.discrete.c[0]
        self.actuator = Actuator(config.actuator, self.dt) if config.actuator.active else None
        self.state = np.zeros(self.continuous.order)
        self.steps = 0

    def reset(self) -> None:
        """Back to rest: zero state, sample 0."""
        self.state = np.zeros(self.continuous.order)
        self.steps = 0
        if self.actuator:
            self.actuator.reset()

    def output(self) -> float:
        """True surge speed y_k at the current sample [m/s]."""
        return float(self._c @ self.state)

    def step(self, command: float, disturbance: float = 0.0) -> float:
        """Advance one period with the command (after actuator limits) plus the disturbance held."""
        force = self.actuator.apply(command) if self.actuator else command
        u_tot = force + disturbance
        if self.config.nonlinear.enabled:
            self.state = self._rk4(self.state, u_tot)
        else:
            self.state = self._a @ self.state + self._b * u_tot
        self.steps += 1
        return self.output()

    def _derivative(self, x: np.ndarray, u_tot: float) -> np.ndarray:
        nl = self.config.nonlinear
        a, b = self.continuous.a, self.continuous.b[:, 0]
        dx = a @ x + b * u_tot
        v = x[-1]
        thrust = dx[-1] * self.config.mass  # T(s) output force from the linear model's last row
        dx[-1] = (thrust - nl.linear_drag * v - nl.quadratic_drag * v * abs(v)) / (
            self.config.mass + nl.added_mass
        )
        return dx

    def _rk4(self, x: np.ndarray, u_tot: float) -> np.ndarray:
        h = self.dt / self.RK4_SUBSTEPS
        for _ in range(self.RK4_SUBSTEPS):
            k1 = self._derivative(x, u_tot)
            k2 = self._derivative(x + 0.5 * h * k1, u_tot)
            k3 = self._derivative(x + 0.5 * h * k2, u_tot)
            k4 = self._derivative(x + h * k3, u_tot)
            x = x + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
        return x
