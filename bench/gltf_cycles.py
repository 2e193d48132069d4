# Renders a glTF file through Blender's own importer in Cycles, for a
# comparison with ibpt's EXR of the same file (bench/run_gltf_compare.sh):
#   blender -b --factory-startup --python bench/gltf_cycles.py -- MODEL OUT.exr W H SPP [ENV]
# Cycles is set to what ibpt computes: a black world (a constant one of
# radiance ENV when given, as an ibpt scene's constant environment), point and spot lights
# of radius 0 (the importer leaves Blender's 0.25 m), no clamping, no
# denoising, box-like pixel filter, deep bounces with caustics, linear EXR.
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
for o in bpy.data.objects:
    if o.type == 'LIGHT':
        o.data.shadow_soft_size = 0.0
w = bpy.data.worlds.new("black"); sc.world = w; w.use_nodes = True
w.node_tree.nodes["Background"].inputs[0].default_value = (1, 1, 1, 1)
w.node_tree.nodes["Background"].inputs[1].default_value = env
sc.render.engine = 'CYCLES'
c = sc.cycles
c.device = 'CPU'; c.samples = spp; c.use_denoising = False; c.use_adaptive_sampling = False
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
