#!/usr/bin/python3
"""Test tools/convert-official-checkpoint against the official-v1 fixture.

    test-convert-official-checkpoint.py SRCDIR TMPDIR

SRCDIR is the repository root, TMPDIR a scratch directory (created if needed).  Builds the official
layout checkpoint from tests/data/official-v1/tiny-r18.weights.safetensors, converts it and variants of
it, and checks that the result holds the fixture's tensors and config byte for byte; then checks that
bad inputs are refused cleanly.  Exits non-zero and lists the failures if anything is wrong.
"""

import argparse
import json
import os
import subprocess
import sys
from collections import OrderedDict
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent / "common"))
import taptr_safetensors  # noqa: E402
from taptr_testing import Checks, run  # noqa: E402

CHECKS = Checks()
check = CHECKS.check

CONFIG_KEYS = {
    "backbone", "hidden_dim", "dim_feedforward", "enc_layers", "dec_layers", "nheads", "num_feature_levels",
    "enc_n_points", "dec_n_points", "pe_temperatureH", "pe_temperatureW", "transformer_pe_temperature",
    "sliding_window_size", "sliding_window_stride", "return_interm_indices",
    "dropout_update_query_between_window", "input_size", "format", "corr_radius", "backbone_base_width",
}
ELEMENT_SIZE = {"F16": 2, "BF16": 2, "F32": 4, "F64": 8, "U8": 1, "BOOL": 1, "I32": 4, "I64": 8}


class SafeTensors:
    """Minimal reader: raw bytes per tensor, plus header and metadata; checks the layout on the way."""

    def __init__(self, path):
        with open(path, "rb") as f:
            self.header_len, header, self.metadata, body = taptr_safetensors.split(f.read())
        self.entries = header
        self.raw = {}
        end = 0
        for name in sorted(header):
            info = header[name]
            b, e = info["data_offsets"]
            count = 1
            for d in info["shape"]:
                count *= d
            if b != end or e - b != count * ELEMENT_SIZE[info["dtype"]]:
                raise ValueError("%s: bad data_offsets for %s" % (path, name))
            end = e
            self.raw[name] = body[b:e]
        if end != len(body):
            raise ValueError("%s: %d bytes of data, header covers %d" % (path, len(body), end))

    def array(self, name):
        """Tensor as a float64 numpy array (for value comparisons across dtypes)."""
        info = self.entries[name]
        raw = self.raw[name]
        if info["dtype"] == "BF16":
            bits = np.frombuffer(raw, dtype="<u2").astype(np.uint32) << 16
            a = bits.view(np.float32)
        else:
            a = np.frombuffer(raw, dtype={"F16": "<f2", "F32": "<f4", "F64": "<f8"}[info["dtype"]])
        return a.astype(np.float64).reshape(info["shape"])


def run_tool(tool, args):
    p = run([tool] + args)
    return p.returncode, p.stdout, p.stderr


def convert_ok(tool, label, inp, out, extra=()):
    rc, _, err = run_tool(tool, [inp, out] + list(extra))
    if not check(rc == 0, "%s: converter exited %d: %s" % (label, rc, err.strip())):
        return None
    check(out in err and "tensors" in err, "%s: no summary line on stderr: %r" % (label, err))
    return SafeTensors(out)


def compare_tensors(label, ref, got, names=None):
    """Same names; identical dtype, shape and bytes (for `names`, default all)."""
    if not check(set(ref.entries) == set(got.entries),
                 "%s: tensor names differ: missing %s, extra %s" % (
                     label, sorted(set(ref.entries) - set(got.entries))[:5],
                     sorted(set(got.entries) - set(ref.entries))[:5])):
        return
    bad = []
    for name in sorted(names if names is not None else ref.entries):
        r, g = ref.entries[name], got.entries[name]
        if r["dtype"] != g["dtype"] or r["shape"] != g["shape"] or ref.raw[name] != got.raw[name]:
            bad.append(name)
    check(not bad, "%s: %d tensors differ in dtype/shape/bytes, e.g. %s" % (label, len(bad), bad[:5]))


def check_metadata(label, ref, got, entry, source_file, input_size):
    ref_cfg = json.loads(ref.metadata["taptr.config"])
    cfg = json.loads(got.metadata.get("taptr.config", "{}"))
    check(set(cfg) == CONFIG_KEYS, "%s: config keys %s, expected %s" % (label, sorted(cfg), sorted(CONFIG_KEYS)))
    for key, value in ref_cfg.items():
        check(cfg.get(key) == value, "%s: config %s = %r, fixture has %r" % (label, key, cfg.get(key), value))
    check(cfg.get("input_size") == input_size, "%s: input_size %r" % (label, cfg.get("input_size")))
    check(cfg.get("corr_radius") == 3 and cfg.get("backbone_base_width") == 64,
          "%s: corr_radius/backbone_base_width wrong: %r" % (label, cfg))
    check(cfg.get("dropout_update_query_between_window") == 0.6, "%s: dropout_update_query_between_window" % label)
    check(got.metadata.get("format") == "pt", "%s: metadata format = %r" % (label, got.metadata.get("format")))
    check(json.loads(got.metadata.get("taptr.args", "null")) == json.loads(ref.metadata["taptr.args"]),
          "%s: taptr.args differs from the fixture's" % label)
    src = json.loads(got.metadata.get("taptr.source", "{}"))
    check(src.get("file") == source_file and src.get("entry") == entry,
          "%s: taptr.source = %r, expected file %s entry %s" % (label, src, source_file, entry))
    check(got.header_len % 8 == 0, "%s: header length %d not a multiple of 8" % (label, got.header_len))
    check(all(isinstance(v, str) for v in got.metadata.values()), "%s: non-string metadata value" % label)


def expect_failure(tool, label, inp, out, must_mention=None):
    rc, _, err = run_tool(tool, [inp, out])
    check(rc != 0, "%s: converter succeeded, should have failed" % label)
    lines = [l for l in err.splitlines() if l.strip() and ": warning: " not in l]
    check(len(lines) == 1, "%s: expected a one-line error message, got %r" % (label, err))
    check(inp in err, "%s: message does not name the input file: %r" % (label, err))
    if must_mention is not None:
        check(must_mention in err, "%s: message does not mention %r: %r" % (label, must_mention, err))
    check(not os.path.exists(out), "%s: output file %s was left behind" % (label, out))
    d = os.path.dirname(out)
    leftovers = [f for f in os.listdir(d) if f.startswith(os.path.basename(out) + ".tmp-")]
    check(not leftovers, "%s: temporary files left behind: %s" % (label, leftovers))
    print("ok: %s refused: %s" % (label, lines[-1] if lines else err.strip()))


def save(obj, path):
    torch.save(obj, path)
    return path


def track_with_converted(taptr_track, model, data, tmp):
    """The converted file is a working model: taptr-track reproduces the official clip-a tracks
    (with --no-refine: the plain TAPTR output, without the sub-pixel refinement that is on by default)."""
    clip = os.path.join(data, "clip-a.safetensors")
    out = os.path.join(tmp, "clip-a.tracks.safetensors")
    p = subprocess.run([taptr_track, "--model", model, "--clip", clip, "--out", out, "--no-refine"],
                       stdout=subprocess.PIPE, stderr=subprocess.STDOUT, universal_newlines=True)
    if not check(p.returncode == 0, "taptr-track with the converted model failed: " + p.stdout):
        return
    got, ref = SafeTensors(out), SafeTensors(clip)
    tracks = np.frombuffer(got.raw["tracks"], "<f4").reshape(got.entries["tracks"]["shape"])
    ref_tracks = np.frombuffer(ref.raw["ref.tracks"], "<f4").reshape(ref.entries["ref.tracks"]["shape"])
    qframe = np.frombuffer(ref.raw["queries"], "<f4").reshape(-1, 3)[:, 0].astype(int)
    counted = np.arange(tracks.shape[1])[None, :] >= qframe[:, None]
    err = float(np.abs(tracks - ref_tracks).max(axis=-1)[counted].max())
    if check(err <= 1e-2, "converted model: clip-a tracks differ from the official ones by %g px" % err):
        print("ok: converted model tracks clip-a like the official code (max error %.2g px)" % err)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("srcdir")
    ap.add_argument("tmpdir")
    ap.add_argument("taptr_track", nargs="?", help="taptr-track binary: also track clip-a with the converted model")
    opts = ap.parse_args()
    src, tmp = os.path.abspath(opts.srcdir), os.path.abspath(opts.tmpdir)
    os.makedirs(tmp, exist_ok=True)
    tool = os.path.join(src, "tools", "convert-official-checkpoint")
    data = os.path.join(src, "tests", "data", "official-v1")
    weights = os.path.join(data, "tiny-r18.weights.safetensors")
    ref = SafeTensors(weights)

    # Start from clean outputs so that "no output left behind" means something.
    for f in os.listdir(tmp):
        if f.endswith(".safetensors") or ".safetensors.tmp-" in f:
            os.unlink(os.path.join(tmp, f))

    # (1) the official-layout checkpoint (every key "module."-prefixed, model and ema_model)
    ckpt_path = os.path.join(tmp, "tiny-r18.checkpoint.pth")
    p = subprocess.run([sys.executable, os.path.join(data, "tools", "make_checkpoint.py"), weights, ckpt_path],
                       stdout=subprocess.PIPE, stderr=subprocess.STDOUT, universal_newlines=True)
    if not check(p.returncode == 0, "make_checkpoint.py failed: " + p.stdout):
        return 1

    # (2) + (3) convert and compare with the fixture
    out = convert_ok(tool, "official", ckpt_path, os.path.join(tmp, "official.safetensors"), ["--input-size", "128x128"])
    if out is not None:
        check(len(out.entries) == 319, "official: %d tensors, expected 319" % len(out.entries))
        compare_tensors("official", ref, out)
        check_metadata("official", ref, out, "ema_model", "tiny-r18.checkpoint.pth", [128, 128])
        print("ok: official checkpoint converted, %d tensors identical" % len(out.entries))
        if opts.taptr_track:
            track_with_converted(opts.taptr_track, os.path.join(tmp, "official.safetensors"), data, tmp)

    # default input size is the official 512x512
    out = convert_ok(tool, "default-size", ckpt_path, os.path.join(tmp, "default-size.safetensors"))
    if out is not None:
        cfg = json.loads(out.metadata["taptr.config"])
        check(cfg["input_size"] == [512, 512], "default-size: input_size = %r" % cfg["input_size"])

    try:  # torch >= 2.6 needs weights_only=False for the pickled argparse.Namespace
        ckpt = torch.load(ckpt_path, map_location="cpu", weights_only=False)
    except TypeError:
        ckpt = torch.load(ckpt_path, map_location="cpu")
    sd = ckpt["model"]
    unprefixed = OrderedDict((k[len("module."):], v) for k, v in sd.items())

    # (4a) keys without the "module." prefix
    path = save({"model": unprefixed, "ema_model": OrderedDict(unprefixed), "epoch": 0, "args": ckpt["args"]},
                os.path.join(tmp, "unprefixed.pth"))
    out = convert_ok(tool, "unprefixed", path, os.path.join(tmp, "unprefixed.safetensors"), ["--input-size", "128x128"])
    if out is not None:
        compare_tensors("unprefixed", ref, out)
        check_metadata("unprefixed", ref, out, "ema_model", "unprefixed.pth", [128, 128])
        print("ok: unprefixed keys")

    # (4b) only "model" (the usual layout of main.py checkpoints without EMA); prefixed model keys plus a
    # num_batches_tracked entry that must be dropped
    model_only = OrderedDict(sd)
    model_only["module.backbone.0.body.bn1.num_batches_tracked"] = torch.tensor(7)
    path = save({"model": model_only, "epoch": 0, "args": ckpt["args"]}, os.path.join(tmp, "model-only.pth"))
    out = convert_ok(tool, "model-only", path, os.path.join(tmp, "model-only.safetensors"), ["--input-size", "128x128"])
    if out is not None:
        compare_tensors("model-only", ref, out)
        check_metadata("model-only", ref, out, "model", "model-only.pth", [128, 128])
        print("ok: model-only checkpoint")

    # (4c) model and ema_model differ: ema_model wins by default, --use model picks the other
    probe = "transformer.level_embed"
    ema = OrderedDict(unprefixed)
    ema[probe] = (unprefixed[probe].float() + 0.5).half()
    path = save({"model": sd, "ema_model": ema, "epoch": 0, "args": ckpt["args"]}, os.path.join(tmp, "differ.pth"))
    out = convert_ok(tool, "differ", path, os.path.join(tmp, "differ.safetensors"), ["--input-size", "128x128"])
    if out is not None:
        check(out.raw[probe] == ema[probe].numpy().astype("<f2").tobytes(), "differ: %s is not ema_model's" % probe)
        check(out.raw[probe] != ref.raw[probe], "differ: %s equals model's" % probe)
        compare_tensors("differ", ref, out, names=[n for n in ref.entries if n != probe])
        check(json.loads(out.metadata["taptr.source"])["entry"] == "ema_model", "differ: source entry not ema_model")
        print("ok: ema_model preferred over model")
    out = convert_ok(tool, "differ --use model", path, os.path.join(tmp, "differ-model.safetensors"),
                     ["--input-size", "128x128", "--use", "model"])
    if out is not None:
        compare_tensors("differ --use model", ref, out)
        print("ok: --use model")

    # other dtypes keep their dtype: transformer.* as float32, backbone.* as bfloat16
    mixed = OrderedDict()
    for k, v in unprefixed.items():
        mixed[k] = v.float() if k.startswith("transformer.") else v.bfloat16() if k.startswith("backbone.") else v
    path = save({"model": mixed, "args": ckpt["args"]}, os.path.join(tmp, "mixed.pth"))
    out = convert_ok(tool, "mixed", path, os.path.join(tmp, "mixed.safetensors"), ["--input-size", "128x128"])
    if out is not None:
        bad = []
        for k, v in mixed.items():
            want = {torch.float32: "F32", torch.bfloat16: "BF16", torch.float16: "F16"}[v.dtype]
            raw = (v.view(torch.int16) if v.dtype == torch.bfloat16 else v).numpy().tobytes()
            if out.entries[k]["dtype"] != want or out.raw[k] != raw or out.entries[k]["shape"] != list(v.shape):
                bad.append(k)
            elif not np.array_equal(out.array(k), v.double().numpy()):
                bad.append(k)
        check(not bad, "mixed: %d tensors wrong, e.g. %s" % (len(bad), bad[:5]))
        print("ok: float32 / bfloat16 tensors kept as they are")

    # (5) bad inputs
    path = os.path.join(tmp, "random.pth")
    with open(path, "wb") as f:
        f.write(np.random.RandomState(5).bytes(4096))
    expect_failure(tool, "random bytes", path, os.path.join(tmp, "random.safetensors"))

    args = argparse.Namespace(**vars(ckpt["args"]))
    args.dec_layers = 4
    path = save({"model": sd, "args": args}, os.path.join(tmp, "dec-layers-4.pth"))
    expect_failure(tool, "args.dec_layers = 4", path, os.path.join(tmp, "dec-layers-4.safetensors"), "dec_layers")

    missing = OrderedDict((k, v) for k, v in sd.items() if not k.startswith("module.transformer.decoder.layers.2."))
    path = save({"model": missing, "args": ckpt["args"]}, os.path.join(tmp, "missing-layer.pth"))
    expect_failure(tool, "decoder layer 2 missing", path, os.path.join(tmp, "missing-layer.safetensors"),
                   "dec_layers")

    args = argparse.Namespace(**vars(ckpt["args"]))
    args.backbone = "swin_L_384_22k"
    path = save({"model": sd, "args": args}, os.path.join(tmp, "swin.pth"))
    expect_failure(tool, "unsupported backbone", path, os.path.join(tmp, "swin.safetensors"), "backbone")

    args = argparse.Namespace(**vars(ckpt["args"]))
    args.backbone = "resnet50"  # supported, but the tensors are a ResNet-18
    path = save({"model": sd, "args": args}, os.path.join(tmp, "wrong-backbone.pth"))
    expect_failure(tool, "backbone mismatch", path, os.path.join(tmp, "wrong-backbone.safetensors"), "backbone")

    args = argparse.Namespace(**vars(ckpt["args"]))
    args.two_stage_type = "standard"
    path = save({"model": sd, "args": args}, os.path.join(tmp, "two-stage.pth"))
    expect_failure(tool, "two_stage_type", path, os.path.join(tmp, "two-stage.safetensors"), "two_stage_type")

    bad_values = OrderedDict(sd)
    bad_values["module.some.extra"] = [1, 2, 3]
    path = save({"model": bad_values, "args": ckpt["args"]}, os.path.join(tmp, "non-tensor.pth"))
    expect_failure(tool, "non-tensor value", path, os.path.join(tmp, "non-tensor.safetensors"), "not a tensor")

    path = save([1, 2, 3], os.path.join(tmp, "list.pth"))
    expect_failure(tool, "not a dict", path, os.path.join(tmp, "list.safetensors"))

    path = save({"epoch": 3, "args": ckpt["args"]}, os.path.join(tmp, "no-sd.pth"))
    expect_failure(tool, "no state dict", path, os.path.join(tmp, "no-sd.safetensors"), "no state dict")

    # A bare state_dict is read, but without args the defaults (ResNet-50, C=256) do not fit these
    # tensors: a warning for the missing args, then the consistency error.
    path = save(unprefixed, os.path.join(tmp, "bare.pth"))
    rc, _, err = run_tool(tool, [path, os.path.join(tmp, "bare.safetensors")])
    check(rc != 0 and "no 'args'" in err and "level_embed" in err,
          "bare state_dict without args: expected warning + level_embed error, got rc %d %r" % (rc, err))
    expect_failure(tool, "bare state_dict with default config", path, os.path.join(tmp, "bare.safetensors"))

    return CHECKS.exit_status()


if __name__ == "__main__":
    sys.exit(main())
