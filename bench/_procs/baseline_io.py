"""The I/O of one agent with none of its logic, for bench/agent_load.py's baseline.

    python bench/_procs/baseline_io.py --sitl tcp:127.0.0.1:PORT --site S --listen tcp/127.0.0.1:P \
        [--connect tcp/...]... [--state-hz 25] [--telemetry-hz 25] [--target-hz 20] [--status-hz 2]

Bare zenoh-python plus pymavlink, what any agent on a board has to pay for:
a TCP MAVLink link to its own (idle) SITL that asks for the streams the agent
asks for (the same messages and rates, position and attitude at
``--telemetry-hz``), parses every packet with pymavlink and sends a HEARTBEAT
at 1 Hz and a position target at ``--target-hz``; one Zenoh peer session
(explicit endpoints, as the agents' are) that publishes a UavState-sized
payload at ``--state-hz`` and a status-sized one at ``--status-hz`` on
``skynet/{site}/bench/baseline/...`` (the observer subscribes, so the puts
are routed, but no agent hears them), and subscribes to every member's state
and status, only counting the samples. No asyncio, no validation, no log.
"""

from __future__ import annotations

import argparse
import socket
import threading
import time

import zenoh
from pymavlink.dialects.v20 import ardupilotmega as mavlink

#: the streams asked for when no --rate is given (bench/agent_load.py passes the agent's own,
#: agent/autopilot/mavlink/telemetry.py DEFAULT_RATES_HZ); position and attitude at --telemetry-hz
RATES_HZ = {
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 25.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 25.0,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 2.0,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 2.0,
    mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT: 2.0,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
}
STATE_BYTES = 330    # an encoded UavState
STATUS_BYTES = 300   # an encoded UavStatus
US_PER_S = 1e6


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sitl", required=True, help="tcp:HOST:PORT of the SITL")
    ap.add_argument("--site", required=True)
    ap.add_argument("--listen", required=True)
    ap.add_argument("--connect", action="append", default=[])
    ap.add_argument("--state-hz", type=float, default=25.0)
    ap.add_argument("--telemetry-hz", type=float, default=25.0)
    ap.add_argument("--target-hz", type=float, default=20.0)
    ap.add_argument("--status-hz", type=float, default=2.0)
    ap.add_argument("--rate", action="append", default=[], metavar="MSG_ID=HZ",
                    help="a stream to ask for (repeatable; default RATES_HZ)")
    a = ap.parse_args()

    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("listen/endpoints", f'["{a.listen}"]')
    conf.insert_json5("connect/endpoints", str(a.connect).replace("'", '"'))
    conf.insert_json5("scouting/multicast/enabled", "false")
    session = zenoh.open(conf)
    got = {"state": 0, "status": 0}

    def counter(kind: str):
        def on_sample(s) -> None:
            got[kind] += len(s.payload.to_bytes()) > 0
        return on_sample

    subs = [session.declare_subscriber(f"skynet/{a.site}/uav/*/state", counter("state")),
            session.declare_subscriber(f"skynet/{a.site}/uav/*/status", counter("status"))]
    pub_state = session.declare_publisher(f"skynet/{a.site}/bench/baseline/state",
                                          congestion_control=zenoh.CongestionControl.DROP,
                                          priority=zenoh.Priority.REAL_TIME, express=True)
    pub_status = session.declare_publisher(f"skynet/{a.site}/bench/baseline/status")

    _, host, port = a.sitl.split(":")
    sock = socket.create_connection((host, int(port)), timeout=10)
    sock.settimeout(None)
    mav = mavlink.MAVLink(None, srcSystem=254, srcComponent=191)
    mav.robust_parsing = True
    lock = threading.Lock()

    def send(msg) -> None:
        with lock:
            sock.sendall(msg.pack(mav))

    rates = {int(k): float(v) for k, v in (r.split("=") for r in a.rate)} if a.rate else dict(RATES_HZ)
    rates[mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT] = rates[mavlink.MAVLINK_MSG_ID_ATTITUDE] = a.telemetry_hz
    send(mav.request_data_stream_encode(1, 1, mavlink.MAV_DATA_STREAM_ALL, 10, 1))
    for msg_id, hz in rates.items():
        send(mav.command_long_encode(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, US_PER_S / hz,
                                     0, 0, 0, 0, 0))
    last_state = [0.0]
    state_payload = bytes(STATE_BYTES)

    def reader() -> None:
        while data := sock.recv(65536):
            for m in mav.parse_buffer(data) or []:
                if m.get_type() == "GLOBAL_POSITION_INT":
                    now = time.monotonic()
                    if now - last_state[0] >= 0.8 / a.state_hz:   # the agent's rate cap
                        last_state[0] = now
                        pub_state.put(state_payload)

    threading.Thread(target=reader, daemon=True).start()
    print("baseline ready", flush=True)
    t0 = time.monotonic()
    period = 1.0 / a.target_hz
    n = 0
    try:
        while True:
            n += 1
            time.sleep(max(0.0, t0 + n * period - time.monotonic()))
            send(mav.set_position_target_global_int_encode(0, 1, 1, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                                           0b0000_1111_1111_1000, 0, 0, 10.0, 0, 0, 0, 0, 0, 0,
                                                           0, 0))
            if n % max(1, round(a.target_hz)) == 0:
                send(mav.heartbeat_encode(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID,
                                          0, 0, mavlink.MAV_STATE_ACTIVE))
            if n % max(1, round(a.target_hz / a.status_hz)) == 0:
                pub_status.put(bytes(STATUS_BYTES))
    except KeyboardInterrupt:
        pass
    finally:
        for s in subs:
            s.undeclare()
        session.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
