"""``skynet loopback`` (the whole system on one machine) and ``skynet report RUN_DIR`` (the mission report).

    skynet loopback [MISSION.toml] [--uavs N] [--speedup K]
                    [--autopilot builtin|external] [--out DIR] [--json] [--secure]
                    [--view [HOST:]PORT]

Starts the gateway (a Zenoh router), the RCU (a Zenoh client of the router,
as over 4G), N ``skynet sitl`` vehicles (unless ``--autopilot external``:
then the agents connect to whatever listens on tcp:127.0.0.1:5760+10·I, e.g.
ArduPilot SITL instances) and N agents (Zenoh peers connected to the router
and to each other), each its own OS process. It commands take-off, follows
the phases, photos and defects on the terminal, and once every agent has
landed it shuts everything down cleanly and writes the report.

``--secure`` creates a site CA and certificates in ``OUT/certs``
(skynet.certs), writes each role's secure Zenoh config (skynet.secure:
gateway, rcu, uavN, gcs for this launcher's session) and runs every link
over mutual TLS with the ACL of skynet/acl.py.

``--view [HOST:]PORT`` starts ``skynet view`` (the live operator page on
that address, its Foxglove live connection on 8765, or any free port when
8765 is taken) as one more child once the agents are up, and prints its URLs.

``--out`` holds: ``config/`` (every generated config), ``logs/`` (every
process's MCAP and stderr), ``rcu/`` (the RCU's store), ``plan/``,
``world/ground_truth.json``, ``photos/`` (what the SITL cameras wrote),
``queue/`` (the agents' photo queues), ``report/index.html`` and
``summary.json``.

Exit code 0 only when the mission completed, every captured photo was
received, and no separation or clearance limit was broken; 1 otherwise; 2
for bad input. The handlers are in loopback/commands.py.
"""

from __future__ import annotations

import argparse
import pathlib

DEFAULT_MISSION = pathlib.Path(__file__).resolve().parents[1] / "deploy" / "missions" / "bridge-ch6.toml"
#: TCP port of ArduPilot SITL instance 0, and the step between instances: the defaults of
#: --port-base / --port-step, where ``--autopilot external`` expects instance I (5760 + 10 * I).
ARDUPILOT_SITL_PORT = 5760
ARDUPILOT_SITL_PORT_STEP = 10
#: Seconds ``skynet loopback`` waits for the mission before it gives up.
DEFAULT_TIMEOUT_S = 900.0

#: The description ``skynet loopback --help`` shows under its usage line.
LOOPBACK_DESCRIPTION = """\
    skynet loopback [MISSION.toml] [--uavs N] [--speedup K]
                    [--autopilot builtin|external] [--out DIR] [--json] [--secure]
                    [--view [HOST:]PORT] [--backend pymavlink|mavsdk] [--routers 1|2]
                    [--autopilot-url TEMPLATE --port-base PORT --port-step N]
                    [--autopilot-flavour ardupilot|px4] [--camera autopilot|companion]"""


def _host_port(text: str) -> str:
    """``[HOST:]PORT`` as given; argparse's error when PORT is not a port number."""
    port = text.rpartition(":")[2]
    if not port.isdigit() or not 0 < int(port) <= 65535:
        raise argparse.ArgumentTypeError(f"{text!r}: expected [HOST:]PORT with PORT in 1..65535")
    return text if ":" in text else f"127.0.0.1:{text}"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("loopback", help="fly the whole system on this machine (sitl + agents + gateway + rcu)",
                       description=LOOPBACK_DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("mission", nargs="?", default=str(DEFAULT_MISSION), help="mission TOML (default: bridge-ch6)")
    p.add_argument("--uavs", type=int, default=None, help="number of UAVs (default: the mission's formation)")
    p.add_argument("--speedup", type=float, default=1.0, help="simulation speed-up of the built-in SITL")
    p.add_argument("--autopilot", choices=["builtin", "external"], default="builtin",
                   help="builtin: start `skynet sitl` per UAV; external: connect to --autopilot-url "
                        "(default tcp:127.0.0.1:5760+10*I)")
    p.add_argument("--camera", choices=["autopilot", "companion"], default=None,
                   help="who takes the photos: the autopilot's camera (the built-in SITL's; default with "
                        "builtin) or a simulated camera on each agent's board, rendering the same world from "
                        "the pose the autopilot reports (default with external: ArduPilot SITL has no camera)")
    p.add_argument("--backend", choices=["pymavlink", "mavsdk"], default=None,
                   help="the agents' autopilot backend (default pymavlink; mavsdk with --autopilot-flavour px4)")
    p.add_argument("--autopilot-url", default=None, metavar="TEMPLATE",
                   help="external: where agent I (0-based) finds its autopilot; {port} is --port-base + "
                        "--port-step * I and {i} is I (default tcp:127.0.0.1:{port}), e.g. "
                        "'udpin://0.0.0.0:{port}' with --backend mavsdk --port-base 14540 --port-step 1")
    p.add_argument("--port-base", type=int, default=ARDUPILOT_SITL_PORT, metavar="PORT",
                   help="external: {port} of instance 0 (default %(default)s)")
    p.add_argument("--port-step", type=int, default=ARDUPILOT_SITL_PORT_STEP, metavar="N",
                   help="external: {port} step between instances (default %(default)s)")
    p.add_argument("--autopilot-flavour", choices=["ardupilot", "px4"], default="ardupilot",
                   help="builtin: the dialect `skynet sitl` speaks; px4 connects the agents with MAVSDK over "
                        "UDP (default %(default)s)")
    p.add_argument("--out", default=None, help="run directory (default runs/<UTC timestamp>)")
    p.add_argument("--json", action="store_true", help="print one JSON summary object at the end")
    p.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT_S, help="give up after this many seconds")
    p.add_argument("--seed", type=int, default=1, help="seed of the synthetic world's defects")
    p.add_argument("--no-report", action="store_true", help="skip the HTML report")
    p.add_argument("--emulate-4g", action="store_true",
                   help="put the RCU behind an emulated 4G link (tc netem where permitted, else a delaying relay)")
    p.add_argument("--secure", action="store_true",
                   help="site CA and certificates in OUT/certs; every mesh link mutual TLS with the ACL")
    p.add_argument("--routers", type=int, choices=[1, 2], default=1,
                   help="1: the RCU is a client of the site's gateway; 2: of a second (cloud) router that "
                        "federates with the gateway, as a site whose RCU sits behind a cloud router")
    p.add_argument("--view", type=_host_port, metavar="[HOST:]PORT",
                   help="also start `skynet view` (the live page) on this address, e.g. 127.0.0.1:8080")
    p.set_defaults(func="loopback.commands:run_loopback")

    r = sub.add_parser("report", help="write the mission report (HTML + PNG) of a run directory",
                       description="Reads RUN_DIR/{plan,logs,rcu,world} and writes RUN_DIR/report/index.html "
                                   "with PNG plots; opens from the file system.")
    r.add_argument("run_dir", metavar="RUN_DIR")
    r.add_argument("--mission", metavar="MISSION.toml",
                   help="mission file for obstacles and r_Q (default: RUN_DIR/plan/mission.toml or the store's)")
    r.add_argument("--out", metavar="DIR", help="output directory (default RUN_DIR/report)")
    r.add_argument("--json", action="store_true", help="also print summarise(RUN_DIR) as JSON")
    r.set_defaults(func="loopback.commands:run_report")
