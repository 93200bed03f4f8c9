"""Triplet shard format: encoding, the deterministic tar writer, webdataset compatibility, errors."""

from __future__ import annotations

import io
import json
import struct
import tarfile
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest
import webdataset

from jdof_pipe.data.decode import decode_sample, decode_sample_numpy, index_shard, read_raw
from jdof_pipe.data.shardfmt import TripletSample, validate_key
from jdof_pipe.data.tarwriter import ShardWriter, write_shard
from jdof_pipe.errors import UserError

H, W = 12, 20
K = np.array([[20.0, 0, 10], [0, 20.0, 6], [0, 0, 1]])


def smooth(seed: int) -> np.ndarray:
    """A smooth RGB image (JPEG-friendly), (H, W, 3) uint8, distinct per channel."""
    v, u = np.mgrid[0:H, 0:W]
    chans = [(u * 9 + seed * 7) % 200, (v * 13 + seed * 11) % 200, (u * 3 + v * 5 + seed) % 200]
    return np.stack(chans, axis=-1).astype(np.uint8) + 20


def samples(n: int, prefix: str = "s") -> list[TripletSample]:
    return [TripletSample(f"{prefix}_{i:03d}", smooth(3 * i), smooth(3 * i + 1), smooth(3 * i + 2),
                          K * (i + 1), {"frame": i, "drive": "d0"}) for i in range(n)]


def read_all(path: Path) -> list[dict]:
    ix = index_shard(path)
    with open(path, "rb") as f:
        return [decode_sample(read_raw(f.fileno(), ix, i), ix, i) for i in range(len(ix))]


def png_to_rgb(data: bytes) -> np.ndarray:
    """A minimal independent PNG decoder (8-bit RGB, not interlaced) -> (H, W, 3) uint8."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    pos, idat, hdr = 8, b"", None
    while pos < len(data):
        (n,) = struct.unpack(">I", data[pos:pos + 4])
        kind, body = data[pos + 4:pos + 8], data[pos + 8:pos + 8 + n]
        pos += 12 + n
        if kind == b"IHDR":
            hdr = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat += body
    w, h, depth, ctype, _, _, interlace = hdr
    assert (depth, ctype, interlace) == (8, 2, 0)
    raw, stride = zlib.decompress(idat), w * 3
    out = np.zeros((h, stride), dtype=np.int32)
    for y in range(h):
        ft, line = raw[y * (stride + 1)], np.frombuffer(raw, np.uint8, stride, y * (stride + 1) + 1)
        up = out[y - 1] if y else np.zeros(stride, np.int32)
        row = np.zeros(stride, np.int32)
        for x in range(stride):
            a = row[x - 3] if x >= 3 else 0
            b, c = up[x], (up[x - 3] if x >= 3 else 0)
            p = a + b - c
            paeth = a if abs(p - a) <= min(abs(p - b), abs(p - c)) else (b if abs(p - b) <= abs(p - c) else c)
            pred = [0, a, b, (a + b) // 2, paeth][ft]
            row[x] = (int(line[x]) + pred) % 256
        out[y] = row
    return out.reshape(h, w, 3).astype(np.uint8)


def test_png_round_trip_is_exact_and_rgb_on_disk(tmp_path: Path) -> None:
    src = samples(3)
    write_shard(tmp_path / "a.tar", src, image_format="png")
    got = read_all(tmp_path / "a.tar")
    for s, g in zip(src, got):
        assert g["key"] == s.key
        for name in ("prev", "cur", "next"):
            assert g[name].shape == (3, H, W)
            np.testing.assert_array_equal(g[name].numpy().transpose(1, 2, 0), getattr(s, name))
        np.testing.assert_array_equal(g["K"].numpy(), s.K.astype(np.float32))
        assert g["meta"] == dict(s.meta)
    ix = index_shard(tmp_path / "a.tar")
    with open(tmp_path / "a.tar", "rb") as f:
        hwc = decode_sample_numpy(read_raw(f.fileno(), ix, 2), ix, 2)
    np.testing.assert_array_equal(hwc["next"], src[2].next)
    assert hwc["K"].dtype == np.float32 and hwc["meta"] == dict(src[2].meta)
    with tarfile.open(tmp_path / "a.tar") as tf:
        data = tf.extractfile("s_001.cur.png").read()
    np.testing.assert_array_equal(png_to_rgb(data), src[1].cur)


def test_jpeg_round_trip_close_and_channel_order(tmp_path: Path) -> None:
    red_blue = np.zeros((16, 32, 3), np.uint8)
    red_blue[:, :16, 0] = 255  # left half red
    red_blue[:, 16:, 2] = 255  # right half blue
    s = TripletSample("rb", red_blue, red_blue, red_blue, K, {})
    write_shard(tmp_path / "j.tar", [s], jpeg_quality=95)
    with tarfile.open(tmp_path / "j.tar") as tf:
        names = tf.getnames()
        bgr = cv2.imdecode(np.frombuffer(tf.extractfile("rb.prev.jpg").read(), np.uint8), cv2.IMREAD_COLOR)
    assert names == ["rb.prev.jpg", "rb.cur.jpg", "rb.next.jpg", "rb.K.npy", "rb.meta.json"]
    assert bgr[8, 4, 2] > 230 and bgr[8, 4, 0] < 25  # cv2's BGR: red lands in channel 2
    assert bgr[8, 28, 0] > 230 and bgr[8, 28, 2] < 25
    g = read_all(tmp_path / "j.tar")[0]
    assert g["prev"][0, 8, 4] > 230 and g["prev"][2, 8, 4] < 25  # reader gives RGB
    write_shard(tmp_path / "s.tar", samples(1))
    g = read_all(tmp_path / "s.tar")[0]
    err = np.abs(g["cur"].numpy().transpose(1, 2, 0).astype(int) - smooth(1).astype(int))
    assert err.mean() < 3.0


def test_same_input_gives_identical_bytes_with_fixed_metadata(tmp_path: Path) -> None:
    write_shard(tmp_path / "a.tar", samples(4))
    write_shard(tmp_path / "sub" / "b.tar", samples(4))
    assert (tmp_path / "a.tar").read_bytes() == (tmp_path / "sub" / "b.tar").read_bytes()
    with tarfile.open(tmp_path / "a.tar") as tf:
        infos = tf.getmembers()
    assert len(infos) == 20
    assert {(m.mtime, m.uid, m.gid, m.uname, m.gname, m.mode) for m in infos} == {(0, 0, 0, "", "", 0o644)}
    write_shard(tmp_path / "c.tar", samples(4)[::-1])
    assert (tmp_path / "c.tar").read_bytes() != (tmp_path / "a.tar").read_bytes()


@pytest.mark.filterwarnings("ignore::ResourceWarning")  # webdataset 1.0.2 leaves its tar file open
def test_webdataset_reads_a_shard_without_project_code(tmp_path: Path) -> None:
    src = samples(5)
    write_shard(tmp_path / "w.tar", src, image_format="png")
    got = list(webdataset.WebDataset(str(tmp_path / "w.tar"), shardshuffle=False))
    assert [g["__key__"] for g in got] == [s.key for s in src]
    for s, g in zip(src, got):
        fields = {k for k in g if not k.startswith("__")}
        assert fields == {"prev.png", "cur.png", "next.png", "k.npy", "meta.json"}  # lowercased
        bgr = cv2.imdecode(np.frombuffer(g["next.png"], np.uint8), cv2.IMREAD_COLOR)
        np.testing.assert_array_equal(bgr[:, :, ::-1], s.next)
        np.testing.assert_array_equal(np.load(io.BytesIO(g["k.npy"]), allow_pickle=False), s.K)
        assert json.loads(g["meta.json"]) == dict(s.meta)


@pytest.mark.parametrize("key", ["a.b", "../x", "..", "/abs", "a/b", "", "a b", "é", "x" * 81, "k\n"])
def test_bad_keys_raise_user_error(tmp_path: Path, key: str) -> None:
    with pytest.raises(UserError, match="bad sample key"):
        write_shard(tmp_path / "k.tar", [TripletSample(key, smooth(0), smooth(1), smooth(2), K, {})])
    assert not (tmp_path / "k.tar").exists()


def test_good_keys_pass() -> None:
    for key in ("2011_09_26_drive_0013_sync_02_0000000001", "A-b_9", "x" * 80):
        assert validate_key(key) == key


def test_failed_write_leaves_nothing(tmp_path: Path) -> None:
    bad = TripletSample("bad", smooth(0), smooth(1)[:, :5], smooth(2), K, {})
    with pytest.raises(UserError, match="'bad'.*differ in shape"):
        write_shard(tmp_path / "f.tar", [*samples(2), bad])
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(UserError, match="duplicate sample key 's_000'"):
        write_shard(tmp_path / "f.tar", samples(1) + samples(1))
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("field,value,match", [
    ("K", np.eye(4), "K must be a finite"),
    ("K", np.full((3, 3), np.nan), "K must be a finite"),
    ("meta", {"x": {1, 2}}, "not JSON"),
    ("cur", np.zeros((H, W), np.uint8), "frame 'cur' must be"),
    ("prev", np.zeros((H, W, 3), np.float32), "frame 'prev' must be"),
])
def test_bad_sample_fields(tmp_path: Path, field: str, value: object, match: str) -> None:
    kw = dict(key="q", prev=smooth(0), cur=smooth(1), next=smooth(2), K=K, meta={})
    kw[field] = value
    with pytest.raises(UserError, match=match):
        write_shard(tmp_path / "b.tar", [TripletSample(**kw)])


def test_writer_streams_and_reports_keys(tmp_path: Path) -> None:
    with ShardWriter(tmp_path / "s.tar", atomic=False) as w:
        for s in samples(3):
            w.add(s)
    assert (w.info.count, w.info.keys) == (3, ["s_000", "s_001", "s_002"])
    assert len(index_shard(tmp_path / "s.tar", expected_count=3)) == 3


def test_truncated_and_corrupt_shards_raise_naming_the_file(tmp_path: Path) -> None:
    path = tmp_path / "t.tar"
    write_shard(path, samples(3))
    data = path.read_bytes()
    ix = index_shard(path)
    cuts = {"mid-data": int(ix.start[1]) + 900, "at a member boundary": int(ix.start[2]),
            "mid-header": int(ix.start[2]) + 100, "before the end marker": int(ix.start[2] + ix.length[2])}
    cuts["before the end marker"] = -(-cuts["before the end marker"] // 512) * 512
    for what, cut in cuts.items():
        bad = tmp_path / "cut.tar"
        bad.write_bytes(data[:cut])
        with pytest.raises(UserError, match=str(bad)):
            index_shard(bad)
    with pytest.raises(UserError, match="holds 3 samples, but 4 were recorded"):
        index_shard(path, expected_count=4)
    flipped = bytearray(data)
    flipped[int(ix.start[1]) + 20] ^= 0xFF  # a header byte of sample 1: bad checksum
    (tmp_path / "hdr.tar").write_bytes(bytes(flipped))
    with pytest.raises(UserError, match="hdr.tar"):
        index_shard(tmp_path / "hdr.tar")


def test_corrupt_member_names_file_and_member(tmp_path: Path) -> None:
    path = tmp_path / "c.tar"
    write_shard(path, samples(2))
    ix = index_shard(path)
    data = bytearray(path.read_bytes())
    off, size = ix.members[1, 1]
    data[int(ix.start[1] + off):int(ix.start[1] + off + size)] = b"\0" * int(size)
    path.write_bytes(bytes(data))
    with pytest.raises(UserError, match=r"c\.tar: member s_001\.cur\.jpg"):
        read_all(path)
