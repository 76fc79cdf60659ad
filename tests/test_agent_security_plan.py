"""A plan is checked on receipt (skynet.plan.Plan.validate, agent [site_limits]):
a NaN, an origin 10 km from the site, bounds larger than the configured ones,
positions outside them, times that do not increase, a missing uav and a
malformed schema are each refused naming the field; a real `skynet agent`
process answered such a plan by a fake RCU queryable (real Zenoh on
loopback) refuses to fly it and exits 2 with the field on stderr."""

from __future__ import annotations

import asyncio
import json
import sys

import numpy as np
import pytest

from agent import config as agent_config
from skynet import frames, keys
from skynet.config import ConfigError
from skynet.mesh import Mesh, MeshConfig
from skynet.plan import Plan, PlanError, SiteLimits, Trigger, UavPlan

SITE, MISSION = "s", "m"
ORIGIN = (-33.87601, 151.191182, 3.0)
LIMITS = SiteLimits(origin=ORIGIN, max_origin_offset_m=50.0, bounds_min_enu_m=(0.0, 0.0, 0.0),
                    bounds_max_enu_m=(101.0, 141.0, 20.0))


def tiny_plan(origin=ORIGIN, bounds_max=(101.0, 141.0, 20.0)) -> Plan:
    """Two UAVs flying 20 m north at 10 m in 10 s, inside the site of LIMITS."""
    t = np.linspace(0.0, 10.0, 11)
    centroid = np.column_stack([t, np.full_like(t, 50.0), 20.0 + 2.0 * t, np.full_like(t, 10.0),
                                np.zeros_like(t), np.full_like(t, 2.0), np.zeros_like(t),
                                np.full_like(t, np.pi / 2), np.zeros_like(t)])

    def uav(uid: int, dx: float) -> UavPlan:
        s = centroid[:, :7].copy()
        s[:, 1] += dx
        transfer = np.array([[0.0, 50.0 + dx, 10.0, 0.0], [5.0, 50.0 + dx, 20.0, 10.0]])
        return UavPlan(uid, uid - 1, (dx, 0.0, 0.0), s, (50.0 + dx, 10.0, 0.0), transfer,
                       (Trigger(5.0, (50.0 + dx, 30.0, 10.0), 0.0, 0.0, "pier", 8.0),))

    return Plan(MISSION, SITE, tuple(origin), 2.0, "theta-pso", 1, centroid[[0, -1], 1:4], centroid,
                (uav(1, -3.0), uav(2, 3.0)), (), {}, np.zeros(1), 1, 0.1, 1, {"feasible": True}, {}, {},
                bounds_min=(0.0, 0.0, 0.0), bounds_max=tuple(bounds_max), uav_radius_m=0.5,
                altitude=(7.0, 15.0))


def with_nan() -> str:
    d = tiny_plan().to_dict()
    d["uavs"][1]["samples"][4][3] = float("nan")
    return json.dumps(d)   # NaN is what Python's json writes and reads by default


def far_origin() -> str:
    # 10 km north of the site origin
    lat, lon, alt = frames.enu_to_geodetic([0.0, 10_000.0, 0.0], frames.Origin(*ORIGIN))
    return tiny_plan(origin=(float(lat), float(lon), float(alt))).to_json()


def big_bounds() -> str:
    return tiny_plan(bounds_max=(101.0, 141.0, 500.0)).to_json()


#: each bad plan and the field its refusal must name
BAD = {"nan": (with_nan, "uavs[1].samples[4][3]"),
       "origin 10 km away": (far_origin, "origin"),
       "bounds larger than configured": (big_bounds, "site_bounds.max")}


def test_a_plan_inside_the_limits_passes():
    tiny_plan().validate(LIMITS, 1)
    Plan.from_json(tiny_plan().to_json()).validate(LIMITS, 2)


@pytest.mark.parametrize("name", sorted(BAD))
def test_bad_plans_are_refused_naming_the_field(name):
    make, field = BAD[name]
    with pytest.raises(PlanError) as ei:
        Plan.from_json(make()).validate(LIMITS, 1)
    assert ei.value.field == field, str(ei.value)
    assert str(ei.value).startswith(f"plan {field}: ")


def test_positions_times_uav_and_schema_are_checked():
    d = tiny_plan().to_dict()
    d["uavs"][0]["samples"][3][2] = 500.0   # y 500 m: outside the 141 m site, inside no bound
    with pytest.raises(PlanError, match="outside the site limits") as ei:
        Plan.from_dict(d).validate(LIMITS, 1)
    assert ei.value.field == "uavs[0].samples[3]"
    d = tiny_plan().to_dict()
    d["centroid"]["samples"][5][0] = d["centroid"]["samples"][4][0]
    with pytest.raises(PlanError, match="does not come after") as ei:
        Plan.from_dict(d).validate()
    assert ei.value.field == "centroid.samples[5]"
    with pytest.raises(PlanError, match="no trajectory for uav3") as ei:
        tiny_plan().validate(LIMITS, 3)
    assert ei.value.field == "uavs"
    d = tiny_plan().to_dict()
    del d["uavs"]
    with pytest.raises(PlanError, match="missing") as ei:
        Plan.from_dict(d)
    assert ei.value.field == "uavs"
    for text, field in (("{}", "schema"), ("not json", "plan"), ("[1]", "plan")):
        with pytest.raises(PlanError) as ei:
            Plan.from_json(text)
        assert ei.value.field == field


def test_site_limits_config_is_checked_and_named(tmp_path):
    f = tmp_path / "a.toml"
    f.write_text(f'uav_id = 1\nsite = "s"\nmission = "m"\n[site_limits]\norigin = {list(ORIGIN)}\n'
                 'max_origin_offset_m = 30.0\nbounds_min_enu_m = [0.0, 0.0, 0.0]\n'
                 'bounds_max_enu_m = [101.0, 141.0, 20.0]\n')
    cfg = agent_config.load(f)
    assert cfg.site_limits.origin == ORIGIN and cfg.site_limits.max_origin_offset_m == 30.0
    f.write_text('uav_id = 1\nsite = "s"\nmission = "m"\n[site_limits]\nbounds_min_enu_m = [0.0, 0.0, 0.0]\n'
                 'bounds_max_enu_m = [1.0, 1.0, 1.0]\n')
    with pytest.raises(ConfigError, match="site_limits.*set origin too"):
        agent_config.load(f)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("name", sorted(BAD))
async def test_the_agent_refuses_to_fly_a_bad_plan_and_exits_2(name, spawn, free_ports, tmp_path):
    make, field = BAD[name]
    rcu_port, agent_port, ap_port = free_ports(3)
    text = make()
    served = []

    async def fake_rcu(key: str, payload: bytes) -> bytes:
        served.append(key)
        return text.encode()

    cfg = tmp_path / "agent.toml"
    cfg.write_text(
        f'uav_id = 1\nsite = "{SITE}"\nmission = "{MISSION}"\nplan_timeout_s = 60.0\n'
        f'[autopilot]\nurl = "tcp:127.0.0.1:{ap_port}"\nconnect_timeout_s = 5.0\n'
        f'[mesh]\nlisten = ["tcp/127.0.0.1:{agent_port}"]\nconnect = ["tcp/127.0.0.1:{rcu_port}"]\n'
        f'[photos]\nqueue_dir = "{tmp_path / "q"}"\n[log]\ndir = "{tmp_path / "logs"}"\n'
        f'[site_limits]\norigin = {list(ORIGIN)}\nmax_origin_offset_m = 50.0\n'
        f'bounds_min_enu_m = [0.0, 0.0, 0.0]\nbounds_max_enu_m = [101.0, 141.0, 20.0]\n')
    async with Mesh.open(MeshConfig(listen=(f"tcp/127.0.0.1:{rcu_port}",))) as rcu:
        rcu.queryable(keys.plan(SITE, MISSION), fake_rcu)
        p = spawn(sys.executable, "-m", "skynet", "agent", "--config", str(cfg))
        # starting Python, Zenoh and the plan query takes a few seconds; nothing listens on the
        # autopilot port, so an agent that accepted the plan fails later (exit 1, connect 5 s)
        rc = await asyncio.to_thread(p.popen.wait, 90)
    assert served, "the agent never asked for the plan"
    assert rc == 2, f"exit {rc}; stderr:\n{p.stderr}"
    assert f"plan refused: plan {field}: " in p.stderr, p.stderr
    assert "plans on skynet/s/plan/m are unauthenticated" in p.stderr, p.stderr
