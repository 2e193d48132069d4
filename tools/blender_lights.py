# Checks ibpt's light units against Blender (3.4, Debian 12's package, with
# python3-numpy for its glTF importer):
#   blender -b --factory-startup --python tools/blender_lights.py -- point|spot|sun [OUT_DIR]
# Writes a glTF with one KHR_lights_punctual light (the inputs of
# scenes/point-light.json, spot-light.json and sun.json, in candela and
# lux), imports it with Blender's importer, renders the diffuse plane of
# albedo 0.5 under it with Cycles (direct light only, radius 0, box
# filter) and prints the ratio of Cycles' pixels to ibpt's model
# (intensity = candela / 683, irradiance = lux / 683, the spot's
# cos(theta) times Blender's smoothstep), and the ratio without the spot's
# cosine. Measured with Blender 3.4.1: point median 1.0000, sun 1.0000,
# spot 1.0000 (0.875 without the cosine).
import bpy, json, math, sys, os
case = sys.argv[sys.argv.index("--") + 1]
args = sys.argv[sys.argv.index("--") + 1:]
out = args[1] if len(args) > 1 else "/tmp"
q = [-math.sqrt(0.5), 0, 0, math.sqrt(0.5)]  # -Z -> -Y
lights = {
  "point": ({"type": "point", "intensity": 683 * 2.0, "color": [1, 1, 1]}, [0.3, 1, -0.2], [0, 0, 0, 1]),
  "spot": ({"type": "spot", "intensity": 683 * 3.0, "spot": {"outerConeAngle": math.radians(40), "innerConeAngle": math.radians(20)}}, [0, 1.2, 0], q),
  "sun": ({"type": "directional", "intensity": 683 * 1.5}, [0, 5, 0], q),
}
L, pos, rot = lights[case]
gltf = {"asset": {"version": "2.0"}, "extensionsUsed": ["KHR_lights_punctual"],
        "extensions": {"KHR_lights_punctual": {"lights": [L]}},
        "scenes": [{"nodes": [0]}], "scene": 0,
        "nodes": [{"name": "L", "translation": pos, "rotation": rot, "extensions": {"KHR_lights_punctual": {"light": 0}}}]}
path = os.path.join(out, case + ".gltf")
json.dump(gltf, open(path, "w"))
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_scene.gltf(filepath=path)
light = [o for o in bpy.data.objects if o.type == 'LIGHT'][0]
print("imported", light.data.type, "energy", light.data.energy, "radius", light.data.shadow_soft_size,
      "spot_size", getattr(light.data, "spot_size", None), "blend", getattr(light.data, "spot_blend", None))
# The importer leaves Blender's default radius (0.25 m, a sphere light);
# ibpt's lights are points.
light.data.shadow_soft_size = 0.0
sc = bpy.context.scene
bpy.ops.mesh.primitive_plane_add(size=6)
plane = bpy.context.active_object
mat = bpy.data.materials.new("d"); mat.use_nodes = True
nt = mat.node_tree; nt.nodes.clear()
o = nt.nodes.new("ShaderNodeOutputMaterial"); dn = nt.nodes.new("ShaderNodeBsdfDiffuse")
dn.inputs["Color"].default_value = (0.5, 0.5, 0.5, 1); nt.links.new(dn.outputs[0], o.inputs[0])
plane.data.materials.append(mat)
cam = bpy.data.cameras.new("c"); cam.type = 'ORTHO'; cam.ortho_scale = 6
co = bpy.data.objects.new("c", cam); co.location = (0, 0, 3); sc.collection.objects.link(co); sc.camera = co
w = bpy.data.worlds.new("w"); sc.world = w; w.use_nodes = True
w.node_tree.nodes["Background"].inputs[1].default_value = 0
sc.render.engine = 'CYCLES'; sc.cycles.samples = 64; sc.cycles.device = 'CPU'
sc.cycles.max_bounces = 0; sc.cycles.use_denoising = False
sc.render.resolution_x = sc.render.resolution_y = 32; sc.render.resolution_percentage = 100
sc.cycles.filter_width = 0.01
sc.view_settings.view_transform = 'Standard'
sc.render.image_settings.file_format = 'OPEN_EXR'; sc.render.image_settings.color_depth = '32'
sc.render.filepath = os.path.join(out, case + ".exr")
bpy.ops.render.render(write_still=True)
img = bpy.data.images.load(sc.render.filepath)
px = list(img.pixels)
def model(x, z):  # ibpt's radiance at (x, 0, z), y up
    if case == "sun":
        d = [0, -1, 0]; return 0.5 / math.pi * 1.5 * 1.0
    I = {"point": 2.0, "spot": 3.0}[case]
    d = [x - pos[0], -pos[1], z - pos[2]]; r = math.sqrt(sum(c * c for c in d))
    f = 1.0; fc = 1.0
    if case == "spot":
        ct = -d[1] / r; co_ = math.cos(math.radians(40)); s = (1 - co_) * (1 - 20 / 40); t = ct - co_
        f = 0 if t <= 0 else (1 if t >= s else (t / s) ** 2 * (3 - 2 * t / s)); fc = ct
    return 0.5 / math.pi * I * f * (pos[1] / r) / (r * r), fc
ratios, ratios_cos = [], []
for row in range(32):
    for col in range(32):
        xb = -3 + 6 * (col + 0.5) / 32; yb = -3 + 6 * (row + 0.5) / 32
        v = px[4 * (row * 32 + col)]
        m = model(xb, -yb)
        if case == "sun": e, fc = m, 1.0
        else: e, fc = m
        if e > 1e-3:
            ratios.append(v / e); ratios_cos.append(v / (e * fc))
ratios.sort(); ratios_cos.sort()
# ratios_cos is against ibpt's model (for the spot with its cosine);
# ratios against the model without the spot's cosine.
print("RESULT", case, "pixels", len(ratios),
      "Cycles / ibpt: median %.4f min %.4f max %.4f" % (ratios_cos[len(ratios_cos)//2], ratios_cos[0], ratios_cos[-1]),
      "| without the spot's cosine: median %.4f min %.4f max %.4f" % (ratios[len(ratios)//2], ratios[0], ratios[-1]))
