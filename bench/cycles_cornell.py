# Builds an ibpt-scene/1 file (quads, spheres, diffuse/mirror/dielectric
# materials, one-sided area lights, thin-lens camera) in Blender Cycles and
# renders it on the CPU with plain path tracing, for a throughput comparison
# against ibpt-render (bench/run_cycles_compare.sh).
#
# usage: blender -b --factory-startup --python bench/cycles_cornell.py -- \
#          --scene ../shared/scenes/cornell-glass.json --samples 64 --out /tmp/c.exr
#          [--max-depth N] [--rr-depth N] [--threads N] [--sphere-segments N]
#
# Depth: ibpt's max_depth counts path segments (camera ray included, so a
# light seen directly is 1 and direct lighting is 2). Cycles 3.4's "max
# bounces" B allows paths of B + 2 segments: B = 0 is direct lighting (NEE
# and emission hit by the first BSDF ray), and the vertex reached after
# bounce b (segment b + 1) is shaded while b <= B. So max_bounces =
# max_depth - 2; bench/run_cycles_compare.sh checks this by rendering both
# at max_depth 2 and 3 and comparing mean values (a depth of 1, the light
# alone, has no Cycles equivalent). Russian roulette: ibpt decides after
# vertex m >= rr_depth whether to trace segment m + 1; Cycles decides at
# the vertex reached after bounce b > min_light_bounces (before its NEE and
# next segment), i.e. min_light_bounces = rr_depth - 1 gives the same
# first roulette vertex. The survival probabilities differ: ibpt
# min(0.95, max(throughput)), Cycles min(1, sqrt(max(throughput))).
#
# Prints one line "CYCLES samples=N seconds=T ..." with T the wall time of
# bpy.ops.render.render (scene sync, BVH build, rendering and writing the
# EXR); Blender's own status lines ("Fra:1 ... Time:MM:SS.ss ... Finished")
# give the time it reports.
import argparse
import json
import math
import sys
import time

import bpy
import bmesh
from mathutils import Matrix, Vector


def parse_args():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    ap = argparse.ArgumentParser(prog="cycles_cornell.py")
    ap.add_argument("--scene", required=True)
    ap.add_argument("--samples", type=int, required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--max-depth", type=int, default=None,
                    help="path segments (default: the scene's render.max_depth)")
    ap.add_argument("--rr-depth", type=int, default=None,
                    help="default: the scene's render.rr_depth")
    ap.add_argument("--threads", type=int, default=0, help="0: all cores")
    ap.add_argument("--sphere-segments", type=int, default=256,
                    help="UV sphere segments (rings: half as many)")
    ap.add_argument("--seed", type=int, default=0)
    return ap.parse_args(argv)


def clear_scene():
    for ob in list(bpy.data.objects):
        bpy.data.objects.remove(ob, do_unlink=True)
    for coll in (bpy.data.meshes, bpy.data.materials, bpy.data.cameras, bpy.data.lights):
        for block in list(coll):
            coll.remove(block)


def new_material(name):
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    nt = mat.node_tree
    for n in list(nt.nodes):
        nt.nodes.remove(n)
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    out.target = "CYCLES"
    return mat, nt, out


def bsdf_node(nt, m):
    t = m["type"]
    if t == "diffuse":
        n = nt.nodes.new("ShaderNodeBsdfDiffuse")
        n.inputs["Color"].default_value = (*m["reflectance"], 1.0)
        n.inputs["Roughness"].default_value = 0.0  # Lambert
    elif t == "mirror":
        n = nt.nodes.new("ShaderNodeBsdfGlossy")
        n.distribution = "SHARP"
        n.inputs["Color"].default_value = (*m["reflectance"], 1.0)
        n.inputs["Roughness"].default_value = 0.0
    elif t == "dielectric":
        n = nt.nodes.new("ShaderNodeBsdfGlass")
        n.distribution = "SHARP"
        n.inputs["Color"].default_value = (1.0, 1.0, 1.0, 1.0)
        n.inputs["Roughness"].default_value = 0.0
        n.inputs["IOR"].default_value = float(m["ior"])
    else:
        raise SystemExit("cycles_cornell.py: material type %r not supported" % t)
    return n


def make_material(name, m, emission=None):
    mat, nt, out = new_material(name)
    surf = bsdf_node(nt, m)
    if emission is not None and max(emission) > 0.0:
        # Cycles' Emission closure on a mesh gives radiance color * strength,
        # on both sides; the scene's lights emit only toward edge_u x edge_v.
        # Front: BSDF + emission; back (Geometry.Backfacing = 1): BSDF only.
        strength = max(emission)
        em = nt.nodes.new("ShaderNodeEmission")
        em.inputs["Color"].default_value = (*[e / strength for e in emission], 1.0)
        em.inputs["Strength"].default_value = strength
        add = nt.nodes.new("ShaderNodeAddShader")
        nt.links.new(surf.outputs[0], add.inputs[0])
        nt.links.new(em.outputs[0], add.inputs[1])
        back = bsdf_node(nt, m)
        geo = nt.nodes.new("ShaderNodeNewGeometry")
        mix = nt.nodes.new("ShaderNodeMixShader")
        nt.links.new(geo.outputs["Backfacing"], mix.inputs["Fac"])
        nt.links.new(add.outputs[0], mix.inputs[1])
        nt.links.new(back.outputs[0], mix.inputs[2])
        nt.links.new(mix.outputs[0], out.inputs["Surface"])
    else:
        nt.links.new(surf.outputs[0], out.inputs["Surface"])
    return mat


def link_object(name, mesh, mat):
    mesh.materials.append(mat)
    ob = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def add_quad(i, s, mat):
    o, u, v = Vector(s["origin"]), Vector(s["edge_u"]), Vector(s["edge_v"])
    mesh = bpy.data.meshes.new("quad%d" % i)
    # Counter-clockwise (o, o+u, o+u+v, o+v): Blender's face normal is u x v.
    mesh.from_pydata([o, o + u, o + u + v, o + v], [], [(0, 1, 2, 3)])
    mesh.update()
    return link_object("quad%d" % i, mesh, mat)


def add_sphere(i, s, mat, segments):
    mesh = bpy.data.meshes.new("sphere%d" % i)
    bm = bmesh.new()
    bmesh.ops.create_uvsphere(bm, u_segments=segments, v_segments=segments // 2,
                              radius=float(s["radius"]))
    if s.get("flip_normals", False):
        bmesh.ops.reverse_faces(bm, faces=bm.faces)
    bm.to_mesh(mesh)
    bm.free()
    for p in mesh.polygons:
        p.use_smooth = True
    mesh.update()
    ob = link_object("sphere%d" % i, mesh, mat)
    ob.location = Vector(s["center"])
    return ob


def add_camera(c, width, height):
    scene = bpy.context.scene
    cam = bpy.data.cameras.new("camera")
    cam.type = "PERSP"
    cam.sensor_fit = "VERTICAL"
    cam.angle_y = math.radians(float(c["fov_y"]))
    cam.clip_start = 1e-4
    cam.clip_end = 1e4
    origin, target = Vector(c["origin"]), Vector(c["target"])
    up = Vector(c.get("up", [0, 1, 0]))
    radius = float(c.get("aperture_radius", 0.0)) if c.get("type") == "thinlens" else 0.0
    focus = float(c.get("focus_distance", (target - origin).length))
    if radius > 0.0:
        cam.dof.use_dof = True
        cam.dof.focus_distance = focus
        # Cycles: aperture radius = lens[mm] * 1e-3 / (2 * fstop) scene units.
        cam.dof.aperture_fstop = cam.lens * 1e-3 / (2.0 * radius)
        cam.dof.aperture_blades = 0  # a round disk
        cam.dof.aperture_ratio = 1.0
    else:
        cam.dof.use_dof = False
    ob = bpy.data.objects.new("camera", cam)
    scene.collection.objects.link(ob)
    f = (target - origin).normalized()
    r = f.cross(up).normalized()
    u = r.cross(f)
    # Blender's camera looks down its local -Z with +Y up.
    rot = Matrix((r, u, -f)).transposed()
    ob.matrix_world = Matrix.Translation(origin) @ rot.to_4x4()
    scene.camera = ob
    return cam, radius, focus


def setup_render(args, depth, rr_depth, width, height):
    scene = bpy.context.scene
    scene.render.engine = "CYCLES"
    cy = scene.cycles
    cy.device = "CPU"
    cy.feature_set = "SUPPORTED"
    cy.shading_system = False  # SVM, not OSL
    cy.samples = args.samples
    cy.seed = args.seed
    cy.use_adaptive_sampling = False
    cy.use_denoising = False
    cy.time_limit = 0.0
    bounces = max(depth - 2, 0)
    cy.max_bounces = bounces
    cy.diffuse_bounces = bounces
    cy.glossy_bounces = bounces
    cy.transmission_bounces = bounces
    cy.transparent_max_bounces = bounces
    cy.volume_bounces = 0
    cy.min_light_bounces = max(rr_depth - 1, 0)
    cy.min_transparent_bounces = 0
    cy.caustics_reflective = True
    cy.caustics_refractive = True
    cy.blur_glossy = 0.0  # "filter glossy": no path regularisation
    cy.sample_clamp_direct = 0.0
    cy.sample_clamp_indirect = 0.0
    cy.light_sampling_threshold = 0.0  # no roulette on shadow rays
    cy.use_fast_gi = False
    cy.use_guiding = False
    if hasattr(cy, "use_light_tree"):
        cy.use_light_tree = False
    cy.pixel_filter_type = "BOX"
    cy.filter_width = 1.0
    cy.use_auto_tile = True
    cy.tile_size = 256
    cy.film_exposure = 1.0
    cy.film_transparent_glass = False
    scene.render.film_transparent = False
    scene.render.use_persistent_data = False
    scene.render.resolution_x = width
    scene.render.resolution_y = height
    scene.render.resolution_percentage = 100
    scene.render.pixel_aspect_x = 1.0
    scene.render.pixel_aspect_y = 1.0
    scene.render.use_border = False
    scene.render.use_compositing = False
    scene.render.use_sequencer = False
    if args.threads > 0:
        scene.render.threads_mode = "FIXED"
        scene.render.threads = args.threads
    else:
        scene.render.threads_mode = "AUTO"
    for vl in scene.view_layers:
        vl.use_pass_combined = True
        vl.use_pass_z = False
        vl.cycles.denoising_store_passes = False
    vs = scene.view_settings
    vs.view_transform = "Standard"
    vs.look = "None"
    vs.exposure = 0.0
    vs.gamma = 1.0
    scene.display_settings.display_device = "sRGB"
    scene.sequencer_colorspace_settings.name = "Linear"
    img = scene.render.image_settings
    img.file_format = "OPEN_EXR"
    img.color_mode = "RGB"
    img.color_depth = "32"
    img.exr_codec = "ZIP"
    world = bpy.data.worlds.new("black")
    world.use_nodes = True
    bg = world.node_tree.nodes.get("Background")
    bg.inputs["Color"].default_value = (0.0, 0.0, 0.0, 1.0)
    bg.inputs["Strength"].default_value = 0.0
    world.color = (0.0, 0.0, 0.0)
    scene.world = world
    return bounces


def main():
    args = parse_args()
    with open(args.scene) as f:
        sc = json.load(f)
    if sc.get("format") != "ibpt-scene/1":
        raise SystemExit("cycles_cornell.py: not an ibpt-scene/1 file")
    width, height = sc["film"]["width"], sc["film"]["height"]
    rnd = sc.get("render", {})
    depth = args.max_depth if args.max_depth is not None else rnd.get("max_depth", 32)
    rr_depth = args.rr_depth if args.rr_depth is not None else rnd.get("rr_depth", 4)

    clear_scene()
    mats = {name: make_material(name, m) for name, m in sc["materials"].items()}
    ntris = 0
    for i, s in enumerate(sc["shapes"]):
        m = sc["materials"][s["material"]]
        mat = mats[s["material"]]
        if "emission" in s:
            mat = make_material("%s+light%d" % (s["material"], i), m, s["emission"])
        if s["type"] == "quad":
            add_quad(i, s, mat)
            ntris += 2
        elif s["type"] == "sphere":
            add_sphere(i, s, mat, args.sphere_segments)
            ntris += args.sphere_segments * (args.sphere_segments // 2 - 1)
        else:
            raise SystemExit("cycles_cornell.py: shape type %r not supported" % s["type"])
    cam, radius, focus = add_camera(sc["camera"], width, height)
    bounces = setup_render(args, depth, rr_depth, width, height)

    scene = bpy.context.scene
    scene.render.filepath = args.out
    t0 = time.perf_counter()
    bpy.ops.render.render(write_still=True)
    t = time.perf_counter() - t0
    print("CYCLES samples=%d seconds=%.4f width=%d height=%d max_bounces=%d "
          "min_light_bounces=%d lens_mm=%.4f fstop=%.5f aperture_radius=%g focus=%g "
          "triangles~%d threads=%d" %
          (args.samples, t, width, height, bounces, scene.cycles.min_light_bounces, cam.lens,
           cam.dof.aperture_fstop, radius, focus, ntris, scene.render.threads))
    sys.stdout.flush()


main()
