"""Loads a meltburn bake into Blender (3.4, headless):

    blender -b --factory-startup --python scripts/blender_import.py -- OUTDIR [options]

  --blend FILE      save the scene as a .blend (default OUTDIR/blender/bake.blend)
  --frame N         the frame to show and render (default: the first)
  --frames A:B      import only these frames (default: all)
  --render PNG      render that frame with Cycles to PNG
  --size WxH        render size (default 320x180)
  --samples N       Cycles samples (default 16)
  --report JSON     write what Blender sees (grids, bounding boxes, mesh attributes) as JSON

What it builds: an empty "meltburn" that turns our Y-up world into Blender's Z-up (+90 degrees about
x: our (x, y, z) is Blender's (x, -z, y)); under it the VDB sequence as a volume with density,
temperature and flame wired to a Principled Volume, the liquid surface meshed from the `surface` grid
(Volume to Mesh), each solid's PLY sequence as one mesh per frame (shown on its frame only) carrying
every per-vertex property of the file as a float attribute, the spray as spheres (geometry nodes), the
scene's camera (or the preview's default) and a sun.

The temperature grid is in kelvin with background = the ambient temperature (293.15 K), so wiring it
straight into the blackbody glow lights the grid's whole extent as a box: the glow's strength is
driven by (T - ambient) / (T_max - ambient) instead, zero outside the hot gas.
"""
import bpy
import json
import math
import os
import re
import struct
import sys

from mathutils import Matrix, Vector

PLY_TYPES = {"char": "b", "int8": "b", "uchar": "B", "uint8": "B", "short": "h", "int16": "h",
             "ushort": "H", "uint16": "H", "int": "i", "int32": "i", "uint": "I", "uint32": "I",
             "float": "f", "float32": "f", "double": "d", "float64": "d"}


def fail(msg):
    print("blender_import: " + msg, file=sys.stderr)
    sys.exit(2)


def parse_args(argv):
    args = argv[argv.index("--") + 1:] if "--" in argv else []
    if not args or args[0].startswith("--"):
        fail("usage: blender -b --factory-startup --python blender_import.py -- OUTDIR [options]")
    opts = {"outdir": args[0], "blend": None, "frame": None, "frames": None, "render": None,
            "size": (320, 180), "samples": 16, "report": None}
    i = 1
    while i < len(args):
        key = args[i]
        if i + 1 >= len(args):
            fail(key + ": missing value")
        val = args[i + 1]
        if key == "--blend":
            opts["blend"] = val
        elif key == "--frame":
            opts["frame"] = int(val)
        elif key == "--frames":
            a, _, b = val.partition(":")
            opts["frames"] = (int(a) if a else 1, int(b) if b else 10 ** 6)
        elif key == "--render":
            opts["render"] = val
        elif key == "--size":
            w, _, h = val.partition("x")
            opts["size"] = (int(w), int(h))
        elif key == "--samples":
            opts["samples"] = int(val)
        elif key == "--report":
            opts["report"] = val
        else:
            fail("unknown option " + key)
        i += 2
    return opts


def read_ply(path):
    """Binary little-endian PLY as meltburn writes it: vertex x, y, z and scalar properties, optional
    triangle faces. Returns (vertices, faces, {property: values})."""
    with open(path, "rb") as f:
        data = f.read()
    end = data.find(b"end_header\n")
    if end < 0:
        raise ValueError(path + ": no end_header")
    header = data[:end].decode("ascii").splitlines()
    body = end + len(b"end_header\n")
    if "format binary_little_endian 1.0" not in header:
        raise ValueError(path + ": only binary little-endian PLY is read")
    elements = []
    for line in header:
        w = line.split()
        if w and w[0] == "element":
            elements.append([w[1], int(w[2]), []])
        elif w and w[0] == "property":
            elements[-1][2].append(w[1:])
    verts, faces, props = [], [], {}
    pos = body
    for name, count, plist in elements:
        if name == "vertex":
            fmt = "<" + "".join(PLY_TYPES[p[0]] for p in plist)
            size = struct.calcsize(fmt)
            names = [p[1] for p in plist]
            cols = list(zip(*struct.iter_unpack(fmt, data[pos:pos + size * count]))) if count else [[] for _ in names]
            pos += size * count
            col = dict(zip(names, cols))
            verts = list(zip(col["x"], col["y"], col["z"]))
            props = {n: list(c) for n, c in col.items() if n not in ("x", "y", "z")}
        elif name == "face":
            p = plist[0]
            if p[0] != "list":
                raise ValueError(path + ": face property is not a list")
            ct, it = PLY_TYPES[p[1]], PLY_TYPES[p[2]]
            csize, isize = struct.calcsize("<" + ct), struct.calcsize("<" + it)
            for _ in range(count):
                (n,) = struct.unpack_from("<" + ct, data, pos)
                pos += csize
                faces.append(struct.unpack_from("<%d%s" % (n, it), data, pos))
                pos += n * isize
        else:
            raise ValueError(path + ": unexpected element " + name)
    return verts, faces, props


def frames_in(frames_dir):
    """{stem: {frame: path}} for every STEM.NNNN.EXT in frames/."""
    out = {}
    for name in sorted(os.listdir(frames_dir)):
        m = re.fullmatch(r"([^.].*)\.(\d{4})\.(vdb|ply)", name)
        if m:
            out.setdefault(m.group(1), {})[int(m.group(2))] = os.path.join(frames_dir, name)
    return out


def show_only_on(obj, frame, first, last):
    """A mesh of a sequence: visible on its own frame, hidden on the others."""
    for f, hidden in ((frame - 1, True), (frame, False), (frame + 1, True)):
        if f < first or f > last:
            continue
        obj.hide_render = hidden
        obj.hide_viewport = hidden
        obj.keyframe_insert("hide_render", frame=f)
        obj.keyframe_insert("hide_viewport", frame=f)


def volume_material(ambient, t_max):
    mat = bpy.data.materials.new("meltburn_gas")
    mat.use_nodes = True
    nt = mat.node_tree
    for n in list(nt.nodes):
        nt.nodes.remove(n)
    out = nt.nodes.new("ShaderNodeOutputMaterial")
    vol = nt.nodes.new("ShaderNodeVolumePrincipled")
    vol.inputs["Color"].default_value = (0.6, 0.6, 0.62, 1.0)
    vol.inputs["Density Attribute"].default_value = "density"
    vol.inputs["Temperature Attribute"].default_value = "temperature"
    vol.inputs["Temperature"].default_value = 1.0  # it multiplies the attribute: our grid is already kelvin
    nt.links.new(vol.outputs["Volume"], out.inputs["Volume"])
    # Density: the smoke's (the attribute above), scaled: our densities are of order 0.1-1 kg/m^3.
    vol.inputs["Density"].default_value = 2.0
    # Blackbody: the colour from T itself, the strength from how far T is above ambient (zero in the
    # background, so the grid's extent does not glow), plus the flame's reaction coordinate.
    temp = nt.nodes.new("ShaderNodeAttribute")
    temp.attribute_name = "temperature"
    above = nt.nodes.new("ShaderNodeMapRange")
    above.inputs["From Min"].default_value = ambient
    above.inputs["From Max"].default_value = t_max
    above.inputs["To Min"].default_value = 0.0
    above.inputs["To Max"].default_value = 1.0
    above.clamp = True
    nt.links.new(temp.outputs["Fac"], above.inputs["Value"])
    flame = nt.nodes.new("ShaderNodeAttribute")
    flame.attribute_name = "flame"
    boost = nt.nodes.new("ShaderNodeMath")
    boost.operation = "MULTIPLY_ADD"
    boost.inputs[1].default_value = 2.0
    nt.links.new(flame.outputs["Fac"], boost.inputs[0])
    nt.links.new(above.outputs["Result"], boost.inputs[2])
    strength = nt.nodes.new("ShaderNodeMath")
    strength.operation = "MULTIPLY"
    nt.links.new(above.outputs["Result"], strength.inputs[0])
    nt.links.new(boost.outputs["Value"], strength.inputs[1])
    gain = nt.nodes.new("ShaderNodeMath")
    gain.operation = "MULTIPLY"
    gain.inputs[1].default_value = 1.0  # Blender: 1 is the physically based brightness
    nt.links.new(strength.outputs["Value"], gain.inputs[0])
    nt.links.new(gain.outputs["Value"], vol.inputs["Blackbody Intensity"])
    return mat


def surface_material(name, color, attribute=None):
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    bsdf = mat.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Base Color"].default_value = color
    bsdf.inputs["Roughness"].default_value = 0.4
    if attribute:
        # Solids tinted by temperature: a colour ramp over the attribute (K).
        nt = mat.node_tree
        attr = nt.nodes.new("ShaderNodeAttribute")
        attr.attribute_name = attribute
        rng = nt.nodes.new("ShaderNodeMapRange")
        rng.inputs["From Min"].default_value = 273.15
        rng.inputs["From Max"].default_value = 700.0
        nt.links.new(attr.outputs["Fac"], rng.inputs["Value"])
        ramp = nt.nodes.new("ShaderNodeValToRGB")
        ramp.color_ramp.elements[0].color = color
        ramp.color_ramp.elements[1].color = (0.95, 0.38, 0.12, 1.0)
        nt.links.new(rng.outputs["Result"], ramp.inputs["Fac"])
        nt.links.new(ramp.outputs["Color"], bsdf.inputs["Base Color"])
    return mat


def spray_nodes(material):
    """Geometry nodes: the spray's points as spheres of their `radius` attribute."""
    ng = bpy.data.node_groups.new("meltburn_spray", "GeometryNodeTree")
    ng.inputs.new("NodeSocketGeometry", "Geometry")
    ng.outputs.new("NodeSocketGeometry", "Geometry")
    gin = ng.nodes.new("NodeGroupInput")
    gout = ng.nodes.new("NodeGroupOutput")
    pts = ng.nodes.new("GeometryNodeMeshToPoints")
    rad = ng.nodes.new("GeometryNodeInputNamedAttribute")
    rad.data_type = "FLOAT"
    rad.inputs["Name"].default_value = "radius"
    setm = ng.nodes.new("GeometryNodeSetMaterial")
    setm.inputs["Material"].default_value = material
    ng.links.new(gin.outputs["Geometry"], pts.inputs["Mesh"])
    ng.links.new(rad.outputs["Attribute"], pts.inputs["Radius"])
    ng.links.new(pts.outputs["Points"], setm.inputs["Geometry"])
    ng.links.new(setm.outputs["Geometry"], gout.inputs["Geometry"])
    return ng


def to_blender(p):
    """Our Y-up world point to Blender's Z-up one (the root's rotation, for things not parented)."""
    return Vector((p[0], -p[2], p[1]))


def world_bbox(obj, depsgraph=None):
    o = obj.evaluated_get(depsgraph) if depsgraph else obj
    pts = [o.matrix_world @ Vector(c) for c in o.bound_box]
    return [[min(p[i] for p in pts) for i in range(3)], [max(p[i] for p in pts) for i in range(3)]]


def main():
    opts = parse_args(sys.argv)
    outdir = os.path.abspath(opts["outdir"])
    scene_file = os.path.join(outdir, "scene.json")
    frames_dir = os.path.join(outdir, "frames")
    if not os.path.isfile(scene_file) or not os.path.isdir(frames_dir):
        fail(outdir + ": not a meltburn bake (no scene.json or frames/)")
    with open(scene_file) as f:
        scene_def = json.load(f)
    fluid = scene_def.get("fluid", {})
    ambient = float(fluid.get("ambient_temperature", 293.15))
    t_max = float(scene_def.get("fire", {}).get("max_temperature", 2000.0)) if scene_def.get("fire") else 2000.0
    seqs = frames_in(frames_dir)
    lo, hi = opts["frames"] or (1, 10 ** 6)
    for stem in list(seqs):
        seqs[stem] = {f: p for f, p in seqs[stem].items() if lo <= f <= hi}
        if not seqs[stem]:
            del seqs[stem]
    all_frames = sorted({f for s in seqs.values() for f in s})
    if not all_frames:
        fail(frames_dir + ": no frames")
    first, last = all_frames[0], all_frames[-1]
    frame = opts["frame"] if opts["frame"] is not None else first

    # A clean scene.
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = first, last
    scene.render.fps = int(round(float(scene_def.get("fps", 24))))
    root = bpy.data.objects.new("meltburn", None)
    root.matrix_world = Matrix.Rotation(math.radians(90.0), 4, "X")
    scene.collection.objects.link(root)
    report = {"frame": frame, "grids": [], "volume_bbox": None, "liquid": None, "meshes": {}, "spray": None}

    fluid_seq = seqs.pop("fluid", {})
    volume_obj = None
    if fluid_seq:
        vol = bpy.data.volumes.new("fluid")
        vol.filepath = fluid_seq[min(fluid_seq)]
        vol.is_sequence = len(fluid_seq) > 1
        vol.frame_start = min(fluid_seq)
        vol.frame_duration = max(fluid_seq) - min(fluid_seq) + 1
        vol.sequence_mode = "CLIP"
        volume_obj = bpy.data.objects.new("fluid", vol)
        volume_obj.parent = root
        scene.collection.objects.link(volume_obj)
        vol.materials.append(volume_material(ambient, t_max))
        vol.grids.load()
        has_surface = any(g.name == "surface" for g in vol.grids)
    if fluid_seq and has_surface:
        # The liquid: its own volume object (no shader) meshed by Volume to Mesh at the level set's zero.
        vol = volume_obj.data
        liquid_vol = bpy.data.volumes.new("liquid_grids")
        liquid_vol.filepath = vol.filepath
        liquid_vol.is_sequence = vol.is_sequence
        liquid_vol.frame_start = vol.frame_start
        liquid_vol.frame_duration = vol.frame_duration
        liquid_vol.sequence_mode = "CLIP"
        liquid_src = bpy.data.objects.new("liquid_grids", liquid_vol)
        liquid_src.parent = root
        liquid_src.hide_render = True
        liquid_src.display_type = "BOUNDS"
        scene.collection.objects.link(liquid_src)
        liquid = bpy.data.objects.new("liquid", bpy.data.meshes.new("liquid"))
        scene.collection.objects.link(liquid)
        mod = liquid.modifiers.new("surface", "VOLUME_TO_MESH")
        mod.object = liquid_src
        mod.grid_name = "surface"
        mod.resolution_mode = "GRID"
        mod.threshold = 0.0
        mod.use_smooth_shade = True
        liquid.data.materials.append(surface_material("meltburn_liquid", (0.18, 0.42, 0.78, 1.0)))

    mesh_mat = surface_material("meltburn_solid", (0.86, 0.88, 0.9, 1.0), "temperature")
    spray_seq = seqs.pop("particles", {})
    for stem, seq in sorted(seqs.items()):
        coll = bpy.data.collections.new(stem)
        scene.collection.children.link(coll)
        for f, path in sorted(seq.items()):
            verts, faces, props = read_ply(path)
            me = bpy.data.meshes.new("%s.%04d" % (stem, f))
            me.from_pydata(verts, [], faces)
            for name, values in props.items():
                attr = me.attributes.new(name, "FLOAT", "POINT")
                attr.data.foreach_set("value", values)
            me.update()
            me.materials.append(mesh_mat)
            obj = bpy.data.objects.new(me.name, me)
            obj.parent = root
            coll.objects.link(obj)
            show_only_on(obj, f, first, last)
            if f == frame:
                report["meshes"][stem] = {"object": obj.name, "vertices": len(me.vertices), "faces": len(me.polygons),
                                          "attributes": sorted(a.name for a in me.attributes
                                                               if a.domain == "POINT" and not a.name.startswith(".")
                                                               and a.name != "position")}
    if spray_seq:
        coll = bpy.data.collections.new("spray")
        scene.collection.children.link(coll)
        drop_mat = surface_material("meltburn_spray", (0.18, 0.42, 0.78, 1.0))
        nodes = spray_nodes(drop_mat)
        for f, path in sorted(spray_seq.items()):
            verts, _, props = read_ply(path)
            me = bpy.data.meshes.new("particles.%04d" % f)
            me.from_pydata(verts, [], [])
            for name, values in props.items():
                me.attributes.new(name, "FLOAT", "POINT").data.foreach_set("value", values)
            obj = bpy.data.objects.new(me.name, me)
            obj.parent = root
            coll.objects.link(obj)
            obj.modifiers.new("spheres", "NODES").node_group = nodes
            show_only_on(obj, f, first, last)
            if f == frame:
                report["spray"] = {"points": len(me.vertices)}

    # Camera: the scene's, or the preview's default (the domain from its front, 40 degrees).
    size = fluid.get("size", [1, 2, 1])
    origin = fluid.get("origin", [0, 0, 0])
    cam_def = scene_def.get("camera")
    if cam_def:
        pos, look, fov = cam_def["position"], cam_def["look_at"], float(cam_def.get("fov", 40))
    else:
        fov = 40.0
        aspect = opts["size"][0] / opts["size"][1]
        center = [origin[i] + 0.5 * size[i] for i in range(3)]
        ty = math.tan(math.radians(fov) / 2)
        dist = 1.1 * max(0.5 * size[1] / ty, 0.5 * size[0] / (ty * aspect))
        pos, look = [center[0], center[1], center[2] + 0.5 * size[2] + dist], center
    cam = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
    cam.data.sensor_fit = "VERTICAL"
    cam.data.angle_y = math.radians(fov)
    cam.data.clip_end = 1000.0
    cam.location = to_blender(pos)
    direction = to_blender(look) - to_blender(pos)
    cam.rotation_euler = direction.to_track_quat("-Z", "Z").to_euler()
    scene.collection.objects.link(cam)
    scene.camera = cam
    sun = bpy.data.objects.new("sun", bpy.data.lights.new("sun", "SUN"))
    sun.data.energy = 3.0
    sun.rotation_euler = (math.radians(40), math.radians(10), math.radians(30))
    scene.collection.objects.link(sun)
    world = bpy.data.worlds.new("sky")
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.05, 0.055, 0.065, 1.0)
    scene.world = world

    scene.frame_set(frame)
    depsgraph = bpy.context.evaluated_depsgraph_get()
    if volume_obj:
        vol = volume_obj.evaluated_get(depsgraph).data
        vol.grids.load()
        report["grids"] = sorted(g.name for g in vol.grids)
        report["volume_bbox"] = world_bbox(volume_obj, depsgraph)
        if "liquid" in bpy.data.objects:
            liquid_eval = bpy.data.objects["liquid"].evaluated_get(depsgraph)
            n = len(liquid_eval.data.vertices)
            report["liquid"] = {"vertices": n, "bbox": world_bbox(bpy.data.objects["liquid"], depsgraph) if n else None}
    for stem, m in report["meshes"].items():
        m["bbox"] = world_bbox(bpy.data.objects[m["object"]], depsgraph)

    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = opts["samples"]
    scene.cycles.use_denoising = False  # Debian's Cycles has no denoiser
    scene.render.resolution_x, scene.render.resolution_y = opts["size"]
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"

    blend = opts["blend"] or os.path.join(outdir, "blender", "bake.blend")
    os.makedirs(os.path.dirname(os.path.abspath(blend)), exist_ok=True)
    bpy.ops.wm.save_as_mainfile(filepath=os.path.abspath(blend))
    report["blend"] = os.path.abspath(blend)
    if opts["render"]:
        scene.render.filepath = os.path.abspath(opts["render"])
        bpy.ops.render.render(write_still=True)
        report["render"] = scene.render.filepath
    if opts["report"]:
        with open(opts["report"], "w") as f:
            json.dump(report, f, indent=1)
    print("blender_import: %s -> %s" % (outdir, report["blend"]))


main()
