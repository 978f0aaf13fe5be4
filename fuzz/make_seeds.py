"""Writes the seed corpora of the fuzz targets (run from fuzz/: python3 make_seeds.py).

Pickles are made by Python's own pickler, with stand-ins for the torch
globals, so they have exactly the shape torch.save gives them; no torch needed.
"""
import collections, io, json, pickle, struct, sys, types, zipfile

torch = types.ModuleType("torch")
utils = types.ModuleType("torch._utils")
sys.modules["torch"], sys.modules["torch._utils"] = torch, utils
torch._utils = utils


def stand_in(module, name, obj):
    obj.__module__, obj.__qualname__, obj.__name__ = module, name, name
    setattr(sys.modules[module], name, obj)
    return obj


FloatStorage = stand_in("torch", "FloatStorage", type("FloatStorage", (), {}))
HalfStorage = stand_in("torch", "HalfStorage", type("HalfStorage", (), {}))
LongStorage = stand_in("torch", "LongStorage", type("LongStorage", (), {}))
rebuild = stand_in("torch._utils", "_rebuild_tensor_v2", lambda *a: None)


class Storage:
    def __init__(self, cls, key, data, elem):
        self.cls, self.key, self.data, self.numel = cls, key, data, len(data) // elem


class Tensor:
    def __init__(self, st, off, shape, stride):
        self.args = (st, off, tuple(shape), tuple(stride), False, collections.OrderedDict())

    def __reduce__(self):
        return (rebuild, self.args)


class Pickler(pickle.Pickler):
    def persistent_id(self, obj):
        if isinstance(obj, Storage):
            return ("storage", obj.cls, obj.key, "cpu", obj.numel)
        return None


def dumps(obj):
    buf = io.BytesIO()
    Pickler(buf, protocol=2).dump(obj)
    return buf.getvalue()


def archive(obj, storages):
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as z:
        z.writestr("archive/data.pkl", dumps(obj))
        z.writestr("archive/byteorder", "little")
        for s in storages:
            z.writestr(f"archive/data/{s.key}", s.data)
        z.writestr("archive/version", "3\n")
    return buf.getvalue()


f = Storage(FloatStorage, "0", struct.pack("<6f", *range(6)), 4)
h = Storage(HalfStorage, "1", struct.pack("<4e", 1.0, -2.0, 0.5, 3.0), 2)
l = Storage(LongStorage, "2", struct.pack("<q", 7), 8)
bare = collections.OrderedDict(
    [("a.weight", Tensor(f, 0, [2, 3], [3, 1])), ("a.t", Tensor(f, 0, [3, 2], [1, 3])), ("h", Tensor(h, 1, [3], [1]))]
)
lightning = {
    "epoch": 3,
    "state_dict": {"model.a.weight": Tensor(f, 0, [2, 3], [3, 1]), "model.steps": Tensor(l, 0, [], [])},
    "hyper_parameters": {"model_cfg": {"model_resolution": [96, 128], "padding_mode": "border"}},
    "optimizer_states": [{"lr": 1e-4, "betas": (0.9, 0.999)}],
}
cotracker = {"model": {"fnet.conv1.weight": Tensor(f, 2, [4], [1])}}

seeds = {"bare": (bare, [f, h]), "lightning": (lightning, [f, l]), "cotracker": (cotracker, [f])}
for name, (obj, sts) in seeds.items():
    open(f"corpus/torch_zip/{name}.pth", "wb").write(archive(obj, sts))
    open(f"corpus/pickle/{name}.pkl", "wb").write(dumps(obj))
open("corpus/pickle/opaque.pkl", "wb").write(
    b"\x80\x02}q\x00(X\x04\x00\x00\x00evilcos\nsystem\nX\x02\x00\x00\x00ls\x85RX\x01\x00\x00\x00xcbuiltins\nobject\n)\x81}bu."
)


def safetensors(tensors, meta):
    header, data = {"__metadata__": meta}, b""
    for name, (dtype, shape, raw) in tensors.items():
        header[name] = {"dtype": dtype, "shape": shape, "data_offsets": [len(data), len(data) + len(raw)]}
        data += raw
    h = json.dumps(header).encode()
    h += b" " * (-len(h) % 8)
    return struct.pack("<Q", len(h)) + h + data


cfg = json.dumps(json.load(open("../fixtures/mvtap_tiny/case.json"))["config"])
open("corpus/safetensors/small.safetensors", "wb").write(
    safetensors(
        {"a": ("F32", [2, 2], struct.pack("<4f", 1, 2, 3, 4)), "b": ("F16", [2], struct.pack("<2e", 1, 2)),
         "c": ("BF16", [1], b"\x80\x3f"), "d": ("F64", [1], struct.pack("<d", 0.5))},
        {"config": cfg},
    )
)
