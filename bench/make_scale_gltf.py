# Writes a procedural glTF for the scale benchmark (bench/run_scale.sh):
# a height-field grid of N x N quads (2 N^2 triangles, positions, normals,
# UVs, indices in one .bin) with a metallic-roughness material using
# four 4096 x 4096 RGBA PNG textures (base colour, metallic-roughness,
# normal, emissive: 4 x 64 MiB = 256 MiB of texels), a camera and a sun.
#   python3 bench/make_scale_gltf.py OUT_DIR [N]   (default N 1001: 2,000,000 triangles)
import array, json, math, os, struct, sys, zlib

out = sys.argv[1]
n = int(sys.argv[2]) if len(sys.argv) > 2 else 1001
os.makedirs(out, exist_ok=True)
v = n + 1
pos, nor, uv = array.array('f'), array.array('f'), array.array('f')
for j in range(v):
    z = -1.0 + 2.0 * j / n
    for i in range(v):
        x = -1.0 + 2.0 * i / n
        y = 0.05 * math.sin(12 * x) * math.cos(9 * z)
        dx = 0.6 * math.cos(12 * x) * math.cos(9 * z)
        dz = -0.45 * math.sin(12 * x) * math.sin(9 * z)
        l = math.sqrt(dx * dx + 1 + dz * dz)
        pos.extend((x, y, z)); nor.extend((-dx / l, 1 / l, -dz / l)); uv.extend((i / n, j / n))
idx = array.array('I')
for j in range(n):
    r0, r1 = j * v, (j + 1) * v
    for i in range(n):
        a, b, c, d = r0 + i, r0 + i + 1, r1 + i + 1, r1 + i
        idx.extend((a, d, c, a, c, b))
blobs = [pos.tobytes(), nor.tobytes(), uv.tobytes(), idx.tobytes()]
offs, o = [], 0
for b in blobs:
    offs.append(o); o += len(b)
open(os.path.join(out, "grid.bin"), "wb").write(b"".join(blobs))


def png(path, side, row_fn):
    rows = [b"\x00" + row_fn(k) for k in range(8)]
    raw = b"".join(rows[(y // 256) % 8] for y in range(side))
    def chunk(t, d):
        return struct.pack(">I", len(d)) + t + d + struct.pack(">I", zlib.crc32(t + d) & 0xffffffff)
    ihdr = struct.pack(">IIBBBBB", side, side, 8, 6, 0, 0, 0)
    open(path, "wb").write(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(raw, 1)) +
                           chunk(b"IEND", b""))


S = 4096
png(os.path.join(out, "base.png"), S, lambda k: bytes([200, 120 + 10 * k, 80, 255]) * (S // 2) + bytes([60, 90, 160, 255]) * (S // 2))
png(os.path.join(out, "mr.png"), S, lambda k: bytes([0, 100 + 15 * k, 40 * (k % 2), 255]) * S)
png(os.path.join(out, "normal.png"), S, lambda k: bytes([128 + 8 * (k - 4), 128, 255, 255]) * S)
png(os.path.join(out, "emissive.png"), S, lambda k: bytes([0, 0, 0, 255]) * S)
cnt = v * v
g = {"asset": {"version": "2.0", "generator": "ibpt bench/make_scale_gltf.py"},
     "extensionsUsed": ["KHR_lights_punctual"],
     "extensions": {"KHR_lights_punctual": {"lights": [{"type": "directional", "intensity": 683 * 3.0}]}},
     "scene": 0, "scenes": [{"nodes": [0, 1, 2]}],
     "nodes": [{"mesh": 0}, {"camera": 0, "translation": [0, 1.2, 2.2], "rotation": [-0.2588, 0, 0, 0.9659]},
               {"rotation": [-0.5, 0.1, 0.1, 0.85], "extensions": {"KHR_lights_punctual": {"light": 0}}}],
     "cameras": [{"type": "perspective", "perspective": {"yfov": 0.7, "aspectRatio": 1.3333, "znear": 0.01}}],
     "buffers": [{"uri": "grid.bin", "byteLength": o}],
     "bufferViews": [{"buffer": 0, "byteOffset": offs[k], "byteLength": len(blobs[k])} for k in range(4)],
     "accessors": [
         {"bufferView": 0, "componentType": 5126, "count": cnt, "type": "VEC3", "min": [-1, -0.05, -1], "max": [1, 0.05, 1]},
         {"bufferView": 1, "componentType": 5126, "count": cnt, "type": "VEC3"},
         {"bufferView": 2, "componentType": 5126, "count": cnt, "type": "VEC2"},
         {"bufferView": 3, "componentType": 5125, "count": len(idx), "type": "SCALAR"}],
     "images": [{"uri": f} for f in ("base.png", "mr.png", "normal.png", "emissive.png")],
     "textures": [{"source": k} for k in range(4)],
     "materials": [{"name": "terrain", "pbrMetallicRoughness": {"baseColorTexture": {"index": 0},
                                                              "metallicRoughnessTexture": {"index": 1}},
                    "normalTexture": {"index": 2}, "emissiveTexture": {"index": 3}, "doubleSided": True}],
     "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "NORMAL": 1, "TEXCOORD_0": 2}, "indices": 3,
                                 "material": 0}]}]}
json.dump(g, open(os.path.join(out, "grid.gltf"), "w"))
print("wrote", out, 2 * n * n, "triangles")
