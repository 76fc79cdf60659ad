"""Quality-of-service classes (:class:`QoS`), subscription buffering
policies (:class:`Policy`) and how each class maps onto Zenoh's
reliability, congestion control, priority and express flag."""

from __future__ import annotations

import dataclasses
import enum
from typing import Any

import zenoh

__all__ = ["QoS", "Policy", "ZenohQoS", "ZENOH_QOS", "LARGE_PAYLOAD_BYTES"]

#: Payloads larger than this are sent from a worker thread (bytes): a
#: blocking congestion control may hold the sender while fragments drain.
LARGE_PAYLOAD_BYTES = 64 * 1024


class QoS(enum.Enum):
    """Quality-of-service classes of ARCHITECTURE.md."""

    STATE = "state"
    CONTROL = "control"
    BULK = "bulk"


class Policy(enum.Enum):
    """How a subscription buffers samples the consumer has not read yet."""

    LATEST = "latest"  # newest sample per key only
    QUEUE = "queue"  # bounded FIFO, new samples dropped when full


@dataclasses.dataclass(frozen=True, slots=True)
class ZenohQoS:
    """The Zenoh settings of one QoS class and its default subscription policy."""

    reliability: Any
    congestion: Any
    priority: Any
    express: bool
    policy: Policy


ZENOH_QOS: dict[QoS, ZenohQoS] = {
    QoS.STATE: ZenohQoS(zenoh.Reliability.BEST_EFFORT, zenoh.CongestionControl.DROP,
                         zenoh.Priority.REAL_TIME, True, Policy.LATEST),
    QoS.CONTROL: ZenohQoS(zenoh.Reliability.RELIABLE, zenoh.CongestionControl.BLOCK,
                           zenoh.Priority.INTERACTIVE_HIGH, False, Policy.QUEUE),
    QoS.BULK: ZenohQoS(zenoh.Reliability.RELIABLE, zenoh.CongestionControl.BLOCK,
                        zenoh.Priority.BACKGROUND, False, Policy.QUEUE),
}
