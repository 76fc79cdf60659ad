"""The log protocol of a vehicle that has no onboard logs: LOG_REQUEST_LIST is answered with one LOG_ENTRY
of id 0, num_logs 0, last_log_num 0, time 0 and size 0, as ArduPilot's AP_Logger does when it has
none (handle_log_send_listing), so `log list` ends at once with no logs."""

from __future__ import annotations

from sitl.mavlink.link import Link


def request_list(link: Link, msg) -> None:
    """LOG_REQUEST_LIST: the empty listing."""
    link.send(link.enc.log_entry_encode(0, 0, 0, 0, 0))
