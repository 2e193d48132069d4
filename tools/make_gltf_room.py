# Authors a "production user" room with Blender 3.4's own glTF exporter, for
# the hands-on comparison with Cycles (bench/results/gltf-handson-vm.md):
#   blender -b --factory-startup --python tools/make_gltf_room.py -- OUT_DIR [TEX]
# Writes OUT_DIR/room.glb and OUT_DIR/room.gltf + room.bin + images (TEX x TEX
# texels each, default 64), and OUT_DIR/sky.hdr (a procedural 256 x 128
# equirectangular sky with a bright sun blob). The room: a floor with an
# sRGB checker base colour, a normal map (raised tiles, tangents exported)
# and a metallic-roughness texture (G roughness, B metallic stripes), three
# walls, a gold sphere (metal, rough 0.25), a red rough cube, a glass ball
# (KHR_materials_transmission, ior 1.5), a leaf quad cut out by an alpha
# MASK, a point, a spot and a sun light, two cameras ("CamA" animated along
# x over frames 1..24, "CamB" still), and a node hierarchy: an empty
# "Turntable" (scaled, rotated about z over frames 1..24) holding the sphere
# and the cube.
import bpy, math, os, sys
import numpy
numpy.bool = bool  # Blender 3.4's glTF add-on still uses numpy.bool
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from blender_gltf import light, principled  # noqa: E402

args = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
out = os.path.abspath(args[0] if args else "/tmp/room")
N = int(args[1]) if len(args) > 1 else 64
os.makedirs(out, exist_ok=True)
bpy.ops.wm.read_factory_settings(use_empty=True)
sc = bpy.context.scene
sc.render.fps = 24
sc.frame_start, sc.frame_end = 1, 24
sc.render.resolution_x, sc.render.resolution_y = 320, 240


def image(name, fn, colorspace='sRGB', alpha=False):
    img = bpy.data.images.new(name, N, N, alpha=alpha)
    px = numpy.zeros((N, N, 4))
    for j in range(N):
        for i in range(N):
            px[j, i] = fn(i / N, j / N)
    img.pixels = px.reshape(-1).tolist()
    img.filepath_raw = os.path.join(out, name + ".png")
    img.file_format = 'PNG'
    img.save()
    img.colorspace_settings.name = colorspace
    return img


checker = image("floor_albedo", lambda u, v: (0.8, 0.7, 0.5, 1) if (int(u * 8) + int(v * 8)) % 2 else
                (0.15, 0.2, 0.3, 1))


def tile_normal(u, v):
    # Raised tiles: the normal leans outward in a groove band at each tile's edge.
    fu, fv = (u * 8) % 1, (v * 8) % 1
    nx = -0.5 if fu < 0.1 else (0.5 if fu > 0.9 else 0.0)
    ny = -0.5 if fv < 0.1 else (0.5 if fv > 0.9 else 0.0)
    nz = 1.0
    s = math.sqrt(nx * nx + ny * ny + nz * nz)
    return (nx / s * 0.5 + 0.5, ny / s * 0.5 + 0.5, nz / s * 0.5 + 0.5, 1)


normal = image("floor_normal", tile_normal, 'Non-Color')
orm = image("floor_mr", lambda u, v: (1, 0.2 if int(u * 4) % 2 else 0.8, 1.0 if int(u * 4) % 2 else 0.0, 1),
            'Non-Color')
leaf = image("leaf", lambda u, v: (0.2, 0.6, 0.1, 1.0 if (u - 0.5) ** 2 + ((v - 0.5) * 2) ** 2 < 0.2 else 0.0),
             'sRGB', alpha=True)


def material(name, color, metallic=0.0, roughness=0.5, transmission=0.0, ior=1.5):
    return principled(name, color, metallic, roughness, Transmission=transmission, IOR=ior)


floor, fp = material("Floor", (1, 1, 1), roughness=1.0)
nt = floor.node_tree
t = nt.nodes.new("ShaderNodeTexImage"); t.image = checker
nt.links.new(t.outputs["Color"], fp.inputs["Base Color"])
tn = nt.nodes.new("ShaderNodeTexImage"); tn.image = normal
nm = nt.nodes.new("ShaderNodeNormalMap")
nt.links.new(tn.outputs["Color"], nm.inputs["Color"])
nt.links.new(nm.outputs["Normal"], fp.inputs["Normal"])
tm = nt.nodes.new("ShaderNodeTexImage"); tm.image = orm
sep = nt.nodes.new("ShaderNodeSeparateColor")
nt.links.new(tm.outputs["Color"], sep.inputs["Color"])
nt.links.new(sep.outputs["Green"], fp.inputs["Roughness"])
nt.links.new(sep.outputs["Blue"], fp.inputs["Metallic"])
wall, _ = material("Wall", (0.7, 0.7, 0.7), roughness=1.0)
back, _ = material("BackWall", (0.2, 0.35, 0.6), roughness=0.9)
gold, _ = material("Gold", (1.0, 0.78, 0.34), metallic=1.0, roughness=0.25)
red, _ = material("RedPlastic", (0.8, 0.08, 0.05), roughness=0.6)
glass, _ = material("Glass", (1, 1, 1), roughness=0.0, transmission=1.0, ior=1.5)
leafm, lp = material("Leaf", (1, 1, 1), roughness=0.8)
lt = leafm.node_tree.nodes.new("ShaderNodeTexImage"); lt.image = leaf
leafm.node_tree.links.new(lt.outputs["Color"], lp.inputs["Base Color"])
leafm.node_tree.links.new(lt.outputs["Alpha"], lp.inputs["Alpha"])
leafm.blend_method = 'CLIP'
leafm.alpha_threshold = 0.5
leafm.use_backface_culling = False


def quad(name, verts, mat, uv=True):
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts, [], [(0, 1, 2, 3)])
    me.materials.append(mat)
    if uv:
        layer = me.uv_layers.new(name="UVMap")
        for li, c in enumerate([(0, 0), (1, 0), (1, 1), (0, 1)]):
            layer.data[li].uv = c
    me.update()
    ob = bpy.data.objects.new(name, me)
    sc.collection.objects.link(ob)
    return ob


quad("FloorQ", [(-3, -3, 0), (3, -3, 0), (3, 3, 0), (-3, 3, 0)], floor)
quad("WallBack", [(-3, 3, 0), (3, 3, 0), (3, 3, 3), (-3, 3, 3)], back)
quad("WallLeft", [(-3, -3, 0), (-3, 3, 0), (-3, 3, 3), (-3, -3, 3)], wall)
quad("WallRight", [(3, 3, 0), (3, -3, 0), (3, -3, 3), (3, 3, 3)], wall)
leafo = quad("LeafQ", [(-1.6, 0.8, 0.2), (-0.6, 0.8, 0.2), (-0.6, 0.8, 1.6), (-1.6, 0.8, 1.6)], leafm)

turn = bpy.data.objects.new("Turntable", None)
sc.collection.objects.link(turn)
turn.location = (0.6, 0.5, 0)
turn.scale = (1.2, 1.2, 1.2)
for f, r in ((1, 0.0), (24, 90.0)):
    turn.rotation_euler = (0, 0, math.radians(r))
    turn.keyframe_insert("rotation_euler", frame=f)
for fc in turn.animation_data.action.fcurves:
    for k in fc.keyframe_points:
        k.interpolation = 'LINEAR'
bpy.ops.mesh.primitive_uv_sphere_add(segments=32, ring_count=16, radius=0.45, location=(0, 0, 0))
sph = bpy.context.active_object; sph.name = "GoldSphere"
bpy.ops.object.shade_smooth()
sph.data.materials.append(gold)
sph.parent = turn; sph.location = (0.6, 0, 0.45 / 1.2 * 1.2)
bpy.ops.mesh.primitive_cube_add(size=0.6, location=(0, 0, 0))
cub = bpy.context.active_object; cub.name = "RedCube"
cub.data.materials.append(red)
cub.parent = turn; cub.location = (-0.6, 0.2, 0.3)
bpy.ops.mesh.primitive_uv_sphere_add(segments=32, ring_count=16, radius=0.4, location=(1.4, -1.2, 0.4))
gb = bpy.context.active_object; gb.name = "GlassBall"
bpy.ops.object.shade_smooth()
gb.data.materials.append(glass)


light("PointL", 'POINT', 150.0, (-1.5, -1.0, 2.5), (0, 0, 0), color=(1, 0.85, 0.7))
light("SpotL", 'SPOT', 300.0, (1.5, -0.5, 2.8), (math.radians(15), 0, math.radians(20)),
      spot_size=math.radians(50), spot_blend=0.2)
light("SunL", 'SUN', 1.5, (0, 0, 5), (math.radians(40), 0, math.radians(-30)), color=(1, 0.95, 0.9))


def camera(name, loc, rot, fov):
    cd = bpy.data.cameras.new(name)
    cd.sensor_fit = 'VERTICAL'
    cd.angle_y = math.radians(fov)
    co = bpy.data.objects.new(name, cd)
    co.location = loc
    co.rotation_euler = rot
    sc.collection.objects.link(co)
    return co


ca = camera("CamA", (0, -6.5, 1.8), (math.radians(82), 0, 0), 45)
for f, x in ((1, -0.8), (24, 0.8)):
    ca.location = (x, -6.5, 1.8)
    ca.keyframe_insert("location", frame=f)
for fc in ca.animation_data.action.fcurves:
    for k in fc.keyframe_points:
        k.interpolation = 'LINEAR'
camera("CamB", (-2.4, -2.4, 2.6), (math.radians(60), 0, math.radians(-40)), 60)
sc.camera = ca
sc.frame_set(1)

for fmt, fn in (('GLB', "room.glb"), ('GLTF_SEPARATE', "room.gltf")):
    bpy.ops.export_scene.gltf(filepath=os.path.join(out, fn), export_format=fmt, export_cameras=True,
                              export_lights=True, export_apply=True, export_yup=True, export_tangents=True,
                              export_animations=True)

# A procedural sky (equirectangular, Radiance HDR): a blue gradient and a sun blob.
W, H = 256, 128
sky = bpy.data.images.new("sky", W, H, float_buffer=True)
px = numpy.zeros((H, W, 4))
for j in range(H):
    el = (j + 0.5) / H * math.pi - math.pi / 2  # Blender's rows go bottom up
    for i in range(W):
        az = (i + 0.5) / W * 2 * math.pi
        base = (0.3, 0.45, 0.8) if el > 0 else (0.15, 0.12, 0.1)
        k = 0.6 + 0.4 * max(el, 0) / (math.pi / 2)
        d = math.acos(max(-1, min(1, math.cos(el) * math.cos(el - 0.6) * math.cos(az - 1.0) +
                                  math.sin(el) * math.sin(0.6))))
        sun = 40.0 if d < 0.08 else 0.0
        px[j, i] = (base[0] * k + sun, base[1] * k + sun, base[2] * k + sun * 0.9, 1)
sky.pixels = px.reshape(-1).tolist()
sky.filepath_raw = os.path.join(out, "sky.hdr")
sky.file_format = 'HDR'
sky.save()
print("wrote", out)
