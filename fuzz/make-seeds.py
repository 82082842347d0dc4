#!/usr/bin/python3
"""Writes the seed corpora of the fuzz harnesses into fuzz/corpus/<name>/:
a handful of small valid and near-valid inputs each (a few KB per corpus).
Usage: fuzz/make-seeds.py [CORPUS_DIR]   (default: the corpus folder next to
this script). Files of the same name are overwritten; other files (inputs
kept from fuzzing runs) are left alone."""

import json
import os
import struct
import sys

import numpy as np

DTYPES = {np.float64: "F64", np.float32: "F32", np.float16: "F16", np.int64: "I64", np.int32: "I32",
          np.int16: "I16", np.int8: "I8", np.uint8: "U8", np.bool_: "BOOL"}


def safetensors_bytes(tensors, metadata=None, header_extra=None, pad=True):
    """tensors: {name: ndarray} (written sorted by name, like the library)."""
    header = {}
    if metadata is not None:
        header["__metadata__"] = metadata
    blobs = []
    offset = 0
    for name in sorted(tensors):
        a = np.ascontiguousarray(tensors[name])
        blob = a.astype(a.dtype.newbyteorder("<")).tobytes()
        header[name] = {"dtype": DTYPES[a.dtype.type], "shape": list(a.shape),
                        "data_offsets": [offset, offset + len(blob)]}
        offset += len(blob)
        blobs.append(blob)
    if header_extra:
        header.update(header_extra)
    text = json.dumps(header, separators=(",", ":")).encode()
    if pad:
        text += b" " * (-len(text) % 8)
    return struct.pack("<Q", len(text)) + text + b"".join(blobs)


def raw_safetensors(header_text, data=b"", header_len=None):
    h = header_text.encode()
    return struct.pack("<Q", len(h) if header_len is None else header_len) + h + data


def seeds_safetensors():
    s = {}
    s["empty-header"] = safetensors_bytes({})
    s["one-f32"] = safetensors_bytes({"x": np.array([1.0, -2.5], np.float32)})
    s["dtypes-metadata"] = safetensors_bytes({
        "a": np.arange(6, dtype=np.float64).reshape(2, 3), "b": np.array([1, -1], np.int64),
        "c": np.array([3], np.int32), "d": np.array([-7, 7], np.int16), "e": np.array([-1], np.int8),
        "f": np.array([0, 255], np.uint8), "g": np.array([True, False]), "h": np.array([0.5, 65504], np.float16)},
        metadata={"format": "pt", "taptr.note": "seed \u00e9"})
    s["scalar-and-empty"] = safetensors_bytes({"s": np.array(3.0, np.float32), "z": np.zeros((0, 3), np.float32)})
    # BF16 (numpy has none): two values written by hand.
    s["bf16"] = raw_safetensors('{"w":{"dtype":"BF16","shape":[2],"data_offsets":[0,4]}}', b"\x80\x3f\x00\xc0")
    s["unicode-escapes"] = raw_safetensors('{"\\u00e9\\ud83d\\ude00":{"dtype":"U8","shape":[1,1],"data_offsets":[0,1]},'
                                           '"__metadata__":{"k\\n":"v\\"\\\\\\/\\b\\f\\r\\t"}}', b"\x07")
    # Near-valid: each breaks one rule.
    s["span-mismatch"] = raw_safetensors('{"t":{"dtype":"F32","shape":[2],"data_offsets":[0,4]}}', b"\0" * 8)
    s["data-past-end"] = raw_safetensors('{"t":{"dtype":"F32","shape":[4],"data_offsets":[0,16]}}', b"\0" * 8)
    s["header-too-long"] = raw_safetensors('{}', b"", header_len=1000)
    s["unknown-dtype"] = raw_safetensors('{"t":{"dtype":"F8_E4M3","shape":[2],"data_offsets":[0,2]}}', b"\0\0")
    s["huge-shape"] = raw_safetensors('{"t":{"dtype":"U8","shape":[1099511627776,2],"data_offsets":[0,0]}}')
    s["zero-then-huge-dims"] = raw_safetensors(
        '{"t":{"dtype":"F64","shape":[0,1099511627776,1099511627776,1099511627776],"data_offsets":[0,0]}}')
    s["overlapping-tensors"] = raw_safetensors(
        '{"a":{"dtype":"U8","shape":[8],"data_offsets":[0,8]},"b":{"dtype":"U8","shape":[8],"data_offsets":[0,8]}}',
        b"\1" * 8)
    s["metadata-not-string"] = raw_safetensors('{"__metadata__":{"k":1}}')
    return s


def clip_bytes(video, queries, extra=None, metadata=None):
    t = {"video": video, "queries": queries}
    t.update(extra or {})
    return safetensors_bytes(t, metadata)


def seeds_tap_clip():
    rng = np.random.default_rng(1)
    video = rng.integers(0, 256, (2, 4, 5, 3), dtype=np.uint8)
    q = np.array([[0, 1.5, 2.0], [1, 4.0, 3.0]], np.float32)
    s = {}
    s["valid"] = clip_bytes(video, q)
    s["valid-f64-queries"] = clip_bytes(video, q.astype(np.float64))
    s["valid-extra"] = clip_bytes(video, q, {"target_points": np.zeros((2, 2, 2), np.float32),
                                             "occluded": np.array([[False, True], [False, False]])},
                                  {"source": "seed", "fps": "25"})
    s["valid-2x2"] = clip_bytes(np.zeros((1, 2, 2, 3), np.uint8), np.array([[0, 1, 1]], np.float32))
    s["query-outside"] = clip_bytes(video, np.array([[0, 4.5, 1.0]], np.float32))
    s["query-fractional-frame"] = clip_bytes(video, np.array([[0.5, 1.0, 1.0]], np.float32))
    s["query-nan"] = clip_bytes(video, np.array([[0, np.nan, 1.0]], np.float32))
    s["video-f32"] = clip_bytes(video.astype(np.float32), q)
    s["video-rank3"] = clip_bytes(video[0], q)
    s["queries-missing"] = safetensors_bytes({"video": video})
    s["queries-empty"] = clip_bytes(video, np.zeros((0, 3), np.float32))
    return s


CONFIG_FULL = {"backbone": "resnet50", "backbone_base_width": 64, "hidden_dim": 256, "dim_feedforward": 2048,
               "enc_layers": 2, "dec_layers": 6, "nheads": 8, "num_feature_levels": 4, "enc_n_points": 4,
               "dec_n_points": 4, "pe_temperatureH": 10, "pe_temperatureW": 10, "transformer_pe_temperature": 10,
               "sliding_window_size": 8, "sliding_window_stride": 4, "return_interm_indices": [0, 1, 2, 3],
               "dropout_update_query_between_window": 0.6, "corr_radius": 3, "input_size": [512, 512],
               "format": "official-v1"}


def seeds_model_config():
    s = {}
    s["full"] = json.dumps(CONFIG_FULL).encode()
    small = dict(CONFIG_FULL, backbone="resnet18", backbone_base_width=32, hidden_dim=64, dim_feedforward=256,
                 enc_layers=1, dec_layers=3, nheads=4, input_size=[128, 128])
    s["small"] = json.dumps(small, indent=1).encode()
    # The taptr.config of tests/data/official-v1/tiny-r18.weights.safetensors (keys left at defaults omitted).
    s["tiny-r18-fixture"] = (b'{"backbone": "resnet18", "hidden_dim": 64, "dim_feedforward": 128, "enc_layers": 2, '
                             b'"dec_layers": 3, "nheads": 4, "num_feature_levels": 4, "enc_n_points": 4, '
                             b'"dec_n_points": 4, "pe_temperatureH": 10, "pe_temperatureW": 10, '
                             b'"transformer_pe_temperature": 10, "sliding_window_size": 8, '
                             b'"sliding_window_stride": 4, "return_interm_indices": [0, 1, 2, 3], '
                             b'"input_size": [128, 128], "format": "official-v1"}')
    s["empty-object"] = b"{}"
    s["two-levels"] = b'{"return_interm_indices":[1,3],"num_feature_levels":2,"corr_radius":0,' \
                      b'"pe_temperatureH":1.5e1,"dropout_update_query_between_window":0}'
    # Near-valid.
    s["unknown-key"] = b'{"backbone":"resnet18","hidden_dims":64}'
    s["hidden-dim-huge"] = b'{"hidden_dim":8192}'
    s["narrowing"] = b'{"dec_layers":4294967297}'
    s["infinite"] = b'{"pe_temperatureH":1e999}'
    s["wrong-type"] = b'{"input_size":"512x512"}'
    s["json-literals"] = b'[null,true,false,-0,-1.25E-3,"\\u0041\\ud834\\udd1e",{"a":[[]]}]'
    s["deep"] = b"[" * 70 + b"]" * 70
    s["duplicate-key"] = b'{"nheads":4,"nheads":8}'
    return s


def seeds_query_file():
    s = {}
    s["header-rows"] = b"t,x,y\n0,10,20\n3,1.5,2.5\n"
    s["comments-blank"] = b"# points\n\n0, 1e2 ,3\r\n 7,0,0\n# end\n"
    s["points-property"] = b"10,20;3:5.5,6;0:0,0;"
    s["region-property"] = b"0,0,100,50"
    s["region-fractional"] = b" 12.5, 7.25, 0.5, 3e2 "
    s["no-header"] = b"0,1,2"
    s["negative"] = b"t,x,y\n0,-1,2\n"
    s["fractional-frame"] = b"1.5,2,3\n"
    s["big-frame"] = b"4294967296,1,1\n"
    s["inf-nan"] = b"0,inf,nan\n1,0x1p3,1\n"
    s["points-bad"] = b"1,2;;3,4"
    return s


def main():
    root = sys.argv[1] if len(sys.argv) > 1 else os.path.join(os.path.dirname(os.path.abspath(__file__)), "corpus")
    for name, seeds in [("safetensors", seeds_safetensors()), ("tap_clip", seeds_tap_clip()),
                        ("model_config", seeds_model_config()), ("query_file", seeds_query_file())]:
        d = os.path.join(root, name)
        os.makedirs(d, exist_ok=True)
        total = 0
        for seed, data in seeds.items():
            with open(os.path.join(d, "seed-" + seed), "wb") as f:
                f.write(data)
            total += len(data)
        print("%s: %d seeds, %d bytes" % (d, len(seeds), total))


if __name__ == "__main__":
    main()
