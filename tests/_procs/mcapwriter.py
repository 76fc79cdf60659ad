"""Write an MCAP log at a steady rate until killed (tests/test_mcaplog.py).

``mcapwriter.py PATH --rate HZ``: writes UavState payloads (raw msgpack) and
a LocationFix per tick; every 0.1 s prints ``PROGRESS enqueued written
flushed t_ns`` (counters of skynet.mcaplog.McapLog, counting both records).
Never closes the log: it is meant to be SIGKILLed.
"""

from __future__ import annotations

import argparse
import time

from skynet.mcaplog import McapLog
from skynet.messages import UavState


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("path")
    ap.add_argument("--rate", type=float, default=200.0)
    ap.add_argument("--chunk-seconds", type=float, default=1.0)
    a = ap.parse_args()
    log = McapLog(a.path, chunk_seconds=a.chunk_seconds)
    period = 1.0 / a.rate
    seq = 0
    next_t = time.monotonic()
    last_report = 0.0
    while True:
        t_ns = time.time_ns()
        st = UavState(sender="uav1", seq=seq, t_ns=t_ns, uav_id=1,
                      pos_enu_m=(seq * 0.01, 0.0, 10.0),
                      lat_deg=45.0, lon_deg=7.0, alt_amsl_m=300.0, vel_enu_mps=(1.0, 0.0, 0.0),
                      att_rpy_rad=(0.0, 0.0, 0.0), mode="GUIDED", armed=True,
                      battery_pct=90.0, battery_v=16.0)
        log.raw("skynet/t/uav/1/state", st.encode(), t_ns)
        log.location_fix("/uav1/fix", t_ns, 45.0, 7.0 + seq * 1e-7, 300.0)
        seq += 1
        now = time.monotonic()
        if now - last_report >= 0.1:
            print(f"PROGRESS {log.enqueued} {log.written} {log.flushed} {time.time_ns()}",
                  flush=True)
            last_report = now
        next_t += period
        time.sleep(max(0.0, next_t - time.monotonic()))


if __name__ == "__main__":
    main()
