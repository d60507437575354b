# SPDX-License-Identifier: GPL-3.0-or-later
"""Add-on preferences: default methods, output folder and shader path.

``bl_idname`` is the extension's base package (``bl_ext.<repo>.bumpkit`` when
installed as an extension, ``addon`` when the tests register the package
directly). ``get()`` returns the preferences when Blender knows the add-on,
and otherwise an object with the same attributes holding the defaults, so
operators can always read ``get().default_tangent_method`` and so on.

User data (baked maps when no folder is chosen) goes to
``bpy.utils.extension_path_user(base_package, create=True)`` as the extension
rules ask; outside an extension (tests, the bpy wheel) a folder in the system
temp directory is used instead. Never the add-on's own folder.
"""

import os

import bpy
from bpy.props import EnumProperty, StringProperty

from .. import base_package
from ..blender import compat

from .items import NORMAL_METHODS, TANGENT_METHODS  # noqa: E402,F401 - the shared choices
SHADER_PATHS = (
    ("AUTO", "Automatic", "OSL when rendering with Cycles on the CPU with Open Shading Language on, else node groups"),
    ("NODES", "Node Groups", "Node groups: work in Eevee and Cycles"),
    ("OSL", "OSL", "Open Shading Language script nodes: Cycles only, true loops with early exit"),
)

def default_output_folder():
    """Where baked files go by default: the extension's user folder, or a temp folder."""
    folder = compat.extension_user_folder(base_package(), "bakes")
    if folder is not None:
        return folder
    from ..io.atomic import private_temp_folder

    # Per user and per process, never a shared /tmp/bumpkit; kept at exit once it holds a bake.
    return private_temp_folder("bakes", at_exit="keep_if_used")


class BUMPKIT_AP_preferences(bpy.types.AddonPreferences):
    bl_idname = base_package()

    default_normal_method: EnumProperty(
        name="Normal Method", items=NORMAL_METHODS, default="central",
        description="Slope estimator used by the normal and hybrid bakers unless chosen otherwise")
    default_tangent_method: EnumProperty(
        name="Tangent Method", items=TANGENT_METHODS, default="LENGYEL",
        description="Tangent frame method used by Compute Tangents unless chosen otherwise")
    output_folder: StringProperty(
        name="Output Folder", subtype="DIR_PATH", default="",
        description="Folder for baked maps saved to disk (empty: the extension's own user folder)")
    shader_path: EnumProperty(
        name="Shader Path", items=SHADER_PATHS, default="AUTO",
        description="Build parallax-family materials with node groups or with OSL")

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        col = layout.column()
        col.prop(self, "default_normal_method")
        col.prop(self, "default_tangent_method")
        col.prop(self, "shader_path")
        col.prop(self, "output_folder")
        if not self.output_folder:
            col.label(text="Empty: " + default_output_folder(), icon="INFO")


class _Defaults:
    """The preferences' defaults, for when the add-on is not known to Blender by its package."""

    default_normal_method = "central"
    default_tangent_method = "LENGYEL"
    output_folder = ""
    shader_path = "AUTO"


def get(context=None):
    """The add-on preferences (or an object with the defaults)."""
    context = context or bpy.context
    addon = context.preferences.addons.get(base_package())
    if addon is not None and addon.preferences is not None:
        return addon.preferences
    return _Defaults()


def output_folder(context=None):
    """The folder for files written without an explicit path (created if missing)."""
    folder = bpy.path.abspath(get(context).output_folder) if get(context).output_folder else ""
    if folder:
        os.makedirs(folder, exist_ok=True)
        return folder
    return default_output_folder()


def use_osl(context=None):
    """Whether materials should be built with OSL: the shader path, the engine and its settings."""
    choice = get(context).shader_path
    if choice != "AUTO":
        return choice == "OSL"
    scene = (context or bpy.context).scene
    if scene is None or scene.render.engine != "CYCLES":
        return False
    cycles = getattr(scene, "cycles", None)
    return bool(cycles and cycles.shading_system and cycles.device == "CPU")


classes = (BUMPKIT_AP_preferences,)

register, unregister = bpy.utils.register_classes_factory(classes)
