"""sitl.dynamics: equilibrium, mixing, conservation, parameters (numerical checks)."""

import math

import numpy as np
import pytest

from sitl import dynamics as dyn
from sitl.sim import GpsGrade, Sim, SimConfig


def test_hover_is_an_equilibrium_of_the_open_loop_plant():
    p = dyn.QuadParams()
    s = dyn.hover_state(p, (0.0, 0.0, 10.0), yaw_rad=0.3)
    cmd = np.full(4, p.hover_thrust_n / 4)
    pl = dyn.Plant(p)
    for _ in range(400):
        s = dyn.step(s, cmd, 1 / 400, p, plant=pl)
    assert np.allclose(s[0:3], [0, 0, 10], atol=1e-9)
    assert np.allclose(s[6:12], [0, 0, 0.3, 0, 0, 0], atol=1e-12)


def test_closed_loop_hover_drifts_less_than_1cm_in_10s():
    sim = Sim(SimConfig(gps=GpsGrade.NONE, imu_noise=False), np.random.default_rng(0))
    sim.arm()
    sim.start_flying()
    sim.shaper.set_position((0.0, 0.0, 5.0))
    for _ in range(int(12 * 400)):
        sim.step()
    p0 = np.array(sim.pos_enu_m)
    for _ in range(int(10 * 400)):
        sim.step()
    drift = np.linalg.norm(np.array(sim.pos_enu_m) - p0)
    assert drift < 0.01, drift
    assert abs(p0[2] - 5.0) < 0.02


def test_mixing_inverts_3_11():
    p = dyn.QuadParams()
    f = dyn.mix([0.1, -0.2, 0.05], 15.0, p)
    assert np.allclose(dyn.body_torques(f, p), [0.1, -0.2, 0.05])
    assert math.isclose(f.sum(), 15.0)


def test_saturated_mixer_keeps_thrust_and_limits():
    p = dyn.QuadParams()
    f = dyn.mix_saturated(5.0, 0.0, 2.0, 20.0, p)
    assert all(p.motor_min_n <= v <= p.motor_max_n for v in f)
    assert math.isclose(sum(f), 20.0, rel_tol=1e-9)
    assert dyn.body_torques(f, p)[0] > 0  # roll keeps its sign


def test_rotation_is_orthonormal_and_h_maps_euler_rates():
    att = np.array([0.2, -0.3, 1.1])
    r = dyn.rotation(att)
    assert np.allclose(r @ r.T, np.eye(3))
    w = np.array([0.3, -0.1, 0.7])
    assert np.allclose(dyn.h_matrix(att) @ dyn.euler_rates(att, w), w)


def test_torque_free_rotation_conserves_angular_momentum_and_energy():
    p = dyn.QuadParams(aero_friction=(0.0, 0.0, 0.0), rotor_inertia_kgm2=0.0, g_mps2=0.0,
                       drag_lin_kgps=0.0, drag_quad_kgpm=0.0)
    pl = dyn.Plant(p)
    s = [0.0] * 16
    s[9:12] = [0.5, 2.0, 0.3]  # tumble: gyroscopic coupling (3.7) at work
    inertia = p.inertia()

    def world_h(s):
        return dyn.rotation(s[6:9]) @ (inertia @ np.array(s[9:12]))

    h0, e0 = world_h(s), 0.5 * np.array(s[9:12]) @ inertia @ np.array(s[9:12])
    for _ in range(200):
        s = dyn.rk4_step_list(s, [0.0] * 4, 1e-3, pl)
    w = np.array(s[9:12])
    assert np.allclose(world_h(s), h0, atol=1e-6)
    assert math.isclose(0.5 * w @ inertia @ w, e0, rel_tol=1e-6)
    assert not np.allclose(w, [0.5, 2.0, 0.3])  # the rates did change


def test_solo_parameters_hover_time_and_payload():
    p = dyn.QuadParams()
    assert 20.0 <= dyn.hover_endurance_min(p) <= 25.0
    heavy = p.with_payload(dyn.PAYLOAD_MAX_KG)
    assert heavy.hover_thrust_n / (4 * p.motor_max_n) <= 0.7  # still controllable with 0.8 kg
    assert p.with_payload(1.5).hover_thrust_n / (4 * p.motor_max_n) > 0.85


def test_step_is_deterministic_and_wind_drags():
    p = dyn.QuadParams()
    s = dyn.hover_state(p, (0, 0, 10))
    cmd = np.full(4, p.hover_thrust_n / 4)
    a = dyn.step(s, cmd, 0.01, p, wind_enu_mps=np.array([5.0, 0, 0]))
    b = dyn.step(s, cmd, 0.01, p, wind_enu_mps=np.array([5.0, 0, 0]))
    assert np.array_equal(a, b) and a[3] > 0


def test_gusts_are_seeded():
    w1 = dyn.Wind((1, 0, 0), 2.0, rng=np.random.default_rng(3))
    w2 = dyn.Wind((1, 0, 0), 2.0, rng=np.random.default_rng(3))
    seq1 = [w1.update(0.02) for _ in range(500)]
    assert seq1 == [w2.update(0.02) for _ in range(500)]
    xs = np.array(seq1)[:, 0]
    assert 0.3 < xs.std() < 4.0 and abs(xs.mean() - 1.0) < 2.0


def test_table_3_2_is_scaled_and_symmetric():
    d = dyn.table_3_2_delta_inertia(dyn.QuadParams())
    assert np.allclose(d, d.T)
    assert d[0, 0] == pytest.approx(0.4825 * 8.85e-3)
    assert np.all(np.linalg.eigvalsh(dyn.QuadParams().inertia() + d) > 0)
