"""Controller designs by exact algebra: closed loops equal M and Q, poles/zeros, discretisation, registry."""

from __future__ import annotations

import dataclasses
import importlib.metadata
import math
import os
import sys
import textwrap

import numpy as np
import pytest

from surge_sil.core.config import ControllerSpec, load_config
from surge_sil.core.controllers import (
    METHODS,
    available_laws,
    design,
    design_law,
    discretize,
    law_parameters,
)
from surge_sil.core.controllers.imc import imc_filter
from surge_sil.core.controllers.mrc import reference_model
from surge_sil.core.errors import DesignError, UnknownNameError
from surge_sil.core.laws import BUILTIN_LAWS, plugin_entries
from surge_sil.core.lti import sampled_store, use_sampled_cache
from surge_sil.core.plant import Plant, plant_transfer_function, sampled_plant
from surge_sil.core.sampled_cache import SampledCache
from surge_sil.core.scenarios import exogenous
from surge_sil.core.simulate import simulate, stepwise_response

OMEGA = np.logspace(-3, 3, 400)


@pytest.fixture(scope="module")
def config():
    return load_config()


def loop_response(ctrl, plant):
    num, den = plant_transfer_function(plant)
    s = 1j * OMEGA
    loop = ctrl(s) * np.polyval(num, s) / np.polyval(den, s)
    return loop / (1 + loop)


@pytest.mark.parametrize("preset", ["mrc", "mrc_r"])
def test_mrc_closed_loop_is_the_reference_model(config, preset):
    spec = config.controller(preset)
    m_num, m_den = reference_model(spec.params["zeta"], spec.params["wn"], spec.params["tau_f"])
    target = np.polyval(m_num, 1j * OMEGA) / np.polyval(m_den, 1j * OMEGA)
    closed = loop_response(design(spec, config.plant), config.plant)
    assert np.max(np.abs(closed - target) / np.abs(target)) <= 1e-9


def test_imc_closed_loop_is_the_filter(config):
    spec = config.controller("imc")
    q_num, q_den = imc_filter(spec.params["lambda"], int(spec.params["order"]))
    target = np.polyval(q_num, 1j * OMEGA) / np.polyval(q_den, 1j * OMEGA)
    closed = loop_response(design(spec, config.plant), config.plant)
    assert np.max(np.abs(closed - target) / np.abs(target)) <= 1e-9


def test_mrc_poles_zeros_and_feedthrough(config):
    ctrl = design(config.controller("mrc"), config.plant)
    zeta, wn, tau = 0.9, 5.5, 0.1
    expected_poles = np.concatenate(
        [
            np.roots(config.plant.thruster_num),
            np.roots([tau, 1 + 2 * zeta * wn * tau, 2 * zeta * wn + wn**2 * tau]),
        ]
    )
    assert np.allclose(np.sort_complex(ctrl.poles), np.sort_complex(expected_poles), rtol=1e-9)
    assert np.allclose(
        np.sort_complex(ctrl.zeros), np.sort_complex(np.roots(config.plant.thruster_den)), rtol=1e-9
    )
    assert ctrl.high_frequency_gain == pytest.approx(2 * wn**2 / (330.8 * tau), rel=1e-12)
    assert ctrl.high_frequency_gain == pytest.approx(1.829, abs=5e-4)


def test_imc_is_fourth_order_where_numerical_minreal_is_not(config):
    ctrl = design(config.controller("imc"), config.plant)
    assert ctrl.num.size - 1 == 4 and ctrl.den.size - 1 == 4
    control = pytest.importorskip("control")
    num, den = plant_transfer_function(config.plant)
    g = control.tf(num, den)
    q = control.tf(*imc_filter(0.2, 3))
    numeric = control.minreal(q / ((1 - q) * g), verbose=False)
    assert len(numeric.poles()) > 4  # SPEC §4: minreal leaves a higher order than the exact algebra


def test_pid_transfer_function_and_realisation(config):
    spec = config.controller("pid_pso")
    ctrl = design(spec, config.plant)
    kp, ki, kd, tf = (spec.params[k] for k in ("kp", "ki", "kd", "tf"))
    s = 1j * OMEGA
    assert np.allclose(ctrl(s), kp + ki / s + kd * s / (1 + tf * s), rtol=1e-12)
    r = ctrl.realisation
    realised = np.array([(r.c @ np.linalg.solve(x * np.eye(r.order) - r.a, r.b) + r.d)[0, 0] for x in s])
    assert np.allclose(realised, ctrl(s), rtol=1e-10)
    assert ctrl.integrator_state == 0


@pytest.mark.parametrize("preset", ["mrc", "imc", "pid_woa"])
def test_tustin_converges_to_continuous_as_rate_rises(config, preset):
    ctrl = design(config.controller(preset), config.plant)
    omega = np.array([0.5, 2.0, 10.0])
    errors = []
    for dt in (0.02, 0.005, 0.00125):
        law = discretize(ctrl, dt, "tustin").system
        z = np.exp(1j * omega * dt)
        discrete = np.array(
            [(law.c @ np.linalg.solve(zz * np.eye(law.order) - law.a, law.b) + law.d)[0, 0] for zz in z]
        )
        errors.append(np.max(np.abs(discrete - ctrl(1j * omega)) / np.abs(ctrl(1j * omega))))
    assert errors[0] > errors[1] > errors[2]
    assert errors[1] / errors[2] == pytest.approx(16, rel=0.25)  # second order in dt
    assert errors[2] < 1e-3


@pytest.mark.parametrize("method", ["zoh", "matched"])
def test_other_discretisations_keep_low_frequency_gain(config, method):
    ctrl = design(config.controller("mrc"), config.plant)
    law = discretize(ctrl, 0.005, method).system
    dc_discrete = (law.c @ np.linalg.solve(np.eye(law.order) - law.a, law.b) + law.d)[0, 0]
    assert dc_discrete == pytest.approx(ctrl(0.0), rel=1e-6)


@pytest.mark.parametrize("preset", ["mrc", "mrc_r", "imc"])
def test_matched_law_is_the_pole_zero_map_to_rounding(config, preset):
    """C_d(z) = K·Π(z − e^{zT})·(z + 1)^(n−m) / Π(z − e^{pT}), K matching C(0), evaluated from the roots."""
    ctrl, dt = design(config.controller(preset), config.plant), 0.005
    law = discretize(ctrl, dt, "matched").system
    zeros, poles = ctrl.zeros, ctrl.poles
    gain = ctrl(0.0) * np.prod(-np.expm1(poles * dt)) / np.prod(-np.expm1(zeros * dt))
    gain /= 2.0 ** (poles.size - zeros.size)
    z = np.exp(1j * np.logspace(-3, np.log10(0.9 * np.pi), 60))
    expected = np.array(
        [gain * np.prod(x - np.exp(zeros * dt)) * (x + 1) ** (poles.size - zeros.size) for x in z]
    ) / np.array([np.prod(x - np.exp(poles * dt)) for x in z])
    realised = np.array(
        [(law.c @ np.linalg.solve(x * np.eye(law.order) - law.a, law.b) + law.d)[0, 0] for x in z]
    )
    assert np.max(np.abs(realised - expected) / np.abs(expected)) <= 1e-11


def test_matched_pid_keeps_integral_gain(config):
    spec = config.controller("pid_de")
    law = discretize(design(spec, config.plant), 0.005, "matched").system
    z = np.exp(1j * 1e-4 * 0.005)
    response = (law.c @ np.linalg.solve(z * np.eye(law.order) - law.a, law.b) + law.d)[0, 0]
    assert abs(response) * 1e-4 == pytest.approx(spec.params["ki"], rel=1e-3)


@pytest.mark.parametrize("method", METHODS)
def test_the_controller_nodes_laws_step_as_the_offline_sampled_simulation(config, tmp_path, method):
    """ControllerNode.build_law (its sampled cache on: a miss, then a hit) stepped = simulate(sampled)."""
    rclpy = pytest.importorskip("rclpy")
    from rclpy.context import Context
    from rclpy.parameter import Parameter

    from surge_sil.nodes.controller_node import ControllerNode

    context, previous = Context(), sampled_store()
    rclpy.init(args=[], context=context, domain_id=int(os.environ.get("ROS_DOMAIN_ID", "0")))
    use_sampled_cache(SampledCache(tmp_path))
    try:
        node = ControllerNode(
            context=context, parameter_overrides=[Parameter("discretization", value=method)]
        )
        try:
            laws = {
                preset: [node.build_law(preset, "", {}, method) for _ in "ab"]
                for preset in config.controllers
            }
        finally:
            node.destroy_node()
    finally:
        use_sampled_cache(previous)
        context.try_shutdown()
    for preset, (miss, hit) in laws.items():
        for name in ("a", "b", "c", "d"):
            assert np.array_equal(getattr(miss.system, name), getattr(hit.system, name)), (preset, name)
        offline = simulate(config, "noise_wave", preset, mode="sampled", seed=3, method=method, duration=2.0)
        ex = exogenous(config.scenario("noise_wave"), config.plant.dt, [3], offline.t.size)
        y, u = stepwise_response(Plant(config.plant), hit, ex)
        assert np.max(np.abs(y - offline.y[0])) <= 1e-11 * np.ptp(y), preset
        assert np.max(np.abs(u - offline.u[0])) <= 1e-11 * np.ptp(u), preset


def test_discrete_step_matches_state_space_and_bumpless_switch(config):
    law = discretize(design(config.controller("mrc"), config.plant), 0.005)
    errors = np.sin(np.arange(50) * 0.3)
    outputs = [law.step(e) for e in errors]
    assert all(math.isfinite(u) for u in outputs)
    other = discretize(design(config.controller("pid_de"), config.plant), 0.005)
    other.bumpless_from(outputs[-1], 0.25)
    assert other.compute(0.25) == pytest.approx(outputs[-1], rel=1e-12)
    imc = discretize(design(config.controller("imc"), config.plant), 0.005)
    imc.bumpless_from(outputs[-1], 0.25)
    assert imc.compute(0.25) == pytest.approx(outputs[-1], rel=1e-12)


def test_compute_does_not_change_state_and_hold_freezes_it(config):
    law = discretize(design(config.controller("pid_pso"), config.plant), 0.005)
    law.step(1.0)
    before = law.state.copy()
    law.compute(3.0)
    law.commit(3.0, 0.0, hold=True)
    assert np.array_equal(before, law.state)


@pytest.mark.parametrize(
    ("law", "params", "fragment"),
    [
        ("mrc", {"zeta": 0.9, "wn": -1.0, "tau_f": 0.1}, "wn must be > 0"),
        ("mrc", {"zeta": 0.9, "wn": 5.5, "tau_f": 0.0}, "tau_f must be > 0"),
        ("imc", {"lambda": 0.0, "order": 3}, "lambda must be > 0"),
        ("imc", {"lambda": 0.2, "order": 2}, "improper"),
        ("pid", {"kp": 1.0, "ki": 0.0, "kd": 0.0, "tf": -1.0}, "tf must be > 0"),
        ("pid", {"kp": 1.0, "bogus": 1.0}, "unknown parameter"),
    ],
)
def test_bad_designs_are_refused(config, law, params, fragment):
    with pytest.raises(DesignError, match=fragment):
        design_law(law, params, config.plant)


def test_unstable_closed_loop_is_refused(config):
    """A PID with a huge derivative gain and a fast filter destabilises the loop (checked by its roots)."""
    with pytest.raises(DesignError, match="closed loop is unstable"):
        design_law("pid", {"kp": 1000.0, "ki": 1000.0, "kd": 1000.0, "tf": 0.005}, config.plant)


def test_unstable_sampled_loop_is_refused_with_its_radius(config):
    """A loop stable in continuous time but not at the plant's rate with the method used is refused."""
    ctrl = design(config.controller("mrc"), config.plant)
    for rate, method, radius in ((0.5, "tustin", "2.384"), (2.0, "zoh", "1.068")):
        plant = dataclasses.replace(config.plant, rate_hz=rate)
        with pytest.raises(DesignError) as unstable:
            discretize(ctrl, plant.dt, method, plant=sampled_plant(plant))
        assert str(unstable.value) == (
            f"mrc: sampled closed loop is unstable at plant.rate_hz {rate:g} Hz with {method} "
            f"(poles' radius {radius}; stable needs < 1)"
        )
    slow = dataclasses.replace(config.plant, rate_hz=2.0)
    assert discretize(ctrl, slow.dt, "tustin", plant=sampled_plant(slow)).method == "tustin"  # zoh only
    fast = dataclasses.replace(config.plant, rate_hz=5.0)
    assert all(discretize(ctrl, fast.dt, m, plant=sampled_plant(fast)) for m in ("tustin", "zoh", "matched"))


def test_non_minimum_phase_plant_cannot_be_inverted(config):
    plant = dataclasses.replace(config.plant, thruster_num=(330.8, -16550.0, 5854.0))
    with pytest.raises(DesignError, match="cannot be inverted"):
        design(config.controller("mrc"), plant)


def test_unknown_law_lists_valid_ones(config):
    with pytest.raises(UnknownNameError, match="valid: imc, mrc, pid"):
        design(ControllerSpec("x", "lqr", {}), config.plant)
    assert law_parameters("mrc") == {k: law_parameters("mrc")[k] for k in ("zeta", "wn", "tau_f")}


def test_the_law_table_names_exactly_what_each_designer_takes(config):
    """core.laws (read by config and the nodes without design code) agrees with the designers."""
    for spec in config.controllers.values():
        assert set(design(spec, config.plant).params) == set(law_parameters(spec.law)), spec.name
    assert {spec.law for spec in config.controllers.values()} == set(BUILTIN_LAWS)


def _install_gain_law(directory) -> None:
    """A real distribution (module and dist-info) in ``directory`` registering law 'gain'."""
    package = directory / "gain_law.py"
    package.write_text(
        textwrap.dedent("""
        import numpy as np
        from surge_sil.core.controllers.base import ContinuousController
        from surge_sil.core.lti import StateSpace
        PARAMETERS = {"k": "pure gain"}
        def design(params, plant):
            k = float(params["k"])
            empty = StateSpace(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[k]]))
            return ContinuousController("gain", {"k": k}, np.array([k]), np.array([1.0]), empty)
    """)
    )
    info = directory / "gain_law-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: gain-law\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text("[surge_sil.controllers]\ngain = gain_law:design\n")


def test_third_party_law_plugs_in_by_entry_point(tmp_path, monkeypatch, config):
    """A real installed distribution (dist-info on sys.path) registering a law in surge_sil.controllers."""
    _install_gain_law(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "gain_law", raising=False)
    assert "gain" in available_laws()
    ctrl = design(ControllerSpec("p", "gain", {"k": 40.0}), config.plant)
    law = discretize(ctrl, 0.005)
    assert law.step(0.5) == pytest.approx(20.0)


def test_entry_points_are_read_once_until_a_distribution_is_installed(tmp_path, monkeypatch):
    """The scan opens every installed distribution: once per state of sys.path, again after an install."""
    scans = []
    scan = importlib.metadata.entry_points
    monkeypatch.setattr(importlib.metadata, "entry_points", lambda **kw: scans.append(kw) or scan(**kw))
    monkeypatch.syspath_prepend(str(tmp_path))
    first = plugin_entries()
    assert plugin_entries() == first and len(scans) == 1
    assert "gain" not in [entry.name for entry in first]
    _install_gain_law(tmp_path)  # into a directory already on sys.path: its mtime changes
    assert "gain" in [entry.name for entry in plugin_entries()] and len(scans) == 2
