"""rcu.intake: idempotent, content-addressed, durable photo store."""

from __future__ import annotations

import dataclasses
import hashlib
import subprocess
import sys
import textwrap

import pytest

from rcu.intake import PhotoStore, StoreError
from skynet import messages


def photo(seq: int = 1, jpeg: bytes = b"\xff\xd8 fake jpeg \xff\xd9", uav: int = 2, **kw) -> messages.Photo:
    base = dict(sender=f"uav{uav}", seq=seq, t_ns=1_700_000_000_000_000_000 + seq, uav_id=uav, photo_seq=seq,
                photo_id=f"m1/{uav}/{seq}", mission_id="m1", capture_t_ns=1_700_000_000_000_000_000,
                lat_deg=-33.87, lon_deg=151.19, alt_amsl_m=35.0, pos_enu_m=(1.0, 2.0, 10.0),
                att_rpy_rad=(0.0, 0.01, 1.5), cam_pos_enu_m=(46.1, 70.0, 9.9), cam_quat_xyzw=(0.5, -0.5, 0.5, -0.5),
                intrinsics=(303.0, 337.0, 320.0, 240.0), width=640, height=480, jpeg=jpeg)
    base.update(kw)
    return messages.Photo(**base)


def test_same_photo_twice_is_stored_once(tmp_path):
    with PhotoStore(tmp_path / "store") as st:
        p = photo()
        a = st.put(p)
        b = st.put(p)
        assert (a.stored, a.duplicate) == (True, False)
        assert (b.stored, b.duplicate) == (True, True)
        assert a.sha256 == b.sha256 == hashlib.sha256(p.jpeg).hexdigest()
        assert st.count() == 1
        files = list((tmp_path / "store" / "objects").rglob("*.jpg"))
        assert files == [a.path]
        assert a.path.read_bytes() == p.jpeg
        assert a.path.name == f"{a.sha256}.jpg" and a.path.parent.name == a.sha256[2:4]


def test_a_conflict_is_not_acknowledged_as_stored_and_keeps_the_first(tmp_path):
    # same photo_id, other bytes (a second sortie under the old id form, or a forger):
    # the sender must keep its photo, so the ack must not say stored
    with PhotoStore(tmp_path) as st:
        first = st.put(photo(jpeg=b"first"))
        r = st.put(photo(jpeg=b"second"))
        assert r.conflict and not r.stored and not r.duplicate
        assert r.sha256 == first.sha256                      # the kept photo's hash
        ack = r.ack("rcu", 1)
        assert not ack.stored and "conflict" in ack.message and "other content" in ack.message
        assert hashlib.sha256(b"second").hexdigest() in ack.message
        assert st.get("m1/2/1").jpeg == b"first" and st.count() == 1
        assert len(list((tmp_path / "objects").rglob("*.jpg"))) == 1   # the second's bytes were not kept


def test_identical_bytes_under_two_ids_share_one_file(tmp_path):
    with PhotoStore(tmp_path) as st:
        a = st.put(photo(seq=1, jpeg=b"same"))
        b = st.put(photo(seq=2, jpeg=b"same"))
        assert not b.duplicate and a.path == b.path
        assert st.count() == 2
        assert len(list((tmp_path / "objects").rglob("*.jpg"))) == 1
        assert st.verify().ok


def test_get_returns_the_photo_as_it_arrived_and_index_fields(tmp_path):
    with PhotoStore(tmp_path) as st:
        p = photo(seq=7)
        st.put(p, received_t_ns=123)
        assert st.get(p.photo_id) == p
        rec = st.record(p.photo_id)
        assert rec.cam_pos_enu_m == p.cam_pos_enu_m and rec.cam_quat_xyzw == p.cam_quat_xyzw
        assert rec.intrinsics == p.intrinsics and (rec.lat_deg, rec.lon_deg, rec.alt_amsl_m) == (-33.87, 151.19, 35.0)
        assert rec.mission_id == "m1" and rec.uav_id == 2 and rec.received_t_ns == 123
        assert p.photo_id in st and "nope" not in st
        with pytest.raises(KeyError):
            st.get("nope")


def test_ack_is_a_valid_wire_message(tmp_path):
    with PhotoStore(tmp_path) as st:
        ack = st.put(photo()).ack("rcu", 5)
        back = messages.PhotoAck.decode(ack.encode())
        assert back.stored and not back.duplicate and back.photo_id == "m1/2/1" and len(back.sha256) == 64


def test_reopen_keeps_photos_in_arrival_order(tmp_path):
    with PhotoStore(tmp_path) as st:
        for s in (3, 1, 2):
            st.put(photo(seq=s, jpeg=bytes([s]) * 10))
    with PhotoStore(tmp_path) as st:
        assert st.photo_ids() == ["m1/2/3", "m1/2/1", "m1/2/2"]
        assert st.put(photo(seq=1, jpeg=bytes([1]) * 10)).duplicate
        assert st.photo_ids(mission_id="other") == []
        assert st.verify().ok


def test_a_process_killed_right_after_put_loses_nothing(tmp_path):
    """put() returned = durable: a process that exits without closing
    anything (os._exit) leaves a store the next process reads."""
    code = textwrap.dedent(f"""
        import os, sys
        from rcu.intake import PhotoStore
        from skynet import messages
        import pickle
        p = pickle.loads(sys.stdin.buffer.read())
        r = PhotoStore({str(tmp_path)!r}).put(p)
        print(r.sha256, flush=True)
        os._exit(0)
    """)
    import pickle

    p = photo(seq=9, jpeg=b"x" * 100_000)
    out = subprocess.run([sys.executable, "-c", code], input=pickle.dumps(dataclasses.replace(p)),
                         capture_output=True, timeout=120, check=True)
    sha = out.stdout.decode().strip()
    with PhotoStore(tmp_path) as st:
        assert st.get(p.photo_id) == p
        assert st.record(p.photo_id).sha256 == sha
        rep = st.verify()
        assert rep.ok and rep.photos == 1 and rep.files == 1 and not rep.orphans


def test_verify_finds_missing_corrupt_and_orphan_files(tmp_path):
    with PhotoStore(tmp_path) as st:
        a = st.put(photo(seq=1, jpeg=b"aaaa"))
        b = st.put(photo(seq=2, jpeg=b"bbbb"))
        st.put(photo(seq=3, jpeg=b"cccc"))
        a.path.unlink()
        b.path.write_bytes(b"bbbX")
        stray = st.path_of("f" * 64)
        stray.parent.mkdir(parents=True, exist_ok=True)
        stray.write_bytes(b"stray")
        rep = st.verify()
        assert not rep.ok
        assert rep.missing == ("m1/2/1",) and rep.corrupt == ("m1/2/2",) and rep.orphans == (str(stray),)
        with pytest.raises(StoreError):
            st.get("m1/2/1")
        # the sender resends the lost photo: acknowledged as a duplicate, and the file is back
        assert st.put(photo(seq=1, jpeg=b"aaaa")).duplicate
        assert st.get("m1/2/1").jpeg == b"aaaa"
        assert st.verify().missing == ()


def test_a_same_size_corrupt_object_file_is_replaced_on_put(tmp_path):
    # the object path exists with the photo's size but other bytes (bit rot, a torn
    # write): put() must not trust the size, and must leave the photo's own bytes
    p = photo(seq=4, jpeg=b"\xff\xd8" + bytes(range(256)) * 40 + b"\xff\xd9")
    sha = hashlib.sha256(p.jpeg).hexdigest()
    with PhotoStore(tmp_path) as st:
        path = st.path_of(sha)
        path.parent.mkdir(parents=True)
        path.write_bytes(b"\x00" * len(p.jpeg))
        r = st.put(p)
        assert r.stored and r.path == path
        assert hashlib.sha256(path.read_bytes()).hexdigest() == sha
        assert st.get(p.photo_id).jpeg == p.jpeg and st.verify().ok
        # a duplicate finding a corrupt file heals it the same way
        path.write_bytes(b"\x01" * len(p.jpeg))
        assert st.put(p).duplicate
        assert hashlib.sha256(path.read_bytes()).hexdigest() == sha


def test_detections_are_indexed_and_replaced(tmp_path):
    with PhotoStore(tmp_path) as st:
        st.put(photo(seq=1))
        d1 = messages.Defect(kind="crack", bbox_px=(1, 2, 30, 40), pos_enu_m=(48.0, 70.0, 10.0), size_m=0.3, score=0.9)
        d2 = messages.Defect(kind="spall", bbox_px=(5, 5, 9, 9), pos_enu_m=(48.0, 69.5, 12.0), size_m=0.2, score=0.8)
        st.record_detections("m1/2/1", [d1, d2])
        assert st.detections() == [("m1/2/1", d1), ("m1/2/1", d2)]
        st.record_detections("m1/2/1", [d2])
        assert st.detections("m1/2/1") == [("m1/2/1", d2)]


def test_an_unwritable_root_is_a_store_error(tmp_path):
    f = tmp_path / "file"
    f.write_text("not a directory")
    with pytest.raises(StoreError):
        PhotoStore(f / "store")


def test_a_version_1_index_is_migrated_keeping_every_photo(tmp_path):
    """A store written before altitudes were named by datum (column alt_m) opens
    with its rows intact under the new name (alt_amsl_m)."""
    import sqlite3

    from rcu.intake import SCHEMA_VERSION, PhotoStore

    p = photo(1)
    store = PhotoStore(tmp_path / "s")
    store.put(p)
    store.close()
    db = sqlite3.connect(tmp_path / "s" / "index.sqlite")
    db.execute("ALTER TABLE photo RENAME COLUMN alt_amsl_m TO alt_m")   # as version 1 wrote it
    db.execute("UPDATE meta SET value='1' WHERE key='schema'")
    db.commit()
    db.close()
    again = PhotoStore(tmp_path / "s")
    (rec,) = again.records()
    assert rec.photo_id == p.photo_id and rec.alt_amsl_m == p.alt_amsl_m
    v = again._db.execute("SELECT value FROM meta WHERE key='schema'").fetchone()[0]
    assert v == str(SCHEMA_VERSION) == "2"
