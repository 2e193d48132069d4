# Authors the animated glTF test scene with Blender's own exporter (Blender
# 3.4, Debian 12's package):
#   blender -b --factory-startup --python tools/make_gltf_anim.py -- [OUT_DIR]
# (default tests/data/gltf). Writes anim.gltf + anim.bin: scene frames 1..4
# at 24 fps; the cube "Mover" keyed at frame 1 at x = 0 and at frame 4 at
# x = 3 (linear F-curves), the cube "Stepper" keyed with constant
# interpolation (STEP) at z rotation 0 (frame 1) and 90 degrees (frame 3),
# the camera "Cam" keyed at frames 1 (y = -10) and 4 (y = -16), looking
# along +y (Blender's frame; glTF's is y up). anim-expected.json holds
# Blender's own world positions per frame (in glTF's frame: x, z, -y) and
# the exported animation times of the first channel.
import bpy, json, math, os, sys
import numpy
numpy.bool = bool  # Blender 3.4's glTF add-on still uses numpy.bool

args = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
out = os.path.abspath(args[0] if args else "tests/data/gltf")
os.makedirs(out, exist_ok=True)
bpy.ops.wm.read_factory_settings(use_empty=True)
sc = bpy.context.scene
sc.render.fps = 24
sc.frame_start, sc.frame_end = 1, 4


def cube(name, loc):
    bpy.ops.mesh.primitive_cube_add(size=1.0, location=loc)
    ob = bpy.context.active_object
    ob.name = name
    return ob


mover = cube("Mover", (0, 0, 0))
for f, x in ((1, 0.0), (4, 3.0)):
    mover.location = (x, 0, 0)
    mover.keyframe_insert("location", frame=f)
for fc in mover.animation_data.action.fcurves:
    for k in fc.keyframe_points:
        k.interpolation = 'LINEAR'
stepper = cube("Stepper", (0, 4, 0))
for f, r in ((1, 0.0), (3, 90.0)):
    stepper.rotation_euler = (0, 0, math.radians(r))
    stepper.keyframe_insert("rotation_euler", frame=f)
for fc in stepper.animation_data.action.fcurves:
    for k in fc.keyframe_points:
        k.interpolation = 'CONSTANT'
cd = bpy.data.cameras.new("Cam")
cd.lens_unit = 'FOV'
cd.angle_y = math.radians(40)
cd.sensor_fit = 'VERTICAL'
cam = bpy.data.objects.new("Cam", cd)
sc.collection.objects.link(cam)
sc.camera = cam
cam.rotation_euler = (math.radians(90), 0, 0)  # looks along +y
for f, y in ((1, -10.0), (4, -16.0)):
    cam.location = (0, y, 0)
    cam.keyframe_insert("location", frame=f)
for fc in cam.animation_data.action.fcurves:
    for k in fc.keyframe_points:
        k.interpolation = 'LINEAR'
ld = bpy.data.lights.new("Sun", 'SUN')
ld.energy = 3.0
lo = bpy.data.objects.new("Sun", ld)
sc.collection.objects.link(lo)

exp = {"fps": 24, "frame_start": 1, "frames": {}}
for f in range(1, 5):
    sc.frame_set(f)
    def g(v):
        return [v[0], v[2], -v[1]]
    exp["frames"][str(f)] = {
        "Mover": g(mover.matrix_world.translation),
        "Stepper_rot_z_deg": math.degrees(stepper.matrix_world.to_euler()[2]),
        "Cam": g(cam.matrix_world.translation),
    }
sc.frame_set(1)
path = os.path.join(out, "anim.gltf")
bpy.ops.export_scene.gltf(filepath=path, export_format='GLTF_SEPARATE', export_cameras=True, export_lights=True,
                          export_yup=True, export_animations=True)
with open(path) as fp:
    g = json.load(fp)
acc = g["accessors"][g["animations"][0]["samplers"][0]["input"]]
exp["first_input_min_max"] = [acc.get("min"), acc.get("max")]
exp["interpolations"] = sorted({s.get("interpolation", "LINEAR") for a in g["animations"] for s in a["samplers"]})
with open(os.path.join(out, "anim-expected.json"), "w") as fp:
    json.dump(exp, fp, indent=1)
