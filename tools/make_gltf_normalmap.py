# Authors the normal-map test models with Blender 3.4's own glTF exporter:
#   blender -b --factory-startup --python tools/make_gltf_normalmap.py -- [OUT_DIR]
# (default tests/data/gltf). Writes normalmap.glb (the exporter's tangents)
# and normalmap-notan.glb (no TANGENT: the importer derives the frame from
# the UVs): a 2 x 2 m diffuse plane (base 0.8, roughness 1) in Blender's
# xy plane, u along +x and Blender's v along +y, seen straight down by the
# camera "Cam" (image up = +y), under a sun from +y at 45 degrees
# elevation. Its 8 x 8 normal map has four quadrants as the image shows
# them (row 0 at the top): top left tilted to +X (right), top right to +Y
# (up: glTF's convention, +Y is the texture's up), bottom left to -Y,
# bottom right flat; each tilted normal is (0.6, 0, 0.8) in its quadrant's
# direction. In glTF's frame (y up: x, z, -y) the sun comes from -z.
import bpy, math, os, sys
import numpy
numpy.bool = bool  # Blender 3.4's glTF add-on still uses numpy.bool

args = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
out = os.path.abspath(args[0] if args else "tests/data/gltf")
os.makedirs(out, exist_ok=True)
bpy.ops.wm.read_factory_settings(use_empty=True)
sc = bpy.context.scene
sc.render.resolution_x, sc.render.resolution_y = 64, 64
N = 8
img = bpy.data.images.new("normalmap", N, N)
px = numpy.zeros((N, N, 4))
for j in range(N):  # Blender's rows go bottom up: j >= N / 2 is the image's top half
    for i in range(N):
        top, right = j >= N // 2, i >= N // 2
        n = ((0.6, 0, 0.8) if not right else (0, 0.6, 0.8)) if top else ((0, -0.6, 0.8) if not right else (0, 0, 1))
        px[j, i] = (n[0] * 0.5 + 0.5, n[1] * 0.5 + 0.5, n[2] * 0.5 + 0.5, 1)
img.pixels = px.reshape(-1).tolist()
img.filepath_raw = os.path.join(out, "normalmap.png")
img.file_format = 'PNG'
img.save()
img.colorspace_settings.name = 'Non-Color'
m = bpy.data.materials.new("Bumpy")
m.use_nodes = True
p = m.node_tree.nodes["Principled BSDF"]
p.inputs["Base Color"].default_value = (0.8, 0.8, 0.8, 1)
p.inputs["Roughness"].default_value = 1.0
t = m.node_tree.nodes.new("ShaderNodeTexImage")
t.image = img
t.interpolation = 'Closest'
nm = m.node_tree.nodes.new("ShaderNodeNormalMap")
m.node_tree.links.new(t.outputs["Color"], nm.inputs["Color"])
m.node_tree.links.new(nm.outputs["Normal"], p.inputs["Normal"])
me = bpy.data.meshes.new("Plane")
me.from_pydata([(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)], [], [(0, 1, 2, 3)])
me.materials.append(m)
uv = me.uv_layers.new(name="UVMap")
for li, c in enumerate([(0, 0), (1, 0), (1, 1), (0, 1)]):
    uv.data[li].uv = c
me.update()
ob = bpy.data.objects.new("Plane", me)
sc.collection.objects.link(ob)
cd = bpy.data.cameras.new("Cam")
cd.sensor_fit = 'VERTICAL'
cd.angle_y = math.radians(40)
co = bpy.data.objects.new("Cam", cd)
co.location = (0, 0, 2.6)
sc.collection.objects.link(co)
sc.camera = co
ld = bpy.data.lights.new("Sun", 'SUN')
ld.energy = 3.0
lo = bpy.data.objects.new("Sun", ld)
lo.rotation_euler = (math.radians(-45), 0, 0)  # light travels along (0, -0.707, -0.707): it comes from +y
sc.collection.objects.link(lo)
for fn, tan in (("normalmap.glb", True), ("normalmap-notan.glb", False)):
    bpy.ops.export_scene.gltf(filepath=os.path.join(out, fn), export_format='GLB', export_cameras=True,
                              export_lights=True, export_yup=True, export_tangents=tan)
os.remove(os.path.join(out, "normalmap.png"))
