"""``skynet sitl`` (a simulated 3DR Solo speaking ArduCopter MAVLink) and ``skynet attitude-study``.

Camera extension point: if the module ``sitl.camera`` defines

    add_arguments(parser: argparse.ArgumentParser) -> None
    camera_from_args(args: argparse.Namespace, home: skynet.frames.Origin, instance: int) -> Camera | None

then ``skynet sitl`` calls the first when it builds its parser and the second when it builds the
vehicle, and attaches the returned object (see :class:`sitl.mavlink.Camera`) as ``vehicle.camera``.
Keep ``sitl.camera``'s top-level imports light: it is imported by ``skynet --help``.
Programmatic users pass ``camera_factory`` to :func:`build_vehicle` instead.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable

DEFAULT_HOME = "-35.363261,149.165230,584,0"  # ArduPilot SITL's default home (CMAC), heading deg


def _camera_module():
    try:
        return importlib.import_module("sitl.camera")
    except ModuleNotFoundError as exc:
        if exc.name == "sitl.camera":
            return None
        raise


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "sitl", help="simulated 3DR Solo with ArduCopter-compatible MAVLink on tcp:127.0.0.1:5760+10*N",
        description="One simulated vehicle per process. Serves MAVLink 2 on TCP 127.0.0.1:5760+10*N (several "
                    "clients at once) and prints 'sitl N ready tcp:127.0.0.1:PORT' when listening. All timing "
                    "(EKF delay, failsafe timeouts, DISARM_DELAY, time_boot_ms) runs in simulated time.")
    p.add_argument("-I", "--instance", type=int, default=0, help="instance N: TCP port 5760+10*N, sysid N+1")
    p.add_argument("--home", default=DEFAULT_HOME, metavar="LAT,LON,ALT,HEADING",
                   help="home: latitude, longitude (WGS84 deg), altitude m (reported as AMSL; also the height of the "
                        "skynet.frames.Origin, there is no geoid model), heading deg from north (default %(default)s)")
    p.add_argument("--speedup", type=float, default=1.0, metavar="K", help="simulate K times faster than real time")
    p.add_argument("--controller", default="adtsm", choices=["adtsm", "aqcsm", "smc", "atsm", "pid"],
                   help="attitude controller (default %(default)s)")
    p.add_argument("--wind", default="0,0", metavar="SPEED,FROM_DEG[,GUST]",
                   help="steady wind speed m/s, direction it blows from (deg from north), optional gust sigma m/s")
    p.add_argument("--seed", type=int, default=0, help="seed of the simulation's random generator")
    p.add_argument("--out", action="append", default=[], metavar="udp:HOST:PORT",
                   help="extra UDP output (repeatable); inbound packets on it are served too")
    p.add_argument("--port", type=int, default=None, help="override the TCP port (tests)")
    p.add_argument("--sysid", type=int, default=None, help="MAVLink system id (default N+1)")
    p.add_argument("--ekf-delay", type=float, default=5.0, metavar="SECONDS",
                   help="simulated seconds until the EKF has a position and arming is allowed (default 5)")
    p.add_argument("--no-rc-mode-switch", dest="rc_mode_switch", action="store_false",
                   help="do not emulate the RC mode channel switching to STABILIZE ~2 s after boot")
    p.add_argument("--gps", default="rtk", choices=["rtk", "gps", "none"],
                   help="position noise: rtk ~2 cm (default, the thesis's M8P), gps ~1.5 m, none")
    p.add_argument("--payload", type=float, default=0.0, metavar="KG", help="extra payload mass (Solo max 0.8)")
    p.add_argument("--torque-dist", default="0,0,0", metavar="X,Y,Z", help="constant body torque N m in flight")
    p.add_argument("--inertia-uncertainty", action="store_true",
                   help="add the inertia uncertainty of thesis Table 3.2 (as fractions of the nominal inertia)")
    p.add_argument("--no-imu-noise", dest="imu_noise", action="store_false",
                   help="perfect attitude and gyro measurements (default: 0.05 deg / 0.2 deg/s white noise)")
    p.add_argument("--signing-key-file", default=None, metavar="PATH",
                   help="MAVLink 2 signing: a 32-byte raw key file, mode 0600 or stricter. Outgoing packets are "
                        "signed and incoming ones that are unsigned or badly signed are ignored, as ArduPilot "
                        "does (RADIO_STATUS excepted); see docs/signing.md. SETUP_SIGNING also installs a key")
    p.add_argument("--truth-log", default=None, metavar="PATH.mcap",
                   help="write the simulated vehicle's true state (20 Hz of sim time, wall-clock stamped) to an "
                        "MCAP file, topic /sitl/truth (see sitl/truth.py); the loopback's report takes its "
                        "separation and clearance from it")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE",
                   help="set an ArduCopter parameter at boot, e.g. FS_GCS_ENABLE=1 (repeatable)")
    cam = _camera_module()
    if cam is not None and hasattr(cam, "add_arguments"):
        cam.add_arguments(p)
    p.set_defaults(func=_sitl)

    s = subparsers.add_parser("attitude-study", help="reproduce thesis section 3.6: controller step responses",
                              description="Step to (-10, 10, 45) deg for AdTSM, AQCSM, SMC, ATSM and PID in the "
                                          "nominal, disturbance and parametric scenarios; prints a table (or "
                                          "--json) and writes PNG plots.")
    s.add_argument("--out", default="attitude-study", metavar="DIR", help="directory for the plots")
    s.add_argument("--json", action="store_true", help="print the result as one JSON object")
    s.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    s.set_defaults(func=_study)


def _floats(text: str, n: tuple[int, ...], what: str) -> list[float]:
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        raise ValueError(f"{what} {text!r} is not a list of numbers") from None
    if len(vals) not in n:
        raise ValueError(f"{what} {text!r} needs {' or '.join(map(str, n))} numbers")
    return vals


def build_vehicle(args: argparse.Namespace, camera_factory: Callable | None = None):
    """The :class:`sitl.vehicle.Vehicle` described by parsed ``skynet sitl`` arguments.

    ``camera_factory(args, home, instance) -> Camera | None``; default: ``sitl.camera.camera_from_args``
    if that exists."""
    import math

    import numpy as np

    from skynet.frames import Origin
    from sitl.sim import GpsGrade, SimConfig
    from sitl.vehicle import Vehicle, VehicleConfig

    lat, lon, alt, heading = _floats(args.home, (4,), "--home")
    wind = _floats(args.wind, (2, 3), "--wind")
    speed, from_deg = wind[0], wind[1]
    gust = wind[2] if len(wind) == 3 else 0.0
    # blowing FROM from_deg: the air moves toward from_deg + 180
    to = math.radians(from_deg + 180.0)
    wind_enu = (speed * math.sin(to), speed * math.cos(to), 0.0)
    tdist = tuple(_floats(args.torque_dist, (3,), "--torque-dist"))
    params = {}
    from sitl.vehicle import DEFAULT_PARAMS

    for item in args.param:
        name, sep, value = item.partition("=")
        name = name.strip().upper()
        if not sep:
            raise ValueError(f"--param {item!r} is not NAME=VALUE")
        if name not in DEFAULT_PARAMS:
            raise ValueError(f"--param {name!r} is not one of {', '.join(sorted(DEFAULT_PARAMS))}")
        params[name] = float(value)
    home = Origin(lat, lon, alt)
    sim_cfg = SimConfig(controller=args.controller, wind_enu_mps=wind_enu, gust_sigma_mps=gust,
                        gps=GpsGrade(args.gps), payload_kg=args.payload, torque_dist_nm=tdist,
                        delta_inertia=args.inertia_uncertainty, imu_noise=args.imu_noise)
    sysid = args.sysid if args.sysid is not None else args.instance + 1
    cfg = VehicleConfig(sysid=sysid, home=home, heading_deg=heading, ekf_delay_s=args.ekf_delay,
                        rc_mode_switch=args.rc_mode_switch, params=tuple(params.items()))
    vehicle = Vehicle(cfg, sim_cfg, np.random.default_rng(args.seed))
    if camera_factory is None:
        cam = _camera_module()
        camera_factory = getattr(cam, "camera_from_args", None) if cam is not None else None
    if camera_factory is not None:
        vehicle.camera = camera_factory(args, home, args.instance)
    return vehicle


def _sitl(args: argparse.Namespace) -> int:
    from sitl.mavlink import EndpointError, serve

    if args.speedup <= 0:
        print("skynet sitl: --speedup must be positive", file=sys.stderr)
        return 2
    try:
        vehicle = build_vehicle(args)
    except (ValueError, KeyError) as exc:
        print(f"skynet sitl: {exc}", file=sys.stderr)
        return 2
    key = None
    if args.signing_key_file is not None:
        from skynet.secrets import SecretFileError, read_secret_file

        try:
            key = read_secret_file(args.signing_key_file, size=32)
        except SecretFileError as exc:
            print(f"skynet sitl: --signing-key-file: {exc}", file=sys.stderr)
            return 2
    port = args.port if args.port is not None else 5760 + 10 * args.instance
    truth = None
    if args.truth_log is not None:
        from sitl.truth import TruthLog
        from skynet.mcaplog import McapLogError

        try:
            truth = TruthLog(args.truth_log)
        except McapLogError as exc:
            print(f"skynet sitl: --truth-log: {exc}", file=sys.stderr)
            return 2
    try:
        return serve(vehicle, port=port, instance=args.instance, speedup=args.speedup, outs=args.out,
                     signing_key=key, truth=truth)
    except EndpointError as exc:
        print(f"skynet sitl: {exc}", file=sys.stderr)
        return 1


def _study(args: argparse.Namespace) -> int:
    import json
    import math

    from sitl.study import format_table, plot_study, run_study

    result, traces = run_study()
    paths = [] if args.no_plots else plot_study(traces, args.out)
    if args.json:
        # a response that never settles has settling_s null (JSON has no infinity)
        def clean(o):
            if isinstance(o, dict):
                return {k: clean(v) for k, v in o.items()}
            if isinstance(o, list):
                return [clean(v) for v in o]
            return None if isinstance(o, float) and not math.isfinite(o) else o

        print(json.dumps(clean(result)))
    else:
        print(format_table(result))
        for p in paths:
            print(f"wrote {p}")
    return 0
