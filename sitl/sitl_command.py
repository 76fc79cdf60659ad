"""The handler of ``skynet sitl`` (parser: :mod:`sitl.cli`): build the vehicle from its arguments and
serve it until SIGTERM/SIGINT."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable

import numpy as np

from skynet.frames import Origin
from skynet.mcaplog import McapLogError
from skynet.secrets import SecretFileError, read_secret_file
from sitl.camera import camera_from_args
from sitl.camera_api import TriggeredCamera
from sitl.mavlink import EndpointError, serve
from sitl.mavlink.signing import KEY_LEN
from sitl.mavlink.px4_dialect import PX4_COMPANION_PORT, PX4_LOCAL_PORT
from sitl.px4_vehicle import PX4_DEFAULT_PARAMS, Px4Vehicle
from sitl.sim import GpsGrade, SimConfig
from sitl.truth import TruthLog
from sitl.vehicle import DEFAULT_PARAMS, Vehicle, VehicleConfig

#: ArduPilot SITL instance N listens on TCP 5760 + 10 N
BASE_PORT = 5760
PORT_STRIDE = 10
#: Exit codes: bad arguments, the endpoint could not start
EXIT_USAGE, EXIT_FAILED = 2, 1

CameraFactory = Callable[[argparse.Namespace, Origin, int], TriggeredCamera | None]


def _floats(text: str, n: tuple[int, ...], what: str) -> list[float]:
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        raise ValueError(f"{what} {text!r} is not a list of numbers") from None
    if len(vals) not in n:
        raise ValueError(f"{what} {text!r} needs {' or '.join(map(str, n))} numbers")
    return vals


def _params(items: list[str], known: dict[str, float]) -> dict[str, float]:
    """``--param NAME=VALUE`` items as overrides of the dialect's parameters ``known``."""
    params = {}
    for item in items:
        name, sep, value = item.partition("=")
        name = name.strip().upper()
        if not sep:
            raise ValueError(f"--param {item!r} is not NAME=VALUE")
        if name not in known:
            raise ValueError(f"--param {name!r} is not one of {', '.join(sorted(known))}")
        params[name] = float(value)
    return params


def build_vehicle(args: argparse.Namespace, camera_factory: CameraFactory | None = None) -> Vehicle:
    """The :class:`sitl.vehicle.Vehicle` described by parsed ``skynet sitl`` arguments.

    ``camera_factory(args, home, instance) -> TriggeredCamera | None``; default
    :func:`sitl.camera.camera_from_args` (a camera only with ``--camera-mission``)."""
    lat, lon, alt_amsl_m, heading = _floats(args.home, (4,), "--home")
    wind = _floats(args.wind, (2, 3), "--wind")
    speed, from_deg = wind[0], wind[1]
    gust = wind[2] if len(wind) == 3 else 0.0
    # blowing FROM from_deg: the air moves toward from_deg + 180
    to = math.radians(from_deg + 180.0)
    wind_enu = (speed * math.sin(to), speed * math.cos(to), 0.0)
    tdist = tuple(_floats(args.torque_dist, (3,), "--torque-dist"))
    px4 = getattr(args, "autopilot", "ardupilot") == "px4"
    params = _params(args.param, PX4_DEFAULT_PARAMS if px4 else DEFAULT_PARAMS)
    if not math.isfinite(args.geoid_separation_m):
        raise ValueError(f"--geoid-separation-m {args.geoid_separation_m} is not finite")
    home = Origin(lat, lon, alt_amsl_m)
    sim_cfg = SimConfig(controller=args.controller, wind_enu_mps=wind_enu, gust_sigma_mps=gust,
                        gps=GpsGrade(args.gps), payload_kg=args.payload, torque_dist_nm=tdist,
                        delta_inertia=args.inertia_uncertainty, imu_noise=args.imu_noise)
    sysid = args.sysid if args.sysid is not None else args.instance + 1
    cfg = VehicleConfig(sysid=sysid, home=home, geoid_separation_m=args.geoid_separation_m, heading_deg=heading,
                        ekf_delay_s=args.ekf_delay, rc_mode_switch=args.rc_mode_switch,
                        params=tuple(params.items()))
    vehicle = (Px4Vehicle if px4 else Vehicle)(cfg, sim_cfg, np.random.default_rng(args.seed))
    vehicle.camera = (camera_factory or camera_from_args)(args, home, args.instance)
    return vehicle


def run_sitl(args: argparse.Namespace) -> int:
    """``skynet sitl``: returns the exit code."""
    if args.speedup <= 0:
        print("skynet sitl: --speedup must be positive", file=sys.stderr)
        return EXIT_USAGE
    try:
        vehicle = build_vehicle(args)
    except (ValueError, KeyError) as exc:
        print(f"skynet sitl: {exc}", file=sys.stderr)
        return EXIT_USAGE
    key = None
    if args.signing_key_file is not None:
        try:
            key = read_secret_file(args.signing_key_file, size=KEY_LEN)
        except SecretFileError as exc:
            print(f"skynet sitl: --signing-key-file: {exc}", file=sys.stderr)
            return EXIT_USAGE
    outs, udp_local = list(args.out), 0
    if args.autopilot == "px4":
        # PX4 SITL's onboard link: UDP from 14580+I to the companion at 14540+I; no TCP server
        port = args.port
        companion = args.companion_port if args.companion_port is not None else PX4_COMPANION_PORT + args.instance
        outs.insert(0, f"udp:127.0.0.1:{companion}")
        udp_local = args.udp_local_port if args.udp_local_port is not None else PX4_LOCAL_PORT + args.instance
    else:
        port = args.port if args.port is not None else BASE_PORT + PORT_STRIDE * args.instance
    truth = None
    if args.truth_log is not None:
        try:
            truth = TruthLog(args.truth_log, vehicle.cfg.sysid)
        except McapLogError as exc:
            print(f"skynet sitl: --truth-log: {exc}", file=sys.stderr)
            return EXIT_USAGE
    try:
        return serve(vehicle, port=port, instance=args.instance, speedup=args.speedup, outs=outs,
                     signing_key=key, truth=truth, udp_local_port=udp_local)
    except EndpointError as exc:
        print(f"skynet sitl: {exc}", file=sys.stderr)
        return EXIT_FAILED
