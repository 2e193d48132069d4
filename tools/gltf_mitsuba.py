#!/usr/bin/env python3
# Renders a glTF 2.0 binary file (.glb) in Mitsuba 3, as a third reference
# beside ibpt and Cycles (bench/run_gltf_mitsuba.sh), with its own reading
# of the file: the script parses the GLB itself (no Blender, no assimp), so
# neither ibpt's importer nor Blender's stands between the file and the image.
#
#   .venv-mitsuba/bin/python tools/gltf_mitsuba.py MODEL.glb OUT.exr W H SPP SEED
#       [--tex-filter linear|nearest|srgb-then-decode] [--emissive-cells N]
#
# What it maps (and refuses anything else, so that a silent approximation
# cannot enter a reference):
# - the node hierarchy (matrix or TRS), mesh primitives of triangles
#   (POSITION, NORMAL, TEXCOORD_0, indices), the first perspective camera;
# - materials: the glTF reference BRDF of the metallic-roughness model
#   (spec appendix B: f = mix(fresnel_mix(ior 1.5, diffuse(c), spec), metal,
#   metallic), GGX with alpha = roughness^2, height-correlated Smith G,
#   Schlick's Fresnel at the half vector), written here from the spec as a
#   Python BSDF, both sides where doubleSided; baseColorFactor x
#   baseColorTexture;
# - emission: Mitsuba's own `area` emitter (one-sided, on the side of the
#   triangle's winding normal) with radiance = emissiveFactor x
#   KHR_materials_emissive_strength x emissiveTexture; a doubleSided
#   material emits from both faces (glTF's double-sided lighting, as ibpt
#   and Cycles): every emissive triangle gets a copy of reversed winding,
#   BACK_OFFSET behind it, that emits from the back (each copy hides the
#   other's dark side, so each face shows exactly one emitter). With --emissive-cells
#   N a textured emitter is cut into 2 N^2 constant emitters per triangle
#   (cell_meshes), so that only Mitsuba's constant-emitter path is used: its
#   native bilinear textured area emitter (3.5.2 and 3.6.4 alike) lights
#   emissive.glb's floor with 0.67 of the power that its own cells, its
#   nearest-filtered native emitter and ibpt agree on
#   (bench/results/gltf-mitsuba-emissive-vm.md);
# - textures (base colour, emission) are decoded by Mitsuba (PNG, sRGB
#   transfer function) to linear floats and filtered bilinearly after
#   decoding, as the glTF spec asks ("the transfer function SHOULD be decoded
#   before performing linear interpolation"). Two controls, --tex-filter
#   `nearest` (Cycles' Closest) and `srgb-then-decode` (Cycles 3.4's order
#   for 8-bit images: the 8-bit values interpolated, then decoded; emulated
#   by an image upsampled 64x in sRGB and decoded per texel, looked up
#   nearest);
# - KHR_lights_punctual directional lights: irradiance = lux / 683 (the
#   efficacy Blender's exporter and ibpt's importer use), along the node's -Z.
# Texture coordinates are used as glTF stores them (origin at the image's
# top left, which is also Mitsuba's texture convention: check_conventions);
# a probe ray checks them on the file's first emissive primitive.
import json, math, os, struct, sys, tempfile
import numpy as np
import mitsuba as mi
import drjit as dr

mi.set_variant(os.environ.get("MI_VARIANT", "llvm_ad_rgb"))

LM_PER_W = 683.0
UPSAMPLE = 64
# How far behind a doubleSided emitter its reversed copy lies, relative to
# the scene's extent: far above float rounding, far below a pixel.
BACK_OFFSET = 1e-5
TWO_PI = 2.0 * math.pi


def read_glb(path):
    b = open(path, "rb").read()
    magic, version, length = struct.unpack_from("<III", b, 0)
    if magic != 0x46546C67 or version != 2:
        raise SystemExit(f"{path}: not a glTF 2.0 binary file")
    off, js, binc = 12, None, None
    while off < length:
        n, kind = struct.unpack_from("<II", b, off)
        chunk = b[off + 8 : off + 8 + n]
        if kind == 0x4E4F534A:
            js = json.loads(chunk)
        elif kind == 0x004E4942:
            binc = chunk
        off += 8 + n
    return js, binc


COMP = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
NCOMP = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


def accessor(g, binc, i):
    a = g["accessors"][i]
    if "sparse" in a:
        raise SystemExit("sparse accessors are not mapped")
    bv = g["bufferViews"][a["bufferView"]]
    dt = np.dtype(COMP[a["componentType"]])
    nc = NCOMP[a["type"]]
    stride = bv.get("byteStride", dt.itemsize * nc)
    start = bv.get("byteOffset", 0) + a.get("byteOffset", 0)
    out = np.empty((a["count"], nc), dtype=dt)
    for k in range(a["count"]):
        out[k] = np.frombuffer(binc, dtype=dt, count=nc, offset=start + k * stride)
    if a.get("normalized"):
        raise SystemExit("normalized accessors are not mapped")
    return out.astype(np.float64) if dt == np.float32 else out


def image_bytes(g, binc, ii):
    im = g["images"][ii]
    if "bufferView" not in im:
        raise SystemExit("only images in buffer views (GLB) are mapped")
    bv = g["bufferViews"][im["bufferView"]]
    return binc[bv.get("byteOffset", 0) : bv.get("byteOffset", 0) + bv["byteLength"]]


def node_matrix(n):
    if "matrix" in n:
        return np.array(n["matrix"], dtype=np.float64).reshape(4, 4).T
    t = np.array(n.get("translation", [0, 0, 0]), dtype=np.float64)
    x, y, z, w = n.get("rotation", [0, 0, 0, 1])
    s = np.array(n.get("scale", [1, 1, 1]), dtype=np.float64)
    r = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    m = np.eye(4)
    m[:3, :3] = r * s
    m[:3, 3] = t
    return m


def walk(g, roots):
    out = []
    stack = [(i, np.eye(4)) for i in roots]
    while stack:
        i, parent = stack.pop()
        n = g["nodes"][i]
        w = parent @ node_matrix(n)
        out.append((n, w))
        stack.extend((c, w) for c in n.get("children", []))
    return out


def bitmap_linear(png):
    """Mitsuba's decode of an 8-bit sRGB PNG: linear float RGB (H x W x 3)."""
    with tempfile.NamedTemporaryFile(suffix=".png", delete=False) as f:
        f.write(png)
        name = f.name
    try:
        bmp = mi.Bitmap(name)
        srgb = np.array(bmp.convert(mi.Bitmap.PixelFormat.RGB, mi.Struct.Type.Float32, srgb_gamma=True))
        lin = np.array(bmp.convert(mi.Bitmap.PixelFormat.RGB, mi.Struct.Type.Float32, srgb_gamma=False))
    finally:
        os.unlink(name)
    return lin, srgb


def srgb_decode(s):
    s = np.clip(s, 0.0, 1.0)
    return np.where(s <= 0.04045, s / 12.92, ((s + 0.055) / 1.055) ** 2.4)


def upsample_wrap(img, k):
    """Bilinear upsampling by k with texel centres at (i + 0.5) / n and
    repeat wrapping (the glTF sampler's default)."""
    h, w, _ = img.shape
    ys = (np.arange(h * k) + 0.5) / (h * k) * h - 0.5
    xs = (np.arange(w * k) + 0.5) / (w * k) * w - 0.5
    y0, x0 = np.floor(ys).astype(int), np.floor(xs).astype(int)
    ay, ax = (ys - y0)[:, None, None], (xs - x0)[None, :, None]
    y1, x1 = (y0 + 1) % h, (x0 + 1) % w
    y0, x0 = y0 % h, x0 % w
    r0 = img[y0][:, x0] * (1 - ax) + img[y0][:, x1] * ax
    r1 = img[y1][:, x0] * (1 - ax) + img[y1][:, x1] * ax
    return r0 * (1 - ay) + r1 * ay


def texture(arr, filt):
    # Mitsuba resamples an image under 2 x 2 texels; a row or column of one
    # texel is doubled here instead, which under repeat wrapping is the same
    # function for bilinear and nearest lookups alike.
    if arr.shape[0] == 1:
        arr = np.concatenate([arr, arr], axis=0)
    if arr.shape[1] == 1:
        arr = np.concatenate([arr, arr], axis=1)
    return mi.load_dict(
        {"type": "bitmap", "bitmap": mi.Bitmap(np.ascontiguousarray(arr, dtype=np.float32)), "raw": True,
         "filter_type": filt, "wrap_mode": "repeat"}
    )


def look_at(o, t, up):
    """The camera frame, through the API of Mitsuba 3.5 (static) or 3.6+."""
    o, t, up = (mi.ScalarPoint3f(*map(float, x)) for x in (o, t, up))
    try:
        return mi.ScalarTransform4f().look_at(origin=o, target=t, up=up)
    except TypeError:
        return mi.ScalarTransform4f.look_at(origin=o, target=t, up=up)


def ggx_d(cos_h, a):
    a2 = a * a
    d = cos_h * cos_h * (a2 - 1.0) + 1.0
    return dr.select(cos_h > 0, a2 / (dr.pi * d * d), 0.0)


def ggx_lambda(c, a):
    c2 = c * c
    t2 = dr.maximum(0.0, 1.0 - c2) / dr.maximum(c2, 1e-30)
    return 0.5 * (-1.0 + dr.sqrt(1.0 + a * a * t2))


class GltfBSDF(mi.BSDF):
    """The glTF 2.0 metallic-roughness BRDF (spec appendix B), reflection
    only (no transmission is mapped). Sampled cosine-weighted: unbiased for
    any lobe, and Mitsuba's path tracer weights it against emitter sampling
    by MIS with the pdf below."""

    def __init__(self, props, mat, base_tex):
        mi.BSDF.__init__(self, props)
        self.c = mi.Color3f(*mat["base"])
        self.tex = base_tex
        self.metal = float(mat["metal"])
        self.alpha = max(float(mat["rough"]) ** 2, 1e-3)
        self.two = bool(mat["double"])
        self.m_flags = mi.BSDFFlags.DiffuseReflection | mi.BSDFFlags.GlossyReflection | mi.BSDFFlags.FrontSide
        if self.two:
            self.m_flags = self.m_flags | mi.BSDFFlags.BackSide
        self.m_components = [self.m_flags]

    def _f(self, si, wo):
        wi = si.wi
        flip = wi.z < 0
        s = dr.select(flip, -1.0, 1.0)
        li = mi.Vector3f(wi.x, wi.y, wi.z * s)
        lo = mi.Vector3f(wo.x, wo.y, wo.z * s)
        ok = (li.z > 0) & (lo.z > 0)
        if not self.two:
            ok &= ~flip
        h = dr.normalize(li + lo)
        oh = dr.maximum(dr.dot(lo, h), 0.0)
        a = self.alpha
        spec = ggx_d(h.z, a) / (1.0 + ggx_lambda(li.z, a) + ggx_lambda(lo.z, a)) / (4.0 * li.z * lo.z)
        m5 = dr.power(dr.clip(1.0 - oh, 0.0, 1.0), 5)
        fs = 0.04 + 0.96 * m5
        c = self.c
        if self.tex is not None:
            c = c * self.tex.eval(si)
        fm = (c + (1.0 - c) * m5) * spec
        fp = c * (dr.inv_pi * (1.0 - fs)) + fs * spec
        f = self.metal * fm + (1.0 - self.metal) * fp
        return dr.select(ok, f * lo.z, 0.0), dr.select(ok, lo.z * dr.inv_pi, 0.0)

    def sample(self, ctx, si, sample1, sample2, active=True):
        lo = mi.warp.square_to_cosine_hemisphere(sample2)
        s = dr.select(si.wi.z < 0, -1.0, 1.0)
        wo = mi.Vector3f(lo.x, lo.y, lo.z * s)
        val, pdf = self._f(si, wo)
        bs = dr.zeros(mi.BSDFSample3f)
        bs.wo = wo
        bs.pdf = pdf
        bs.eta = 1.0
        bs.sampled_type = mi.UInt32(+mi.BSDFFlags.DiffuseReflection)
        bs.sampled_component = mi.UInt32(0)
        return bs, dr.select(pdf > 0, val / dr.maximum(pdf, 1e-30), 0.0)

    def eval(self, ctx, si, wo, active=True):
        return self._f(si, wo)[0]

    def pdf(self, ctx, si, wo, active=True):
        return self._f(si, wo)[1]

    def eval_pdf(self, ctx, si, wo, active=True):
        return self._f(si, wo)

    def traverse(self, callback):
        pass

    def parameters_changed(self, keys):
        pass

    def to_string(self):
        return "GltfBSDF"


def filtered(lin, srgb, scale, how):
    """A texture of linear values x scale, looked up as `how` says (see the
    header: linear, nearest, srgb-then-decode)."""
    if how == "linear":
        return texture(lin * scale, "bilinear")
    if how == "nearest":
        return texture(lin * scale, "nearest")
    return texture(srgb_decode(upsample_wrap(srgb, UPSAMPLE)) * scale, "nearest")


def tex_mean(tex, uvs):
    """Mitsuba's own lookups of `tex` at uvs (N x Q x 2), averaged over Q."""
    n, q, _ = uvs.shape
    si = dr.zeros(mi.SurfaceInteraction3f, n * q)
    flat = uvs.reshape(-1, 2).astype(np.float32)
    si.uv = mi.Point2f(flat[:, 0], flat[:, 1])
    v = tex.eval(si)
    rgb = np.stack([np.array(v.x), np.array(v.y), np.array(v.z)], axis=1)
    return rgb.reshape(n, q, 3).mean(axis=1)


def tri_mesh(name, p, props):
    """A one-triangle Mitsuba mesh of the corners p (3 x 3)."""
    mesh = mi.Mesh(name, 3, 1, props)
    prm = mi.traverse(mesh)
    prm["vertex_positions"] = dr.ravel(mi.Point3f(*[p[:, j].astype(np.float32) for j in range(3)]))
    prm["faces"] = mi.UInt32([0, 1, 2])
    prm.update()
    return mesh


def back_copies(tris, rads, bsdf_name, extent):
    """The reversed copies of emissive triangles (BACK_OFFSET behind each):
    constant emitters of radiance rads[k] seen from the back."""
    out = []
    for k, (p, r) in enumerate(zip(tris, rads)):
        nrm = np.cross(p[1] - p[0], p[2] - p[0])
        nrm /= np.linalg.norm(nrm)
        q = p[[0, 2, 1]] - nrm * (BACK_OFFSET * extent)
        props = mi.Properties()
        props["bsdf"] = mi.load_dict({"type": bsdf_name})
        props["emitter"] = mi.load_dict({"type": "area", "radiance": {"type": "rgb", "value": list(r)}})
        out.append(tri_mesh(f"back{k}", q, props))
    return out


def cell_meshes(pos, uv, idx, tex, n, bsdf_name, two=False, extent=1.0):
    """The textured emitter as constant ones: each triangle cut into n^2
    triangles of a barycentric grid, each an `area` emitter of constant
    radiance, the texture's mean over it (Mitsuba's lookups at the centroids
    of a 4 x 4 finer grid). Only Mitsuba's constant-emitter path is used
    then, the one the constant-emission control checks against ibpt."""
    sub = []
    for a, b in ((i, j) for i in range(n) for j in range(n - i)):
        sub.append(((a, b), (a + 1, b), (a, b + 1)))
        if a + b < n - 1:
            sub.append(((a + 1, b), (a + 1, b + 1), (a, b + 1)))
    fine = []
    m = 4
    for a, b in ((i, j) for i in range(m) for j in range(m - i)):
        fine.append(((a + 1 / 3) / m, (b + 1 / 3) / m))
        if a + b < m - 1:
            fine.append(((a + 2 / 3) / m, (b + 2 / 3) / m))
    fine = np.array(fine)
    tris, uvq = [], []
    for t in idx:
        P, U = pos[t], uv[t]
        for s_ in sub:
            bc = np.array([[(n - i - j) / n, i / n, j / n] for i, j in s_])
            tris.append(bc @ P)
            cu = bc @ U
            w = np.c_[1 - fine.sum(axis=1), fine]
            uvq.append(w @ cu)
    rad = tex_mean(tex, np.array(uvq))
    out = []
    for k, (p, r) in enumerate(zip(tris, rad)):
        if r.max() <= 0:
            em = None
        else:
            em = mi.load_dict({"type": "area", "radiance": {"type": "rgb", "value": r.tolist()}})
        props = mi.Properties()
        props["bsdf"] = mi.load_dict({"type": bsdf_name})
        if em is not None:
            props["emitter"] = em
        out.append(tri_mesh(f"cell{k}", p, props))
    if two:
        lit = [(p, r.tolist()) for p, r in zip(tris, rad) if r.max() > 0]
        out += back_copies([p for p, _ in lit], [r for _, r in lit], bsdf_name, extent)
    return out


def build(path, W, H, spp, seed, efilt, cells=0):
    g, binc = read_glb(path)
    for e in g.get("extensionsRequired", []):
        if e != "KHR_lights_punctual":
            raise SystemExit(f"{path}: required extension {e} is not mapped")
    scene = {"type": "scene", "integrator": {"type": "path", "max_depth": 64, "hide_emitters": False}}
    roots = g["scenes"][g.get("scene", 0)]["nodes"]
    mats = []
    for i, m in enumerate(g.get("materials", [])):
        p = m.get("pbrMetallicRoughness", {})
        ext = m.get("extensions", {})
        for k in ext:
            if k != "KHR_materials_emissive_strength":
                raise SystemExit(f"{path}: material extension {k} is not mapped")
        if m.get("alphaMode", "OPAQUE") != "OPAQUE" or "normalTexture" in m or "metallicRoughnessTexture" in p:
            raise SystemExit(f"{path}: material {i}: alpha modes, normal and metallic-roughness textures are not mapped")
        mat = {"base": p.get("baseColorFactor", [1, 1, 1, 1])[:3], "metal": p.get("metallicFactor", 1.0),
               "rough": p.get("roughnessFactor", 1.0), "double": m.get("doubleSided", False)}
        tex = None
        if "baseColorTexture" in p:
            if p["baseColorTexture"].get("texCoord", 0) or "extensions" in p["baseColorTexture"]:
                raise SystemExit("only TEXCOORD_0 without a transform is mapped")
            lin, srgb = bitmap_linear(image_bytes(g, binc, g["textures"][p["baseColorTexture"]["index"]]["source"]))
            tex = filtered(lin, srgb, 1.0, efilt)
        name = f"gltf_bsdf_{i}"
        mi.register_bsdf(name, lambda props, mat=mat, tex=tex: GltfBSDF(props, mat, tex))
        em = None
        scale = np.array(m.get("emissiveFactor", [0, 0, 0]), dtype=np.float64) * ext.get(
            "KHR_materials_emissive_strength", {}
        ).get("emissiveStrength", 1.0)
        if scale.max() > 0:
            if "emissiveTexture" in m:
                if m["emissiveTexture"].get("texCoord", 0) or "extensions" in m["emissiveTexture"]:
                    raise SystemExit("only TEXCOORD_0 without a transform is mapped")
                lin, srgb = bitmap_linear(image_bytes(g, binc, g["textures"][m["emissiveTexture"]["index"]]["source"]))
                rad = filtered(lin, srgb, scale, efilt)
                em = {"type": "area", "radiance": rad, "textured": True}
            else:
                em = {"type": "area", "radiance": {"type": "rgb", "value": scale.tolist()}}
        if em is not None:
            em["two"] = bool(m.get("doubleSided", False))
        mats.append((name, em))
    cam = None
    probe = None
    k = 0
    # The scene's extent (for BACK_OFFSET): the largest world coordinate.
    extent = 1e-3
    for n, w in walk(g, roots):
        if "mesh" in n:
            for prim in g["meshes"][n["mesh"]]["primitives"]:
                pp = accessor(g, binc, prim["attributes"]["POSITION"])
                extent = max(extent, float(np.abs((np.c_[pp, np.ones(len(pp))] @ w.T)[:, :3]).max()))
    for n, w in walk(g, roots):
        if "camera" in n and cam is None:
            c = g["cameras"][n["camera"]]
            if c["type"] != "perspective":
                raise SystemExit("only perspective cameras are mapped")
            o, fwd, up = w[:3, 3], -w[:3, 2], w[:3, 1]
            cam = {
                "type": "perspective", "fov": math.degrees(c["perspective"]["yfov"]), "fov_axis": "y",
                "near_clip": 1e-3, "far_clip": 1e4,
                "to_world": look_at(o, o + fwd, up),
                "film": {"type": "hdrfilm", "width": W, "height": H, "rfilter": {"type": "box"},
                         "pixel_format": "rgb"},
                "sampler": {"type": "independent", "sample_count": spp, "seed": seed},
            }
        lp = n.get("extensions", {}).get("KHR_lights_punctual")
        if lp is not None:
            l = g["extensions"]["KHR_lights_punctual"]["lights"][lp["light"]]
            if l["type"] != "directional":
                raise SystemExit("only directional punctual lights are mapped")
            d = -w[:3, 2] / np.linalg.norm(w[:3, 2])
            e = np.array(l.get("color", [1, 1, 1])) * l.get("intensity", 1.0) / LM_PER_W
            scene[f"light{k}"] = {"type": "directional", "direction": d.tolist(),
                                  "irradiance": {"type": "rgb", "value": e.tolist()}}
            k += 1
        if "mesh" not in n:
            continue
        nm = np.linalg.inv(w[:3, :3]).T
        for pi_, prim in enumerate(g["meshes"][n["mesh"]]["primitives"]):
            if prim.get("mode", 4) != 4:
                raise SystemExit("only triangle primitives are mapped")
            at = prim["attributes"]
            pos = accessor(g, binc, at["POSITION"])
            pos = (np.c_[pos, np.ones(len(pos))] @ w.T)[:, :3]
            idx = accessor(g, binc, prim["indices"]).reshape(-1, 3).astype(np.uint32) if "indices" in prim else \
                np.arange(len(pos), dtype=np.uint32).reshape(-1, 3)
            name, em = mats[prim["material"]] if "material" in prim else (None, None)
            if name is None:
                raise SystemExit("primitives without a material are not mapped")
            uv = accessor(g, binc, at["TEXCOORD_0"]) if "TEXCOORD_0" in at else None
            if em is not None and em.get("textured") and cells:
                if uv is None:
                    raise SystemExit("an emissive texture on a primitive without TEXCOORD_0")
                for c in cell_meshes(pos, uv, idx, em["radiance"], cells, name, em["two"], extent):
                    scene[f"shape{k}"] = c
                    k += 1
                continue
            props = mi.Properties()
            props["bsdf"] = mi.load_dict({"type": name})
            if em is not None:
                props["emitter"] = mi.load_dict({"type": "area", "radiance": em["radiance"]})
                if em["two"]:
                    # The whole primitive reversed and BACK_OFFSET behind
                    # (flat triangles: each moved along its own normal).
                    bp = mi.Properties()
                    bp["bsdf"] = mi.load_dict({"type": name})
                    bp["emitter"] = mi.load_dict({"type": "area", "radiance": em["radiance"]})
                    tri = pos[idx]
                    nrm = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
                    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
                    tri = tri[:, [0, 2, 1]] - nrm[:, None, :] * (BACK_OFFSET * extent)
                    bm = mi.Mesh(f"b{k}", 3 * len(idx), len(idx), bp, has_vertex_texcoords=uv is not None)
                    bprm = mi.traverse(bm)
                    flat = tri.reshape(-1, 3)
                    bprm["vertex_positions"] = dr.ravel(mi.Point3f(*[flat[:, j].astype(np.float32) for j in range(3)]))
                    bprm["faces"] = mi.UInt32(np.arange(3 * len(idx), dtype=np.uint32))
                    if uv is not None:
                        buv = uv[idx][:, [0, 2, 1]].reshape(-1, 2)
                        bprm["vertex_texcoords"] = dr.ravel(mi.Point2f(*[buv[:, j].astype(np.float32) for j in range(2)]))
                    bprm.update()
                    scene[f"shape{k}"] = bm
                    k += 1
            mesh = mi.Mesh(f"m{k}", len(pos), len(idx), props, has_vertex_normals="NORMAL" in at,
                           has_vertex_texcoords="TEXCOORD_0" in at)
            prm = mi.traverse(mesh)
            prm["vertex_positions"] = dr.ravel(mi.Point3f(*[pos[:, j].astype(np.float32) for j in range(3)]))
            prm["faces"] = dr.ravel(mi.Vector3u(*[idx[:, j] for j in range(3)]))
            if "NORMAL" in at:
                nr = accessor(g, binc, at["NORMAL"]) @ nm.T
                nr /= np.linalg.norm(nr, axis=1, keepdims=True)
                prm["vertex_normals"] = dr.ravel(mi.Normal3f(*[nr[:, j].astype(np.float32) for j in range(3)]))
            if uv is not None:
                prm["vertex_texcoords"] = dr.ravel(mi.Point2f(*[uv[:, j].astype(np.float32) for j in range(2)]))
            prm.update()
            if em is not None and probe is None and uv is not None:
                probe = (pos[idx[0]], uv[idx[0]])
            scene[f"shape{k}"] = mesh
            k += 1
    if cam is None:
        raise SystemExit(f"{path}: no camera")
    scene["sensor"] = cam
    return mi.load_dict(scene), probe


def check_conventions():
    """Mitsuba's texture v must grow down the image, as glTF's does: a
    lookup at v = 0.25 of a 2 x 2 image must give its top row."""
    a = np.zeros((2, 2, 3), np.float32)
    a[0, :, 0] = 1.0
    got = tex_mean(texture(a, "nearest"), np.array([[[0.5, 0.25]], [[0.5, 0.75]]]))
    if not (got[0, 0] == 1.0 and got[1, 0] == 0.0):
        raise SystemExit(f"Mitsuba's texture origin is not at the top left: {got}")


def check_probe(sc, probe):
    """A ray at the centroid of the first emissive triangle, from the side
    its winding normal faces: the hit's uv must be the barycentric mix of
    the glTF texcoords (no flip on the way into Mitsuba)."""
    if probe is None:
        return
    p, uv = probe
    cen, uvc = p.mean(axis=0), uv.mean(axis=0)
    nrm = np.cross(p[1] - p[0], p[2] - p[0])
    nrm /= np.linalg.norm(nrm)
    o = cen + nrm
    ray = mi.Ray3f(mi.Point3f(*o.tolist()), mi.Vector3f(*(-nrm).tolist()))
    si = sc.ray_intersect(ray)
    got = np.array([si.uv.x[0], si.uv.y[0]])
    if not np.allclose(got, uvc, atol=1e-4):
        raise SystemExit(f"texcoord probe: Mitsuba has uv {got}, the file {uvc}")


def main():
    a = sys.argv[1:]
    efilt = "linear"
    if "--tex-filter" in a:
        i = a.index("--tex-filter")
        efilt = a[i + 1]
        del a[i : i + 2]
        if efilt not in ("linear", "nearest", "srgb-then-decode"):
            raise SystemExit("--tex-filter linear|nearest|srgb-then-decode")
    cells = 0
    if "--emissive-cells" in a:
        i = a.index("--emissive-cells")
        cells = int(a[i + 1])
        del a[i : i + 2]
    path, out, W, H, spp, seed = a[0], a[1], int(a[2]), int(a[3]), int(a[4]), int(a[5])
    check_conventions()
    sc, probe = build(path, W, H, spp, seed, efilt, cells)
    check_probe(sc, probe)
    img = mi.render(sc, spp=spp, seed=seed)
    mi.Bitmap(img).write(out)
    print("rendered", out)


if __name__ == "__main__":
    main()
