"""sitl.control: attitude laws and the position loop, checked on the simulated plant."""

import math

import numpy as np
import pytest

from sitl.control.attitude import AdtsmGains, ControllerKind, make_attitude_controller
from sitl.control.position import ReferenceShaper, sqrt_controller
from sitl.dynamics import QuadParams
from sitl.sim import GpsGrade, Sim, SimConfig
from sitl.study import metrics, simulate


@pytest.mark.parametrize("kind", list(ControllerKind))
def test_every_controller_pushes_back_against_an_error(kind):
    ctrl = make_attitude_controller(kind, QuadParams())
    u = ctrl.torque(np.array([0.2, -0.2, 0.5]), np.zeros(3), np.zeros(3), 0.0025)
    assert u[0] < 0 and u[1] > 0 and u[2] < 0


@pytest.mark.parametrize("kind", list(ControllerKind))
def test_every_controller_settles_the_nominal_step(kind):
    m = metrics(simulate(kind, "nominal", duration_s=4.0))
    assert max(m["settling_s"].values()) < 3.5, m
    assert max(m["sse_deg"].values()) < 0.1, m


def test_adtsm_gain_stays_in_its_band_and_adapts():
    tr = simulate("adtsm", "parametric", duration_s=2.0)
    g = AdtsmGains()
    assert np.nanmin(tr.gains) >= g.alpha_min[0] - 1e-12
    assert np.nanmax(tr.gains) <= g.alpha_max[0] + 1e-12
    assert np.nanmax(tr.gains) > g.alpha_min[0] + 0.05  # it did adapt during the reaching phase


def test_sqrt_controller_is_linear_then_sqrt():
    assert sqrt_controller(0.1, 1.0, 2.5) == pytest.approx(0.1)
    assert sqrt_controller(-20.0, 1.0, 2.5) == pytest.approx(-math.sqrt(2 * 2.5 * (20 - 1.25)))


def test_reference_shaper_respects_speed_and_accel_limits():
    sh = ReferenceShaper((0, 0, 0), speed_xy=5.0, accel_xy=2.5, jerk_xy=5.0)
    sh.set_position((20.0, 0.0, 0.0))
    vmax, prev, prev_acc, xmax = 0.0, 0.0, 0.0, 0.0
    for _ in range(50 * 12):
        pos, vel, acc = sh.update(0.02)
        vmax, xmax = max(vmax, vel[0]), max(xmax, pos[0])
        assert abs(vel[0] - prev) <= 2.5 * 0.02 + 1e-9
        assert abs(acc[0] - prev_acc) <= 5.0 * 0.02 + 1e-9
        prev, prev_acc = vel[0], acc[0]
    assert 4.8 < vmax <= 5.0 + 1e-9
    assert xmax < 20.1  # at most a few cm past the goal
    assert sh.pos[0] == pytest.approx(20.0, abs=0.01)


@pytest.mark.parametrize("kind", ["adtsm", "pid"])
def test_position_move_20m_arrives_within_a_realistic_time(kind):
    sim = Sim(SimConfig(controller=kind, gps=GpsGrade.NONE, imu_noise=False), np.random.default_rng(0))
    sim.arm()
    sim.start_flying()
    sim.shaper.set_position((0.0, 0.0, 10.0))
    for _ in range(400 * 12):
        sim.step()
    assert sim.pos_enu_m[2] == pytest.approx(10.0, abs=0.05)
    sim.shaper.set_position((20.0, 0.0, 10.0))
    t_arrive = None
    vmax = 0.0
    for k in range(400 * 15):
        sim.step()
        vmax = max(vmax, math.hypot(*sim.vel_enu_mps[:2]))
        if t_arrive is None and math.dist(sim.pos_enu_m, (20.0, 0.0, 10.0)) < 0.5:
            t_arrive = k / 400
    assert t_arrive is not None and 4.0 < t_arrive < 10.0  # ArduCopter measured 5.6 s (notes)
    assert vmax < 5.6  # WPNAV_SPEED 5 m/s


def test_hover_with_payload_wind_and_noise_stays_close():
    cfg = SimConfig(payload_kg=0.8, wind_enu_mps=(3.0, 0.0, 0.0), gust_sigma_mps=1.0, torque_dist_nm=(0.05, 0, 0))
    sim = Sim(cfg, np.random.default_rng(5))
    sim.arm()
    sim.start_flying()
    sim.shaper.set_position((0.0, 0.0, 8.0))
    err = []
    for k in range(400 * 20):
        sim.step()
        if k > 400 * 10:
            err.append(math.dist(sim.pos_enu_m, (0, 0, 8)))
    assert max(err) < 1.0
