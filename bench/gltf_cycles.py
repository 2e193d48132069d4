# Renders a glTF file through Blender's own importer in Cycles, for a
# comparison with ibpt's EXR of the same file (bench/run_gltf_compare.sh):
#   blender -b --factory-startup --python bench/gltf_cycles.py -- MODEL OUT.exr W H SPP [ENV]
# Cycles is set to what ibpt computes: a black world (a constant one of
# radiance ENV when given, as an ibpt scene's constant environment), point and spot lights
# of radius 0 (the importer leaves Blender's 0.25 m), no clamping, no
# denoising, box-like pixel filter, deep bounces with caustics, linear EXR.
# Controls for the emissive-texture comparison (bench/run_gltf_mitsuba.sh):
# CYCLES_TEX_INTERP=Closest|Linear sets every image texture node's
# interpolation; CYCLES_NO_LIGHT_SAMPLING=1 turns off each material's
# "Multiple Importance" (sample_as_light): emissive meshes are then reached
# by BSDF sampling alone, with no light-sampled (NEE) estimate; =textured
# does so only for materials whose emission is an image texture (Cycles
# 3.4's light sampling of such a mesh light loses the texture's layout on
# what it lights: bench/results/gltf-mitsuba-emissive-vm.md);
# CYCLES_LINEAR_TEXTURES=1 replaces each 8-bit sRGB image by a float copy of
# its decoded (linear) texels, so that Cycles filters after decoding, as the
# glTF spec and ibpt do (Cycles 3.4 interpolates 8-bit sRGB texels and
# decodes afterwards); CYCLES_SEED=S sets the sampling seed.
# For an ibpt scene that imports the model (bench/results/gltf-handson-vm.md):
# CYCLES_CAMERA=NAME renders that camera; CYCLES_ENV_MAP=FILE lights the
# world with that equirectangular map (closest texels, as ibpt), turned by
# CYCLES_ENV_ROT degrees about the up axis (ibpt's "rotation") and scaled
# by CYCLES_ENV_STRENGTH; CYCLES_PLACE="SCALE RY TX TY TZ" moves every
# imported object as an import's transform {"scale", "rotate": [0, 1, 0,
# RY], "translate"} does in ibpt's y-up frame (applied after the file's
# own transforms, so to the camera too).
import bpy, sys, os, math
import numpy
numpy.bool = bool  # Blender 3.4's glTF add-on still uses numpy.bool
a = sys.argv[sys.argv.index("--") + 1:]
model, cy, W, H, spp = a[0], a[1], int(a[2]), int(a[3]), int(a[4])
env = float(a[5]) if len(a) > 5 else 0.0
bpy.ops.wm.read_factory_settings(use_empty=True)
bpy.ops.import_scene.gltf(filepath=model)
sc = bpy.context.scene
cams = [o for o in bpy.data.objects if o.type == 'CAMERA']
if cams:
    sc.camera = cams[0]
    want = os.environ.get("CYCLES_CAMERA")
    if want:
        sc.camera = bpy.data.objects[want]
place = os.environ.get("CYCLES_PLACE")
if place:
    from mathutils import Matrix
    ps, ry, tx, ty, tz = (float(x) for x in place.split())
    # y-up (x, y, z) is Blender's (x, -z, y): a turn about +y is one about +z_b.
    m = Matrix.Translation((tx, -tz, ty)) @ Matrix.Rotation(math.radians(ry), 4, 'Z') @ Matrix.Scale(ps, 4)
    # Under a parent, so that animated roots (whose F-curves set their own
    # transforms at every frame) are placed too.
    holder = bpy.data.objects.new("ibpt-place", None)
    sc.collection.objects.link(holder)
    holder.matrix_world = m
    for o in list(bpy.data.objects):
        if o.parent is None and o is not holder:
            o.parent = holder
            o.matrix_parent_inverse = Matrix.Identity(4)
for o in bpy.data.objects:
    if o.type == 'LIGHT':
        o.data.shadow_soft_size = 0.0
interp = os.environ.get("CYCLES_TEX_INTERP")
linear_copies = {}


def textured_emission(m):
    """Whether an image texture of material m feeds an emission input."""
    if not m.node_tree:
        return False
    return any(l.from_node.type == 'TEX_IMAGE' and (l.to_socket.name == "Emission" or l.to_node.type == 'EMISSION')
               for l in m.node_tree.links)


def linear_copy(img):
    """A float image of img's texels decoded from sRGB (same size)."""
    if img.name not in linear_copies:
        w, h = img.size
        px = numpy.array(img.pixels[:], dtype=numpy.float64).reshape(-1, 4)
        rgb = px[:, :3]
        px[:, :3] = numpy.where(rgb <= 0.04045, rgb / 12.92, ((rgb + 0.055) / 1.055) ** 2.4)
        new = bpy.data.images.new(img.name + "-linear", w, h, alpha=True, float_buffer=True)
        new.colorspace_settings.name = 'Linear'
        new.pixels[:] = px.reshape(-1).tolist()
        new.update()
        linear_copies[img.name] = new
    return linear_copies[img.name]


for m in bpy.data.materials:
    nls = os.environ.get("CYCLES_NO_LIGHT_SAMPLING")
    if nls == "1" or (nls == "textured" and textured_emission(m)):
        m.cycles.sample_as_light = False
    if m.node_tree:
        for n in m.node_tree.nodes:
            if n.type != 'TEX_IMAGE' or n.image is None:
                continue
            if interp:
                n.interpolation = interp
            if (os.environ.get("CYCLES_LINEAR_TEXTURES") == "1" and not n.image.is_float and
                    n.image.colorspace_settings.name == 'sRGB'):
                n.image = linear_copy(n.image)
w = bpy.data.worlds.new("black"); sc.world = w; w.use_nodes = True
w.node_tree.nodes["Background"].inputs[0].default_value = (1, 1, 1, 1)
w.node_tree.nodes["Background"].inputs[1].default_value = env
emap = os.environ.get("CYCLES_ENV_MAP")
if emap:
    nt = w.node_tree
    et = nt.nodes.new("ShaderNodeTexEnvironment")
    et.image = bpy.data.images.load(os.path.abspath(emap))
    et.interpolation = 'Closest'
    mp = nt.nodes.new("ShaderNodeMapping")
    # ibpt looks a direction up turned back by the rotation: the map turns by +rotation.
    mp.inputs["Rotation"].default_value = (0, 0, -math.radians(float(os.environ.get("CYCLES_ENV_ROT", "0"))))
    tc = nt.nodes.new("ShaderNodeTexCoord")
    nt.links.new(tc.outputs["Generated"], mp.inputs["Vector"])
    nt.links.new(mp.outputs["Vector"], et.inputs["Vector"])
    nt.links.new(et.outputs["Color"], nt.nodes["Background"].inputs[0])
    nt.nodes["Background"].inputs[1].default_value = float(os.environ.get("CYCLES_ENV_STRENGTH", "1"))
sc.render.engine = 'CYCLES'
c = sc.cycles
c.device = 'CPU'; c.samples = spp; c.seed = int(os.environ.get("CYCLES_SEED", "0")); c.use_denoising = False; c.use_adaptive_sampling = False
c.max_bounces = 32; c.diffuse_bounces = 32; c.glossy_bounces = 32; c.transmission_bounces = 32
c.transparent_max_bounces = 32; c.min_light_bounces = 0
c.sample_clamp_direct = 0.0; c.sample_clamp_indirect = 0.0; c.blur_glossy = 0.0
c.caustics_reflective = True; c.caustics_refractive = True
c.filter_width = 0.01
sc.render.resolution_x, sc.render.resolution_y, sc.render.resolution_percentage = W, H, 100
sc.view_settings.view_transform = 'Standard'
sc.render.image_settings.file_format = 'OPEN_EXR'; sc.render.image_settings.color_depth = '32'
sc.render.filepath = cy
bpy.ops.render.render(write_still=True)

print("rendered", cy)
