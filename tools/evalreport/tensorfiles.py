# SPDX-License-Identifier: LGPL-2.1-or-later
"""Reading and writing safetensors files (clips, predictions and their subsets)."""

import json
import os
from pathlib import Path

import numpy as np

from evalreport.common import Failure

_DTYPES = {"F64": "<f8", "F32": "<f4", "F16": "<f2", "I64": "<i8", "I32": "<i4", "I16": "<i2",
           "I8": "i1", "U64": "<u8", "U32": "<u4", "U16": "<u2", "U8": "u1", "BOOL": "?"}
_DTYPE_NAMES = {np.dtype(v).str: k for k, v in _DTYPES.items()}


def read_safetensors(path, names=None):
    """Returns ({name: array}, metadata); only the tensors in names when it is given."""
    try:
        with open(path, "rb") as f:
            n = int.from_bytes(f.read(8), "little")
            header = json.loads(f.read(n))
            meta = header.pop("__metadata__", {}) or {}
            base = 8 + n
            out = {}
            for name, info in header.items():
                if names is not None and name not in names:
                    continue
                start, end = info["data_offsets"]
                f.seek(base + start)
                buf = f.read(end - start)
                dtype = np.dtype(_DTYPES[info["dtype"]])
                out[name] = np.frombuffer(buf, dtype=dtype).reshape(info["shape"])
    except (OSError, ValueError, KeyError) as e:
        raise Failure(f"{path}: cannot read safetensors file ({e})")
    if names is not None:
        missing = [x for x in names if x not in out]
        if missing:
            raise Failure(f"{path}: no tensor {missing[0]}")
    return out, meta


def write_safetensors(path, tensors, meta=None):
    """Writes {name: array} (little-endian, C order) atomically."""
    header = {}
    blobs = []
    offset = 0
    for name in sorted(tensors):
        a = np.ascontiguousarray(tensors[name])
        a = a.astype(a.dtype.newbyteorder("<"), copy=False)
        key = a.dtype.str if a.dtype != np.bool_ else np.dtype("?").str
        data = a.tobytes()
        header[name] = {"dtype": _DTYPE_NAMES[key], "shape": list(a.shape),
                        "data_offsets": [offset, offset + len(data)]}
        blobs.append(data)
        offset += len(data)
    if meta:
        header["__metadata__"] = {str(k): str(v) for k, v in meta.items()}
    text = json.dumps(header, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 8)
    tmp = Path(str(path) + ".tmp")
    with open(tmp, "wb") as f:
        f.write(len(text).to_bytes(8, "little"))
        f.write(text)
        for b in blobs:
            f.write(b)
    os.replace(tmp, path)
