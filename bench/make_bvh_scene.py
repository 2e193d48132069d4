# Writes a procedural scene of about 2 million triangles for the BVH and
# traversal benchmarks (bench/run_embree_compare.sh, issue 11 item 9): a
# floor and a back wall lit by an area light, and a heap of overlapping
# bumpy spheres (UV spheres whose radius is modulated by a smooth pattern)
# of very different sizes, a fifth of them glass, so that camera rays,
# their bounces and the shadow rays meet deep, uneven geometry (unlike the
# nearly flat height field of make_scale_gltf.py). Two binary PLY meshes
# (diffuse and glass) and an ibpt-scene JSON; deterministic.
#   python3 bench/make_bvh_scene.py OUT_DIR [TRIANGLES]   (default 2000000; writes OUT_DIR/bvh-2m.json)
import math, os, random, struct, sys

out = sys.argv[1]
want = int(sys.argv[2]) if len(sys.argv) > 2 else 2000000
os.makedirs(os.path.join(out, "meshes"), exist_ok=True)
RINGS = 32                         # latitude rings of one sphere
SEGS = 2 * RINGS                   # longitude segments
per = 2 * SEGS * (RINGS - 1)       # triangles of one sphere: two fans at the poles, quads between
count = (want + per - 1) // per
rng = random.Random(7)


def sphere(cx, cy, cz, r, ph, fr):
    """Vertices and triangles (local indices) of one bumpy sphere."""
    verts = [(cx, cy + r, cz)]
    for i in range(1, RINGS):
        th = math.pi * i / RINGS
        for j in range(SEGS):
            fi = 2 * math.pi * j / SEGS
            x, y, z = math.sin(th) * math.cos(fi), math.cos(th), math.sin(th) * math.sin(fi)
            rr = r * (1 + 0.18 * math.sin(fr * x + ph) * math.sin(fr * y + 2 * ph) * math.sin(fr * z + 3 * ph))
            verts.append((cx + rr * x, cy + rr * y, cz + rr * z))
    verts.append((cx, cy - r, cz))
    last = len(verts) - 1
    tris = []
    for j in range(SEGS):
        tris.append((0, 1 + (j + 1) % SEGS, 1 + j))
    for i in range(RINGS - 2):
        a0, b0 = 1 + i * SEGS, 1 + (i + 1) * SEGS
        for j in range(SEGS):
            j1 = (j + 1) % SEGS
            tris.append((a0 + j, a0 + j1, b0 + j1))
            tris.append((a0 + j, b0 + j1, b0 + j))
    base = 1 + (RINGS - 2) * SEGS
    for j in range(SEGS):
        tris.append((last, base + j, base + (j + 1) % SEGS))
    return verts, tris


meshes = {"diffuse": ([], []), "glass": ([], [])}
for k in range(count):
    # Sizes spread over a decade (small ones many), centres in a heap.
    r = 0.03 * math.exp(rng.random() * math.log(10.0))
    x, z = rng.uniform(-1.2, 1.2), rng.uniform(-0.9, 0.6)
    y = r * 0.7 + rng.random() * 0.6 * (1.0 - (x * x + z * z) / 2.5) ** 2
    verts, tris = sphere(x, y, z, r, rng.random() * 6.28, rng.uniform(4.0, 11.0))
    v, t = meshes["glass" if rng.random() < 0.2 else "diffuse"]
    off = len(v)
    v.extend(verts)
    t.extend((a + off, b + off, c + off) for a, b, c in tris)

total = 0
for name, (v, t) in meshes.items():
    with open(os.path.join(out, "meshes", "blobs-%s.ply" % name), "wb") as f:
        f.write(("ply\nformat binary_little_endian 1.0\nelement vertex %d\nproperty float x\n"
                 "property float y\nproperty float z\nelement face %d\n"
                 "property list uchar int vertex_indices\nend_header\n" % (len(v), len(t))).encode())
        f.write(b"".join(struct.pack("<3f", *p) for p in v))
        f.write(b"".join(struct.pack("<B3i", 3, *tri) for tri in t))
    total += len(t)

scene = {
    "format": "ibpt-scene/1",
    "name": "bvh-2m",
    "film": {"width": 320, "height": 240},
    "camera": {"type": "thinlens", "origin": [0, 1.1, 2.9], "target": [0, 0.25, 0], "up": [0, 1, 0],
               "fov_y": 38, "aperture_radius": 0.005, "focus_distance": 3.0},
    "render": {"max_depth": 16, "rr_depth": 4},
    "materials": {
        "floor": {"type": "diffuse", "reflectance": [0.6, 0.58, 0.55]},
        "wall": {"type": "diffuse", "reflectance": [0.5, 0.5, 0.55]},
        "blob": {"type": "diffuse", "reflectance": [0.7, 0.45, 0.3]},
        "glass": {"type": "dielectric", "ior": 1.5},
        "black": {"type": "diffuse", "reflectance": [0, 0, 0]}},
    "shapes": [
        {"type": "quad", "material": "floor", "origin": [-4, 0, 4], "edge_u": [8, 0, 0], "edge_v": [0, 0, -8]},
        {"type": "quad", "material": "wall", "origin": [-4, 0, -1.5], "edge_u": [8, 0, 0], "edge_v": [0, 4, 0]},
        {"type": "mesh", "file": "meshes/blobs-diffuse.ply", "material": "blob"},
        {"type": "mesh", "file": "meshes/blobs-glass.ply", "material": "glass"},
        {"type": "quad", "material": "black", "origin": [-0.4, 2.4, -0.6], "edge_u": [0.8, 0, 0],
         "edge_v": [0, 0, 0.8], "emission": [30, 28, 25]}]}
import json
with open(os.path.join(out, "bvh-2m.json"), "w") as f:
    json.dump(scene, f, indent=1)
print("wrote", os.path.join(out, "bvh-2m.json"), total + 6, "triangles,", count, "spheres of", per)
