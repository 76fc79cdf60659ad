"""The parsers of ``skynet sitl`` (a simulated 3DR Solo speaking ArduCopter MAVLink) and
``skynet attitude-study``; their handlers are in :mod:`sitl.sitl_command` and :mod:`sitl.study_command`, imported only when one runs.
"""

from __future__ import annotations

import argparse

from sitl.defaults import DEFAULT_GEOID_SEPARATION_M, DEFAULT_HOME, DEMO_RESOLUTION


def add_camera_arguments(parser: argparse.ArgumentParser) -> None:
    """The camera options of ``skynet sitl`` (see sitl.camera.camera_from_args)."""
    g = parser.add_argument_group("camera", "a GoPro on a pitch gimbal rendering the mission's synthetic site")
    g.add_argument("--camera-mission", metavar="MISSION.toml", default=None,
                   help="render this mission's structures and defects; without it the vehicle has no camera")
    g.add_argument("--camera-dir", metavar="DIR", default="photos",
                   help="where IMG_NNNN.jpg and IMG_NNNN.json go (default %(default)s)")
    g.add_argument("--world-seed", type=int, default=1, metavar="N",
                   help="seed of the synthetic defects; the same as the loopback's ground truth (default %(default)s)")
    g.add_argument("--camera-resolution", default=f"{DEMO_RESOLUTION[0]}x{DEMO_RESOLUTION[1]}", metavar="WxH",
                   help="image size; 'mission' for the [camera] section's (e.g. 4000x3000); the field of view "
                        "stays the mission's (default %(default)s)")
    g.add_argument("--gimbal-pitch-deg", type=float, default=0.0, metavar="DEG",
                   help="gimbal pitch, 0 = horizontal, -90 = down (default %(default)s)")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "sitl", help="simulated 3DR Solo speaking ArduCopter MAVLink on tcp:127.0.0.1:5760+10*N "
                     "(or PX4's, --autopilot px4)",
        description="One simulated vehicle per process. Serves MAVLink 2 on TCP 127.0.0.1:5760+10*N (several "
                    "clients at once) and prints 'sitl N ready tcp:127.0.0.1:PORT' when listening. All timing "
                    "(EKF delay, failsafe timeouts, DISARM_DELAY, time_boot_ms) runs in simulated time.")
    p.add_argument("-I", "--instance", type=int, default=0, help="instance N: TCP port 5760+10*N, sysid N+1")
    p.add_argument("--autopilot", choices=["ardupilot", "px4"], default="ardupilot",
                   help="the dialect: ardupilot (ArduCopter GUIDED, TCP 5760+10*N; default) or px4 (PX4 modes, "
                        "OFFBOARD rules and parameter names; UDP from 127.0.0.1:14580+N to the companion at "
                        "127.0.0.1:14540+N, as PX4 SITL's onboard link, and no TCP server unless --port)")
    p.add_argument("--companion-port", type=int, default=None, metavar="PORT",
                   help="px4: the companion's UDP port (default 14540+N)")
    p.add_argument("--udp-local-port", type=int, default=None, metavar="PORT",
                   help="px4: the UDP port it sends from (default 14580+N; 0 = any free one)")
    p.add_argument("--home", default=DEFAULT_HOME, metavar="LAT,LON,ALT,HEADING",
                   help="home: latitude, longitude (WGS84 deg), altitude m AMSL, heading deg from north "
                        "(default %(default)s)")
    p.add_argument("--geoid-separation-m", type=float, default=DEFAULT_GEOID_SEPARATION_M, metavar="N",
                   help="geoid height above the WGS84 ellipsoid, m: GPS_RAW_INT.alt_ellipsoid = AMSL + N "
                        "(default %(default)s, about right near Sydney)")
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
                   help="set a parameter of the dialect at boot, e.g. FS_GCS_ENABLE=1 or, with --autopilot px4, "
                        "COM_OBL_RC_ACT=5 (repeatable)")
    add_camera_arguments(p)
    p.set_defaults(func="sitl.sitl_command:run_sitl")

    s = subparsers.add_parser("attitude-study", help="reproduce thesis section 3.6: controller step responses",
                              description="Step to (-10, 10, 45) deg for AdTSM, AQCSM, SMC, ATSM and PID in the "
                                          "nominal, disturbance and parametric scenarios; prints a table (or "
                                          "--json) and writes PNG plots.")
    s.add_argument("--out", default="attitude-study", metavar="DIR", help="directory for the plots")
    s.add_argument("--json", action="store_true", help="print the result as one JSON object")
    s.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    s.set_defaults(func="sitl.study_command:run_attitude_study")
