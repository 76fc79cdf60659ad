"""skynet.linkmon: LinkStats against hand-computed cases; LinkMonitor between
real Zenoh sessions on loopback (free ports, multicast off)."""

from __future__ import annotations

import asyncio
import math

import numpy as np
import pytest

from skynet import keys
from skynet.linkmon import LinkMonitor, LinkStats, percentile, report_all
from skynet.mesh import Mesh, MeshConfig, Policy
from skynet.messages import LinkProbe, LinkReport

MS = 1_000_000  # ns per ms


# --------------------------------------------------------------------------- pure stats


def test_delay_is_half_rtt_mean_and_jitter_population_std() -> None:
    st = LinkStats("uav1", "uav2", window_s=100.0, timeout_s=1.0)
    rtts_ms = [10.0, 14.0, 6.0, 10.0]  # delays 5, 7, 3, 5: mean 5, var (0+4+4+0)/4 = 2
    for i, rtt in enumerate(rtts_ms):
        t0 = i * 500 * MS
        st.sent(i, t0)
        assert st.echoed(i, t0 + int(rtt * MS)) == pytest.approx(rtt / 2)
    s = st.summary(2000 * MS)
    assert (s.n, s.lost, s.pending) == (4, 0, 0)
    assert s.delay_ms == pytest.approx(5.0)
    assert s.jitter_ms == pytest.approx(math.sqrt(2.0))
    assert s.loss_pct == 0.0
    assert (s.min_ms, s.max_ms) == (3.0, 7.0)
    assert s.p50_ms == pytest.approx(5.0)
    rep = st.report(sender="uav1", seq=1, t_ns=2000 * MS)
    assert isinstance(rep, LinkReport)
    assert (rep.a, rep.b, rep.n) == ("uav1", "uav2", 4)
    assert rep.delay_ms == pytest.approx(5.0) and rep.jitter_ms == pytest.approx(math.sqrt(2.0))
    assert LinkReport.decode(rep.encode()) == rep


def test_loss_counts_timeouts_and_late_echoes_but_not_pending() -> None:
    st = LinkStats("gateway", "rcu", window_s=100.0, timeout_s=1.0)
    for i in range(10):
        st.sent(i, i * 100 * MS)
    for i in (0, 1, 2, 3, 4, 5):  # six answered in 20 ms
        assert st.echoed(i, i * 100 * MS + 20 * MS) == pytest.approx(10.0)
    assert st.echoed(6, 600 * MS + 1500 * MS) is None  # late: lost
    assert st.echoed(6, 2200 * MS) is None  # duplicate of a resolved probe
    assert st.echoed(99, 0) is None  # never sent
    # at t = 1.75 s: probe 7 (sent 0.7 s) timed out, 8 and 9 still pending
    s = st.summary(1750 * MS)
    assert (s.n, s.lost, s.pending) == (6, 2, 2)
    assert s.loss_pct == pytest.approx(25.0)
    assert s.jitter_ms == pytest.approx(0.0)
    s = st.summary(5000 * MS)
    assert (s.n, s.lost, s.pending) == (6, 4, 0)
    assert s.loss_pct == pytest.approx(40.0)
    assert st.late == 3 and st.total_sent == 10


def test_window_slides_and_all_lost_reports_full_loss() -> None:
    st = LinkStats("uav1", "uav3", window_s=2.0, timeout_s=0.5)
    st.sent(1, 0)
    st.echoed(1, 100 * MS)  # 50 ms
    st.sent(2, 3000 * MS)
    st.echoed(2, 3000 * MS + 2 * MS)  # 1 ms
    s = st.summary(3100 * MS)
    assert s.n == 1 and s.delay_ms == pytest.approx(1.0)  # the first left the window
    assert st.report(sender="x", seq=1, t_ns=10_000 * MS) is None  # window empty
    st.sent(3, 10_000 * MS)
    rep = st.report(sender="x", seq=2, t_ns=11_000 * MS)
    assert rep is not None and rep.n == 0 and rep.loss_pct == 100.0 and rep.delay_ms == 0.0


def test_probes_before_the_first_echo_are_start_up_not_loss() -> None:
    st = LinkStats("uav1", "uav2", window_s=100.0, timeout_s=1.0)
    for i in range(4):
        st.sent(i, i * 400 * MS)  # 0, 0.4, 0.8, 1.2 s
    s = st.summary(1500 * MS)  # probes 0 and 1 timed out: the link is down, 100 % loss
    assert (s.n, s.lost, s.pending) == (0, 2, 2) and s.loss_pct == 100.0
    assert st.echoed(3, 1510 * MS) == pytest.approx(155.0)  # first echo: 0, 1, 2 forgotten
    st.sent(4, 1600 * MS)
    assert st.summary(5000 * MS).lost == 1  # later silence is loss again
    s = st.summary(5000 * MS)
    assert (s.n, s.lost, s.pending, s.loss_pct) == (1, 1, 0, 50.0)
    assert st.forgotten == 3 and st.echoed(1, 5100 * MS) is None


def test_percentile_matches_numpy() -> None:
    rng = np.random.default_rng(7)
    v = sorted(rng.gamma(2.0, 3.0, size=57).tolist())
    for q in (0, 1, 50, 90, 99, 100):
        assert percentile(v, q) == pytest.approx(float(np.percentile(v, q)))
    assert math.isnan(percentile([], 50))
    with pytest.raises(ValueError):
        percentile(v, 101)


def test_duplicate_pending_probe_id_is_an_error() -> None:
    st = LinkStats("a", "b")
    st.sent(5, 0)
    with pytest.raises(ValueError):
        st.sent(5, 1)


# --------------------------------------------------------------------------- the node


def ep(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


async def test_two_monitors_measure_each_other_and_publish_reports(free_ports) -> None:
    p1, p2 = free_ports(2)
    cfg1 = MeshConfig(listen=(ep(p1),))
    cfg2 = MeshConfig(listen=(ep(p2),), connect=(ep(p1),))
    async with Mesh.open(cfg1) as m1, Mesh.open(cfg2) as m2:
        reports = m2.subscribe(report_all("t"), Policy.QUEUE)
        mon1 = LinkMonitor(m1, "t", "uav1", lambda: ["uav2", "uav1"], rate_hz=10.0,
                           report_s=0.5, timeout_s=2.0)
        mon2 = LinkMonitor(m2, "t", "uav2", lambda: ["uav1"], rate_hz=10.0, report_s=0.5,
                           timeout_s=2.0)
        async with asyncio.TaskGroup() as tg:
            tasks = [tg.create_task(mon1.run()), tg.create_task(mon2.run())]
            seen: dict[tuple[str, str], LinkReport] = {}
            async with asyncio.timeout(60):
                while not all((k in seen and seen[k].n >= 5) for k in
                              (("uav1", "uav2"), ("uav2", "uav1"))):
                    s = await reports.recv()
                    r = LinkReport.decode(s.payload)
                    assert s.key == keys.link("t", "report", r.a, r.b)
                    seen[(r.a, r.b)] = r
            for t in tasks:
                t.cancel()
    r12 = seen[("uav1", "uav2")]
    assert r12.delay_ms > 0 and r12.loss_pct == 0.0 and r12.jitter_ms >= 0
    assert ("uav1", "uav1") not in seen  # a node does not probe itself
    assert mon1.reports()[("uav1", "uav2")].n >= 5
    assert mon2.echoes_sent > 0 and mon1.bad == 0
    s = mon1.summaries()[("uav1", "uav2")]
    assert s.min_ms <= s.p50_ms <= s.p99_ms <= s.max_ms


async def test_unanswered_peer_shows_full_loss_and_bad_probes_are_counted(free_port) -> None:
    async with Mesh.open(MeshConfig(listen=(ep(free_port),))) as m:
        mon = LinkMonitor(m, "t", "uav1", lambda: ["uav9"], rate_hz=20.0, report_s=0.3,
                          timeout_s=0.2)
        task = asyncio.create_task(mon.run())
        await asyncio.wait_for(mon.ready.wait(), 10)
        m.put(keys.link("t", "probe", "uav5", "uav1"), b"not msgpack")
        # a probe addressed to someone else on our key: dropped, counted
        m.put(keys.link("t", "probe", "uav5", "uav1"),
              LinkProbe(sender="uav5", seq=1, t_ns=1, probe_id=1, origin="uav5", target="uav7",
                        t_send_ns=1).encode())
        async with asyncio.timeout(30):
            while ("uav1", "uav9") not in mon.reports() or mon.bad < 2:
                await asyncio.sleep(0.05)
        task.cancel()
        with pytest.raises(asyncio.CancelledError):
            await task
    rep = mon.reports()[("uav1", "uav9")]
    assert rep.n == 0 and rep.loss_pct == 100.0
    assert mon.echoes_sent == 0


def test_bad_names_rejected() -> None:
    with pytest.raises(keys.KeyExprError):
        LinkMonitor(None, "t", "uav/1")
    with pytest.raises(ValueError):
        LinkMonitor(None, "t", "uav1", rate_hz=0)
