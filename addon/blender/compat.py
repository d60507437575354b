# SPDX-License-Identifier: GPL-3.0-or-later
"""Every difference between the supported Blender versions (4.2 LTS, 4.5 LTS, 5.0), in one file.

The rest of the add-on asks these functions instead of testing versions or
attributes itself, so a new Blender version changes this file only.
"""

import bpy

VERSION = bpy.app.version
#: Shader-node repeat zones exist from Blender 5.0.
REPEAT_ZONES = VERSION >= (5, 0, 0)
#: File-path properties declare "//" (blend-relative) support from 4.5.
PATH_OPTIONS = {"PATH_SUPPORTS_BLEND_RELATIVE"} if VERSION >= (4, 5, 0) else set()


def default_loop():
    """The marching groups' loop variant when none is asked for."""
    return "REPEAT" if REPEAT_ZONES else "UNROLLED"


def new_material(name):
    """A new material with a node tree (Blender < 5.0 creates the tree on demand)."""
    mat = bpy.data.materials.new(name)
    if mat.node_tree is None:
        mat.use_nodes = True
    return mat


def set_dithered(material):
    """Eevee Next's dithered surface (needed for transparency); older Eevee has no such setting."""
    if hasattr(material, "surface_render_method"):
        material.surface_render_method = "DITHERED"


def subsurf_keep_uvs(modifier):
    """No UV smoothing on a subdivision modifier (the UVs stay those of the cage)."""
    if hasattr(modifier, "uv_smooth"):
        modifier.uv_smooth = "NONE"


def adaptive_subdivision(obj, modifier, dicing_rate):
    """Cycles adaptive subdivision of ``obj`` through ``modifier`` (its last Subdivision Surface),
    aiming at polygons of ``dicing_rate`` pixels (times the scene's Dicing Rate multiplier).

    Blender 5.0 keeps the settings on the modifier (``use_adaptive_subdivision``,
    ``adaptive_space`` PIXEL, ``adaptive_pixel_size``) and no longer marks the
    feature experimental (the scene's ``cycles.feature_set`` is gone; checked by
    introspection with bpy 5.0.1). Blender 4.2 to 4.5 keep them on the object
    (``obj.cycles.use_adaptive_subdivision``, ``obj.cycles.dicing_rate``) and
    render them only with the Experimental feature set, which is switched on
    here for every scene that holds ``obj``. Returns the names of the scenes
    switched to Experimental ([] on 5.0).
    """
    if hasattr(modifier, "use_adaptive_subdivision"):
        modifier.use_adaptive_subdivision = True
        modifier.adaptive_space = "PIXEL"
        modifier.adaptive_pixel_size = float(dicing_rate)
        return []
    obj.cycles.use_adaptive_subdivision = True  # pragma: no cover - Blender 4.x
    obj.cycles.dicing_rate = float(dicing_rate)
    switched = []
    for scene in obj.users_scene:
        if scene.cycles.feature_set != "EXPERIMENTAL":
            scene.cycles.feature_set = "EXPERIMENTAL"
            switched.append(scene.name)
    return switched


def texture_no_mipmap(texture):
    if hasattr(texture, "use_mipmap"):
        texture.use_mipmap = False


def corner_normals(mesh, out):
    """Corner normals into the flat float32 array ``out`` (bulk read on 4.1+)."""
    if hasattr(mesh, "corner_normals"):
        mesh.corner_normals.foreach_get("vector", out)
    else:  # pragma: no cover - Blender 4.0 and older
        mesh.calc_normals_split()
        mesh.loops.foreach_get("normal", out)


def loop_triangle_polygons(mesh):
    """The polygon of each loop triangle (bulk, 4.x+), or None where Blender lacks it."""
    return getattr(mesh, "loop_triangle_polygons", None)


def shade_smooth(mesh):
    if hasattr(mesh, "shade_smooth"):  # Blender 4.1+
        mesh.shade_smooth()


def extension_user_folder(package, path):
    """The extension's user folder ``path`` (created), or None when not installed as an extension."""
    if not package.startswith("bl_ext.") or not hasattr(bpy.utils, "extension_path_user"):
        return None
    try:
        return bpy.utils.extension_path_user(package, path=path, create=True)
    except ValueError:  # a bl_ext. name that Blender does not know as an installed extension
        return None


def register_cli_command(name, function):
    """``blender -c NAME`` (Blender 4.2+); returns the handle, or None where unsupported."""
    if hasattr(bpy.utils, "register_cli_command"):
        return bpy.utils.register_cli_command(name, function)
    return None
