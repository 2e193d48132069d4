# Authors tests/data/gltf/texture-transform.glb with Blender 3.4's own glTF
# exporter (KHR_texture_transform from a Mapping node):
#   blender -b --factory-startup --python tools/make_gltf_texture_transform.py -- [OUT_DIR]
# An 8 x 8 texture of four quadrants (Blender's rows bottom up: red, green
# at the bottom, blue, yellow at the top) on a 2 x 2 m plane (UV 0..1),
# through a Mapping node of location (0.2, 0.1), rotation 30 degrees about
# z and scale (1.5, 0.8), closest texels; a camera straight down and a sun
# (test_render.texture_transform, bench/results/gltf-handson-vm.md).
import bpy, math, os, sys
import numpy
numpy.bool = bool
args = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
out = os.path.abspath(args[0] if args else "tests/data/gltf")
bpy.ops.wm.read_factory_settings(use_empty=True)
sc = bpy.context.scene
sc.render.resolution_x, sc.render.resolution_y = 64, 64
N = 8
img = bpy.data.images.new("quad", N, N)
px = numpy.zeros((N, N, 4))
for j in range(N):
    for i in range(N):
        c = [(0.9, 0.1, 0.1), (0.1, 0.9, 0.1), (0.1, 0.1, 0.9), (0.9, 0.9, 0.1)][(j >= N // 2) * 2 + (i >= N // 2)]
        px[j, i] = (*c, 1)
img.pixels = px.reshape(-1).tolist()
img.filepath_raw = os.path.join(out, "quad.png"); img.file_format = 'PNG'; img.save()
m = bpy.data.materials.new("T"); m.use_nodes = True
p = m.node_tree.nodes["Principled BSDF"]; p.inputs["Roughness"].default_value = 1.0
t = m.node_tree.nodes.new("ShaderNodeTexImage"); t.image = img; t.interpolation = 'Closest'
mp = m.node_tree.nodes.new("ShaderNodeMapping")
mp.inputs["Location"].default_value = (0.2, 0.1, 0)
mp.inputs["Rotation"].default_value = (0, 0, math.radians(30))
mp.inputs["Scale"].default_value = (1.5, 0.8, 1)
uvn = m.node_tree.nodes.new("ShaderNodeUVMap")
m.node_tree.links.new(uvn.outputs["UV"], mp.inputs["Vector"])
m.node_tree.links.new(mp.outputs["Vector"], t.inputs["Vector"])
m.node_tree.links.new(t.outputs["Color"], p.inputs["Base Color"])
me = bpy.data.meshes.new("Plane")
me.from_pydata([(-1, -1, 0), (1, -1, 0), (1, 1, 0), (-1, 1, 0)], [], [(0, 1, 2, 3)])
me.materials.append(m)
uv = me.uv_layers.new(name="UVMap")
for li, c in enumerate([(0, 0), (1, 0), (1, 1), (0, 1)]):
    uv.data[li].uv = c
ob = bpy.data.objects.new("Plane", me); sc.collection.objects.link(ob)
cd = bpy.data.cameras.new("Cam"); cd.sensor_fit = 'VERTICAL'; cd.angle_y = math.radians(40)
co = bpy.data.objects.new("Cam", cd); co.location = (0, 0, 2.6); sc.collection.objects.link(co); sc.camera = co
ld = bpy.data.lights.new("Sun", 'SUN'); ld.energy = 3.0
lo = bpy.data.objects.new("Sun", ld); sc.collection.objects.link(lo)
bpy.ops.export_scene.gltf(filepath=os.path.join(out, "texture-transform.glb"), export_format='GLB', export_cameras=True, export_lights=True)
os.remove(os.path.join(out, "quad.png"))
