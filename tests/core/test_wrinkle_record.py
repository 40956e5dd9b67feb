"""The aging-record codec (core.wrinkles.record) on a real plan of the hm08 head: exact round trips,
compact text, every earlier format, the two-thread deflate and the placeholder guard."""

import base64
import json

import numpy as np
import pytest

from headaging_addon.core.errors import HeadagingError
from headaging_addon.core.objfile import read_obj
from headaging_addon.core.wrinkles import record as rec
from headaging_addon.core.wrinkles.plan import WrinkleAging, WrinkleSpec, plan_wrinkle_aging

FOREHEAD = [[-0.423, 7.94, 1.263], [0.0, 8.0, 1.395], [0.423, 7.94, 1.263]]
_CACHE = {}


@pytest.fixture(params=["aligned", "bisect"])
def aging(hm08_dir, request):
    if request.param not in _CACHE:
        m = read_obj(hm08_dir / "head_skin.obj")
        spec = WrinkleSpec(name="forehead", points=FOREHEAD, depth=0.006, width=0.08, taper=0.15)
        _CACHE[request.param] = plan_wrinkle_aging(
            m.V, m.face_verts, m.face_starts, [spec], method=request.param
        )
    return _CACHE[request.param]


def _old_style_text(record):
    """The record text as earlier versions wrote it: float64 base64 for every long list, JSON-encoded."""

    def pack(x):
        if isinstance(x, dict):
            return {k: pack(v) for k, v in x.items()}
        if isinstance(x, list) and len(x) >= 64 and all(isinstance(v, (int, float)) for v in x):
            arr = np.asarray(x)
            dtype = "<f8" if arr.dtype.kind == "f" else "<i4"
            return {"__ndarray__": dtype, "b64": base64.b64encode(arr.astype(dtype).tobytes()).decode()}
        return [pack(v) for v in x] if isinstance(x, list) else x

    return json.dumps(pack(record))


def test_packed_record_round_trips_to_the_core_dict(aging):
    record = aging.to_dict()
    text = rec.encode_record(rec.packed_aging_record(aging))
    assert rec.decode_record(text) == record
    assert rec.encode_record(record) == text  # packing from lists or from arrays: the same text
    assert WrinkleAging.from_dict(rec.decode_record(text, arrays=True)).to_dict() == record


def test_text_is_compact_and_exact(aging):
    record = aging.to_dict()
    text = rec.encode_record(record)
    weights = aging.plan.vert_weights.data
    if np.array_equal(weights.astype(np.float32), weights):  # bisection's dyadic weights: held exactly
        assert '"<f2"' in text or '"<f4"' in text
    else:  # the aligned cut's roots need every bit
        assert '"<f8"' in text
    assert '"codec":"zlib"' in text and len(text) < 0.5 * len(_old_style_text(record))
    arrays = rec.decode_record(text, arrays=True)
    assert isinstance(arrays["plan"]["face_verts"], np.ndarray)
    assert arrays["plan"]["face_verts"].dtype == np.int64
    np.testing.assert_array_equal(arrays["plan"]["face_verts"], record["plan"]["face_verts"])


def test_every_earlier_format_loads(aging):
    record = aging.to_dict()
    assert rec.decode_record(_old_style_text(record)) == record  # undeflated float64 base64
    assert rec.decode_record(json.dumps(record)) == record  # plain JSON (the first format)


def test_two_threads_write_the_same_text(aging, monkeypatch):
    serial = rec.encode_record(rec.packed_aging_record(aging))
    monkeypatch.setattr(rec, "_THREADED_BYTES", 0)
    assert rec.encode_record(rec.packed_aging_record(aging)) == serial


def test_unknown_codec_and_placeholder_in_the_data(aging):
    record = aging.to_dict()
    text = rec.encode_record(record)
    with pytest.raises(HeadagingError, match="unknown codec 'zstd'"):
        rec.decode_record(text.replace('"codec":"zlib"', '"codec":"zstd"', 1))
    # a wrinkle name that looks like the encoder's placeholder does not confuse it
    record["wrinkles"][0]["name"] = rec._BLOB + "0" + rec._BLOB
    assert rec.decode_record(rec.encode_record(record)) == record


def test_sparse_erosion_keeps_the_non_zero_entries():
    erosion = np.zeros(1000)
    erosion[[3, 500, 999]] = [0.5, -1e-9, 2.0**-20]
    short = rec.sparse_erosion(erosion)
    assert short == {"indices": [3, 500, 999], "values": [0.5, -1e-9, 2.0**-20]}
    erosion[100:300] = np.linspace(0.0, 1.0, 200)
    packed = rec.decode_record(rec.encode_record({"e": rec.sparse_erosion(erosion)}), arrays=True)["e"]
    back = np.zeros(1000)
    back[packed["indices"]] = packed["values"]
    np.testing.assert_array_equal(back, erosion)


def test_groups_round_trip_through_the_record(aging):
    members = [("forehead", "brow")]
    groups = rec.group_erosions(aging, members, lambda g: f"Wrinkles: {g}")
    assert [(g, key, names) for g, key, names, _ in groups] == [("brow", "Wrinkles: brow", ["forehead"])]
    record = aging.to_dict()
    record["groups"] = rec.group_entries(groups)
    back = rec.decode_record(rec.encode_record(record), arrays=True)
    ((key, erosion),) = rec.record_groups(back, aging, "Wrinkles")
    assert key == "Wrinkles: brow"
    np.testing.assert_array_equal(erosion, aging.erosion)
    del record["groups"]
    ((key, erosion),) = rec.record_groups(record, aging, "Wrinkles")  # a record without groups
    assert key == "Wrinkles" and np.array_equal(erosion, aging.erosion)
    bad = {"groups": [{"key": "k", "erosion": {"indices": [len(aging.erosion)], "values": [1.0]}}]}
    with pytest.raises(HeadagingError, match="does not match its refinement plan"):
        rec.record_groups(bad, aging, "Wrinkles")
