"""Writes the seed corpora of the reader fuzz targets (run from fuzz/:
python3 make_reader_seeds.py). Seeds are the fixtures' own files and small
examples of each format as the README documents it; no third-party
packages needed."""
import io, json, os, struct, zipfile, zlib

HERE = os.path.dirname(os.path.abspath(__file__))
FIX = os.path.join(HERE, "..", "fixtures")


def put(target, name, data):
    d = os.path.join(HERE, "corpus", target)
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, name), "wb") as f:
        f.write(data if isinstance(data, bytes) else data.encode())


def npy(shape, descr, payload):
    d = "{'descr': '%s', 'fortran_order': False, 'shape': %s, }" % (descr, shape)
    d += " " * ((64 - (10 + len(d) + 1) % 64) % 64) + "\n"
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(d)) + d.encode() + payload


for case in ["metrics_a", "metrics_b"]:
    for f in ["scene.npz", "pred.npz"]:
        put("npz", f"{case}_{f}", open(os.path.join(FIX, case, f), "rb").read())
z = zipfile.ZipFile(os.path.join(FIX, "metrics_a", "scene.npz"))
for n in z.namelist()[:4]:
    put("npy", n, z.read(n))
put("npy", "f4_2x2.npy", npy("(2, 2)", "<f4", struct.pack("<4f", 1, 2, 3, 4)))
put("npy", "b1.npy", npy("(3,)", "|b1", b"\x01\x00\x01"))

put("colmap", "pinhole", "# c\n1 PINHOLE 64 48 50 50 32.5 24.5\n2 OPENCV 64 48 50 51 32 24 0.1 0.01 0 0\n\0"
    "1 1 0 0 0 0 0 1 1 cam0/0.png\n\n2 0.7071068 0 0.7071068 0 1 0 0 2 cam1/0.png\n1 2 3\n")
put("colmap", "per_frame", "1 SIMPLE_RADIAL 64 48 50 32 24 0.1\n\0"
    "1 1 0 0 0 0 0 0 1 cam0/0.png\n\n2 1 0 0 0 0 0 1 1 cam0/1.png\n\n3 1 0 0 0 1 0 0 1 cam1/0.png\n\n4 1 0 0 0 0 0 2 1 cam1/1.png\n\n")

yml = "%YAML:1.0\n---\nnames: [ \"cam0\", 'cam1' ]\nK_cam0: !!opencv-matrix\n   rows: 3\n   cols: 3\n   dt: d\n   data: [ 50., 0., 32., 0., 50.,\n       24., 0., 0., 1. ]\ndist_cam0: !!opencv-matrix\n   rows: 1\n   cols: 5\n   dt: d\n   data: [ 0.1, 0.01, 0, 0, 0 ]\nH_cam0: 48\nlist:\n   - a\n   - \"b c\"\n"
put("opencv_yaml", "intri.yml", yml)
put("opencv_yaml", "extri.yml", "%YAML:1.0\nR_cam0: !!opencv-matrix\n   rows: 3\n   cols: 1\n   dt: d\n   data: [ 0.1, 0.2, 0.3 ]\nRot_cam1: !!opencv-matrix { rows: 3, cols: 3, dt: d, data: [ 1, 0, 0, 0, 1, 0, 0, 0, 1 ] }\nT_cam0: !!opencv-matrix\n   rows: 3\n   cols: 1\n   dt: d\n   data: [ 0, 0, 1 ]\n")

K = [[50, 0, 32], [0, 50, 24], [0, 0, 1]]
I = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
put("camera_json", "static.json", json.dumps({"convention": "world_to_camera", "views": {
    "cam0": {"K": K, "R": I, "t": [0, 0, 1], "distortion": [0.1, 0.01, 0, 0, 0]},
    "cam1": {"K": K, "matrix": [[1, 0, 0, 1], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}}}))
put("camera_json", "per_frame.json", json.dumps({"convention": "camera_to_world", "views": {
    "cam0": {"K": K, "frames": [{"R": I, "t": [0, 0, 0]}, {"R": I, "t": [0, 0, 1]}]},
    "cam1": {"K": sum(K, []), "R": I, "t": [1, 0, 0]}}}))

put("queries", "plain.csv", "view,t,x,y\ncam0,0,10,10\ncam1,1,20.5,30\n# comment\n\n0,3,1,1\n")
put("queries", "points.csv", "point,view,t,x,y\n1,cam0,0,10,10\n1.0,cam1,0,11,10\n\"p,2\",cam0,2,5,5\n")
put("queries", "list.json", json.dumps([{"view": "cam0", "t": 0, "x": 1, "y": 2, "point": 1},
                                        {"view": 1, "t": 1, "x": 3, "y": 4, "point": "1"}]))
put("queries", "object.json", json.dumps({"queries": [{"view": "cam1", "t": 0, "x": 1, "y": 2}]}))

rows = ["view,frame,point,x,y,visible,visibility,confidence"]
for v in range(2):
    for f in range(2):
        for p in range(2):
            rows.append(f"{v},{f},{p},{1.5 + p},{2.25 * f},1,0.9,{'NaN' if p else 0.75}")
put("tracks_csv", "two.csv", "\n".join(rows) + "\n")
put("tracks_json", "two.json", json.dumps({"format": "mvtap-tracks", "version": 1, "views": 1, "frames": 2, "points": 2,
    "view_names": ["cam0"], "threshold": 0.6, "tracks": [[[[1, 2], [None, 3]], [[1.5, 2], [4, 5]]]],
    "visibility": [[[0.5, 1], [1, 0]]], "confidence": [[[1, 1], [None, 0.25]]], "visible": [[[False, True], [True, False]]]}))

fitted = [1.9885, 0.0886, 0.6489, -0.1305, -0.9052, 0.0875, -0.4315, 0.1917, 0.7385, -0.1374,
          1.1196, -0.8216, -0.0856, -0.6639, -2.3152, 0.1519, -0.5497, 1.1984, -0.2716, 1.0637, -0.2874]
put("occlusion_model", "fitted.json", json.dumps({"weights": fitted, "prior": 0.6523, "stay": 0.8, "calibration": [0.4561, 0.667]}))
put("occlusion_model", "short.json", json.dumps({"weights": fitted[:12], "prior": 0.5, "stay": 0.8, "calibration": [1, 0]}))


def png(w, h, colour=2):
    ch = lambda t, d: struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d))
    n = {0: 1, 2: 3, 6: 4}[colour]
    raw = b"".join(b"\0" + bytes((x * 7 + y) & 255 for x in range(w * n)) for y in range(h))
    return b"\x89PNG\r\n\x1a\n" + ch(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, colour, 0, 0, 0)) + ch(b"IDAT", zlib.compress(raw)) + ch(b"IEND", b"")


put("frame", "rgb.png", png(8, 6))
put("frame", "grey.png", png(5, 3, 0))
put("frame", "rgba.png", png(4, 4, 6))

put("scene", "small", struct.pack("<5H", 2, 3, 8, 8, 2) + b"\x05\0" + struct.pack("<16f", *([2.0, 3.0, 4.0, 1.0] * 4)))
put("scene", "cams", struct.pack("<5H", 1, 2, 16, 16, 1) + b"\x07\0" + struct.pack("<9f", 50, 0, 8, 0, 50, 8, 0, 0, 1))
put("scene", "huge_dims", struct.pack("<5H", 8, 32, 65535, 65535, 64) + b"\x00\0" + b"\0" * 16)
