# Authors the glTF test scenes with Blender's own glTF exporter (Blender
# 3.4, Debian 12's package, with python3-numpy):
#   blender -b --factory-startup --python tools/make_gltf_scenes.py -- [OUT_DIR]
# (default tests/data/gltf). Writes
#   scene.glb            hierarchy (a scaled, rotated parent with a child), a
#                        mesh with two materials (two primitives), an emissive
#                        quad, the camera "Cam", point, spot and sun lights
#   scene.gltf + .bin    the same, as separate files (GLTF_SEPARATE)
#   textured.gltf + .bin + checker.png   a textured material (a small PNG),
#                        and textured.glb with the PNG in a buffer view and
#                        the exporter's tangents
#   emissive.glb         a lamp quad whose emission is a 2 x 1 image texture
#                        (warm and black), strength 8, over a grey floor
#   glass.glb            a rough glass ball (transmission, ior) on a floor under
#                        a spot light: a caustic (bench/run_gltf_compare.sh,
#                        bench/run_convergence.sh)
#   mask.glb             an alpha MASK cut-out (4 x 4 alpha image) over a
#                        floor under a sun
#   nocamera.glb         one cube, no camera (a framing camera is made)
#   expected.json        what Blender holds, in glTF's frame (y up: x, z, -y):
#                        per object its world bounding box and triangle count,
#                        the camera, each light with ibpt's expected intensity
#   broken/              files derived from the exporter's output: truncated,
#                        a bad accessor, a missing .bin, bad URIs
import bpy, json, math, os, sys, struct
import numpy
numpy.bool = bool  # Blender 3.4's glTF add-on still uses numpy.bool
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from blender_gltf import light, principled  # noqa: E402
from mathutils import Vector

args = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
out = os.path.abspath(args[0] if args else "tests/data/gltf")
os.makedirs(os.path.join(out, "broken"), exist_ok=True)


def material(name, color, metallic=0.0, roughness=0.5, emission=None, strength=1.0, image=None):
    m, p = principled(name, color, metallic, roughness)
    if emission:
        p.inputs["Emission"].default_value = (*emission, 1)
        p.inputs["Emission Strength"].default_value = strength
    if image:
        t = m.node_tree.nodes.new("ShaderNodeTexImage")
        t.image = image
        m.node_tree.links.new(t.outputs["Color"], p.inputs["Base Color"])
    return m


def mesh_object(name, verts, faces, mats, face_mats=None, parent=None):
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts, [], faces)
    for m in mats:
        me.materials.append(m)
    if face_mats:
        for poly, mi in zip(me.polygons, face_mats):
            poly.material_index = mi
    me.update()
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    if parent:
        ob.parent = parent
    return ob


def cube(s):
    v = [(x * s, y * s, z * s) for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]
    f = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    return v, f


def gl(v):  # Blender z-up to glTF y-up
    return [v[0], v[2], -v[1]]


def build_main():
    bpy.ops.wm.read_factory_settings(use_empty=True)
    sc = bpy.context.scene
    red = material("Red", (0.8, 0.1, 0.1))
    grey = material("Grey", (0.5, 0.5, 0.5), roughness=0.8)
    gold = material("Gold", (1.0, 0.78, 0.34), metallic=1.0, roughness=0.3)
    lamp = material("Lamp", (0, 0, 0), emission=(1.0, 0.9, 0.8), strength=5.0)
    parent = bpy.data.objects.new("Parent", None)
    sc.collection.objects.link(parent)
    parent.location = (1.0, 0.0, 0.5)
    parent.rotation_euler = (0, 0, math.radians(30))
    parent.scale = (2, 2, 2)
    v, f = cube(0.25)
    child = mesh_object("Cube", v, f, [red], parent=parent)
    child.location = (0, 0.5, 0)
    mesh_object("Floor", [(-2, -2, 0), (0, -2, 0), (0, 2, 0), (-2, 2, 0), (2, -2, 0), (2, 2, 0)],
                [(0, 1, 2, 3), (1, 4, 5, 2)], [grey, gold], face_mats=[0, 1])
    mesh_object("Lamp", [(-0.5, -0.5, 2.5), (-0.5, 0.5, 2.5), (0.5, 0.5, 2.5), (0.5, -0.5, 2.5)],
                [(0, 1, 2, 3)], [lamp])
    cam = bpy.data.cameras.new("Cam")
    cam.sensor_fit = 'VERTICAL'
    cam.angle_y = math.radians(40)
    co = bpy.data.objects.new("Cam", cam)
    co.location = (0, -7, 3)
    co.rotation_euler = (math.radians(70), 0, 0)
    sc.collection.objects.link(co)
    sc.camera = co
    sc.render.resolution_x, sc.render.resolution_y = 320, 240
    light("PointL", 'POINT', 100.0, (1, -1, 3), (0, 0, 0), color=(1, 0.5, 0.25))
    light("SpotL", 'SPOT', 200.0, (-1, -1, 3), (math.radians(10), 0, 0), spot_size=math.radians(60),
          spot_blend=0.3)
    light("SunL", 'SUN', 2.0, (0, 0, 5), (math.radians(30), 0, math.radians(20)))


def expected():
    bpy.context.view_layer.update()
    exp = {"objects": {}, "lights": {}, "camera": None}
    for ob in bpy.data.objects:
        if ob.type == 'MESH':
            me = ob.data
            me.calc_loop_triangles()
            pts = [gl(ob.matrix_world @ vv.co) for vv in me.vertices]
            per_mat = {}
            for t in me.loop_triangles:
                name = me.materials[t.material_index].name
                p = per_mat.setdefault(name, {"triangles": 0, "min": [1e9] * 3, "max": [-1e9] * 3})
                p["triangles"] += 1
                for vi in t.vertices:
                    for i in range(3):
                        p["min"][i] = min(p["min"][i], pts[vi][i])
                        p["max"][i] = max(p["max"][i], pts[vi][i])
            exp["objects"][ob.name] = per_mat
        elif ob.type == 'CAMERA':
            m = ob.matrix_world
            exp["camera"] = {"name": ob.name, "origin": gl(m.translation),
                             "forward": gl((m.to_3x3() @ Vector((0, 0, -1))).normalized()),
                             "up": gl((m.to_3x3() @ Vector((0, 1, 0))).normalized()),
                             "yfov_degrees": math.degrees(ob.data.angle_y),
                             "aspect": bpy.context.scene.render.resolution_x / bpy.context.scene.render.resolution_y}
        elif ob.type == 'LIGHT':
            m = ob.matrix_world
            ld = ob.data
            e = {"type": {'POINT': "point", 'SPOT': "spot", 'SUN': "directional"}[ld.type],
                 "position": gl(m.translation),
                 "direction": gl((m.to_3x3() @ Vector((0, 0, -1))).normalized())}
            # Blender's exporter writes W / (4 pi) * 683 cd (point, spot) and
            # strength * 683 lux (sun); ibpt divides by 683 again.
            s = ld.energy if ld.type == 'SUN' else ld.energy / (4 * math.pi)
            e["emission"] = [s * c for c in ld.color]
            if ld.type == 'SPOT':
                e["outer_degrees"] = math.degrees(ld.spot_size / 2)
                e["blend"] = ld.spot_blend
            exp["lights"][ob.name] = e
    return exp


def export(path, fmt, tangents=False):
    bpy.ops.export_scene.gltf(filepath=path, export_format=fmt, export_cameras=True, export_lights=True,
                              export_apply=True, export_yup=True, export_tangents=tangents)


build_main()
exp = expected()
export(os.path.join(out, "scene.glb"), 'GLB')
export(os.path.join(out, "scene.gltf"), 'GLTF_SEPARATE')

# A textured material: a 4 x 4 checker PNG next to the .gltf.
bpy.ops.wm.read_factory_settings(use_empty=True)
img = bpy.data.images.new("checker", 4, 4)
img.pixels = [c for i in range(16) for c in ((1, 1, 1, 1) if (i + i // 4) % 2 else (0.1, 0.1, 0.1, 1))]
img.filepath_raw = os.path.join(out, "checker.png")
img.file_format = 'PNG'
img.save()
tex = material("Checker", (1, 1, 1), image=img)
ob = mesh_object("Board", [(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)], [(0, 1, 2, 3)], [tex])
uv = ob.data.uv_layers.new(name="UVMap")
for li, (u, v) in enumerate([(0, 0), (1, 0), (1, 1), (0, 1)]):
    uv.data[li].uv = (u, v)
# A sun and a camera, so that the texture can be compared with Cycles.
light("Sun", 'SUN', 3.0, (0, 0, 4), (math.radians(20), 0, 0))
tcam = bpy.data.cameras.new("TexCam")
tcam.sensor_fit = 'VERTICAL'
tcam.angle_y = math.radians(50)
tco = bpy.data.objects.new("TexCam", tcam)
tco.location = (0, -2.5, 2.5)
tco.rotation_euler = (math.radians(45), 0, 0)
bpy.context.scene.collection.objects.link(tco)
bpy.context.scene.render.resolution_x, bpy.context.scene.render.resolution_y = 320, 240
export(os.path.join(out, "textured.gltf"), "GLTF_SEPARATE")
export(os.path.join(out, "textured.glb"), "GLB", tangents=True)

# An emissive texture: a lamp quad facing down whose 2 x 1 image (a warm
# texel and a black one) drives the Principled BSDF's Emission, strength 8,
# over a grey floor (emissiveTexture, KHR_materials_emissive_strength).
bpy.ops.wm.read_factory_settings(use_empty=True)
eimg = bpy.data.images.new("emit", 2, 1)
eimg.pixels = [1.0, 0.5, 0.25, 1.0, 0.0, 0.0, 0.0, 1.0]
eimg.filepath_raw = os.path.join(out, "emit.png")
eimg.file_format = 'PNG'
eimg.save()
elamp = material("TexLamp", (0, 0, 0), emission=(1, 1, 1), strength=8.0)
et = elamp.node_tree.nodes.new("ShaderNodeTexImage")
et.image = eimg
elamp.node_tree.links.new(et.outputs["Color"], elamp.node_tree.nodes["Principled BSDF"].inputs["Emission"])
mesh_object("Floor", [(-2, -2, 0), (2, -2, 0), (2, 2, 0), (-2, 2, 0)], [(0, 1, 2, 3)],
            [material("Grey", (0.5, 0.5, 0.5), roughness=1.0)])
# Clockwise seen from above: the normal, and the emission, point down.
eob = mesh_object("TexLamp", [(-0.6, -0.3, 1.5), (-0.6, 0.3, 1.5), (0.6, 0.3, 1.5), (0.6, -0.3, 1.5)],
                  [(0, 1, 2, 3)], [elamp])
euv = eob.data.uv_layers.new(name="UVMap")
for li, (u, v) in enumerate([(0, 0), (0, 1), (1, 1), (1, 0)]):
    euv.data[li].uv = (u, v)
ecam = bpy.data.cameras.new("EmitCam")
ecam.sensor_fit = 'VERTICAL'
ecam.angle_y = math.radians(50)
eco = bpy.data.objects.new("EmitCam", ecam)
eco.location = (0, -3.5, 2.0)
eco.rotation_euler = (math.radians(60), 0, 0)
bpy.context.scene.collection.objects.link(eco)
bpy.context.scene.render.resolution_x, bpy.context.scene.render.resolution_y = 320, 240
export(os.path.join(out, "emissive.glb"), "GLB")

# Rough glass (Transmission 1, roughness 0.15, IOR 1.5: KHR_materials_
# transmission + _ior) on a grey floor under a spot light, which makes a
# caustic on the floor; and an alpha MASK cut-out (blend mode CLIP, a 4 x 4
# alpha image) leaning over the same floor under a sun.
def floor_and_camera(name, loc, rot_deg):
    mesh_object("Floor", [(-3, -3, 0), (3, -3, 0), (3, 3, 0), (-3, 3, 0)], [(0, 1, 2, 3)],
                [material("Grey", (0.5, 0.5, 0.5), roughness=1.0)])
    c = bpy.data.cameras.new(name)
    c.sensor_fit = 'VERTICAL'
    c.angle_y = math.radians(45)
    o = bpy.data.objects.new(name, c)
    o.location = loc
    o.rotation_euler = tuple(math.radians(a) for a in rot_deg)
    bpy.context.scene.collection.objects.link(o)
    bpy.context.scene.render.resolution_x, bpy.context.scene.render.resolution_y = 320, 240


bpy.ops.wm.read_factory_settings(use_empty=True)
floor_and_camera("GlassCam", (0, -3.2, 2.2), (58, 0, 0))
glass = material("Glass", (1, 1, 1), roughness=0.15)
gp = glass.node_tree.nodes["Principled BSDF"]
gp.inputs["Transmission"].default_value = 1.0
gp.inputs["IOR"].default_value = 1.5
bpy.ops.mesh.primitive_uv_sphere_add(segments=48, ring_count=24, radius=0.5, location=(0, 0, 0.5))
sph = bpy.context.active_object
sph.name = "GlassBall"
sph.data.materials.append(glass)
bpy.ops.object.shade_smooth()
light("GlassSpot", 'SPOT', 400.0, (0.8, 0.6, 2.8), (math.radians(-12), math.radians(16), 0),
      spot_size=math.radians(50), spot_blend=0.2)
export(os.path.join(out, "glass.glb"), "GLB")

bpy.ops.wm.read_factory_settings(use_empty=True)
floor_and_camera("MaskCam", (0, -3.2, 2.2), (58, 0, 0))
mimg = bpy.data.images.new("leafmask", 4, 4, alpha=True)
mimg.pixels = [c for i in range(16) for c in ((0.2, 0.7, 0.2, 1) if (i % 4 + i // 4) % 3 else (0.2, 0.7, 0.2, 0))]
mimg.filepath_raw = os.path.join(out, "leafmask.png")
mimg.file_format = 'PNG'
mimg.save()
leaf = material("Leaf", (1, 1, 1), roughness=0.9, image=mimg)
leaf.node_tree.links.new(leaf.node_tree.nodes["Image Texture"].outputs["Alpha"],
                         leaf.node_tree.nodes["Principled BSDF"].inputs["Alpha"])
leaf.blend_method = 'CLIP'
leaf.alpha_threshold = 0.5
lob = mesh_object("Leaf", [(-0.8, -0.2, 0.1), (0.8, -0.2, 0.1), (0.8, 0.4, 1.4), (-0.8, 0.4, 1.4)],
                  [(0, 1, 2, 3)], [leaf])
luv = lob.data.uv_layers.new(name="UVMap")
for li, (u, v) in enumerate([(0, 0), (1, 0), (1, 1), (0, 1)]):
    luv.data[li].uv = (u, v)
light("MaskSun", 'SUN', 3.0, (0, 0, 4), (math.radians(25), math.radians(-15), 0))
export(os.path.join(out, "mask.glb"), "GLB")

# No camera: one cube.
bpy.ops.wm.read_factory_settings(use_empty=True)
v, f = cube(0.5)
mesh_object("Solo", v, f, [material("White", (0.8, 0.8, 0.8))])
export(os.path.join(out, "nocamera.glb"), 'GLB')

json.dump(exp, open(os.path.join(out, "expected.json"), "w"), indent=1, sort_keys=True)

# ---- broken files, derived from the exporter's output ----
b = os.path.join(out, "broken")
glb = open(os.path.join(out, "scene.glb"), "rb").read()
open(os.path.join(b, "truncated.glb"), "wb").write(glb[:len(glb) // 2])
src = json.load(open(os.path.join(out, "scene.gltf")))
binname = src["buffers"][0]["uri"]


def variant(name, edit, copy_bin=True):
    d = json.loads(json.dumps(src))
    edit(d)
    json.dump(d, open(os.path.join(b, name), "w"))


def bad_accessor(d):
    d["accessors"][0]["count"] = d["accessors"][0]["count"] * 1000


def bad_index(d):
    d["meshes"][0]["primitives"][0]["attributes"]["POSITION"] = len(d["accessors"]) + 5


def missing_bin(d):
    d["buffers"][0]["uri"] = "missing.bin"


def uri(u):
    def f(d):
        d["buffers"][0]["uri"] = u
    return f


def cycle(d):
    d["nodes"][0].setdefault("children", []).append(0)


def required_ext(d):
    d["extensionsRequired"] = ["KHR_draco_mesh_compression"]
    d["extensionsUsed"] = d.get("extensionsUsed", []) + ["KHR_draco_mesh_compression"]


def unknown_ext(d):
    d["extensionsUsed"] = d.get("extensionsUsed", []) + ["EXT_fancy_thing"]


variant("bad-accessor.gltf", bad_accessor)
variant("bad-index.gltf", bad_index)
variant("missing-bin.gltf", missing_bin)
variant("uri-dotdot.gltf", uri("../" + binname))
variant("uri-absolute.gltf", uri("/etc/passwd"))
variant("uri-http.gltf", uri("http://example.com/" + binname))
variant("uri-escaped.gltf", uri("%2e%2e%2f" + binname))
variant("cycle.gltf", cycle)
variant("required-ext.gltf", required_ext)
variant("unknown-ext.gltf", unknown_ext)
import shutil
shutil.copy(os.path.join(out, binname), os.path.join(b, binname))
print("wrote", out)
