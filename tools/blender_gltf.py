# Helpers shared by the Blender scripts that author glTF test scenes
# (tools/make_gltf_scenes.py, tools/make_gltf_room.py); run inside Blender.
import bpy


def light(name, kind, energy, loc, rot, color=(1, 1, 1), **kw):
    """A Blender light object of radius 0 (ibpt's point lights) linked to
    the current scene; kw sets further light-data attributes (spot_size)."""
    ld = bpy.data.lights.new(name, kind)
    ld.energy = energy
    ld.color = color
    ld.shadow_soft_size = 0
    for k, val in kw.items():
        setattr(ld, k, val)
    ob = bpy.data.objects.new(name, ld)
    ob.location = loc
    ob.rotation_euler = rot
    bpy.context.scene.collection.objects.link(ob)
    return ob


def principled(name, color, metallic=0.0, roughness=0.5, **inputs):
    """A node material whose Principled BSDF has this base colour (RGB),
    metallic and roughness, and the further inputs given by socket name
    (e.g. Transmission=1, IOR=1.5); returns (material, BSDF node)."""
    m = bpy.data.materials.new(name)
    m.use_nodes = True
    p = m.node_tree.nodes["Principled BSDF"]
    p.inputs["Base Color"].default_value = (*color, 1)
    p.inputs["Metallic"].default_value = metallic
    p.inputs["Roughness"].default_value = roughness
    for k, v in inputs.items():
        p.inputs[k].default_value = v
    return m, p
