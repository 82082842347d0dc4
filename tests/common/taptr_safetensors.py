"""Safetensors files as the tests read and write them: clips, predictions, models.

Little-endian tensors after an 8-byte header length and a JSON header
({name: {dtype, shape, data_offsets}}, "__metadata__": {str: str}).
"""

import json
import struct

import numpy as np

DTYPES = {"BOOL": np.bool_, "U8": np.uint8, "I8": np.int8, "I16": np.int16, "I32": np.int32, "I64": np.int64,
          "F16": np.float16, "F32": np.float32, "F64": np.float64}
CODES = {np.dtype(t): code for code, t in DTYPES.items()}


def split(data):
    """(header length, {name: entry}, metadata, the bytes after the header) of a file's bytes."""
    (n,) = struct.unpack("<Q", data[:8])
    header = json.loads(data[8:8 + n].decode("utf-8"))
    metadata = header.pop("__metadata__", {})
    return n, header, metadata, data[8 + n:]


def read(path):
    """({name: ndarray}, metadata) of a file (read-only arrays; dtypes of DTYPES)."""
    with open(path, "rb") as f:
        _, entries, metadata, body = split(f.read())
    tensors = {}
    for name, e in entries.items():
        b, end = e["data_offsets"]
        a = np.frombuffer(body[b:end], dtype=np.dtype(DTYPES[e["dtype"]]).newbyteorder("<"))
        tensors[name] = a.reshape(e["shape"])
    return tensors, metadata


def write(path, tensors, metadata=None):
    """tensors {name: ndarray} (dtypes of DTYPES) in name order, and metadata {str: str} when given;
    the header padded with spaces to a multiple of 8 bytes."""
    header, blobs, offset = {}, [], 0
    for name in sorted(tensors):
        a = np.ascontiguousarray(tensors[name])
        blob = a.astype(a.dtype.newbyteorder("<"), copy=False).tobytes()
        header[name] = {"dtype": CODES[a.dtype], "shape": list(a.shape), "data_offsets": [offset, offset + len(blob)]}
        blobs.append(blob)
        offset += len(blob)
    if metadata is not None:
        header["__metadata__"] = metadata
    text = json.dumps(header).encode("utf-8")
    text += b" " * (-len(text) % 8)
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(text)) + text + b"".join(blobs))
