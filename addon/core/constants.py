# SPDX-License-Identifier: GPL-3.0-or-later
"""The numbers and names every part of BumpKit shares, in one place.

The numpy references (core/), the node groups (blender/nodes/), the OSL
shaders (shaders/*.osl, whose ``#define`` lines a test checks against this
module), the bakers and the command line all read these. Nothing here
imports numpy or bpy.
"""

#: Keeps 1 / V.z finite at grazing angles and behind the polygon (the eye and
#: light rays divide by max(V.z, MIN_VZ); docs/conventions.md).
MIN_VZ = 1e-4
#: A blocker must rise this fraction of H above the light ray to shadow.
SHADOW_BIAS = 1e-4
#: Rec.709 luminance weights: the height of an RGB(A) image (docs/conventions.md).
REC709 = (0.2126, 0.7152, 0.0722)
REC709_R, REC709_G, REC709_B = REC709

#: CORNER FLOAT_VECTOR attributes holding BumpKit's tangent frame (object space).
TANGENT_ATTR = "bumpkit_tangent"
BITANGENT_ATTR = "bumpkit_bitangent"
UV_SCALE_ATTR = "bumpkit_uv_scale"  # CORNER FLOAT_VECTOR (|S|, |T|, 0), object units per UV unit

#: Blender 4.x keeps at most 63 bytes of a datablock name (5.0: 255); names are
#: fitted to the smaller limit so one .blend finds its groups in both.
MAX_NAME_BYTES = 63
#: Room for a ``.NNN`` suffix below MAX_NAME_BYTES (images made per height map).
MAX_NAME_FREE = MAX_NAME_BYTES - 4

#: Depth slices of the distance volume when none are asked for (Donnelly's 16).
DISTANCE_SLICES = 16
#: Cone-map radius (texels) searched for each texel's widest empty cone.
CONE_RADIUS = 32
#: CONE's early exit in OSL (core.sphere_trace.cone_step ``exit_tolerance``): a ray stops once a step
#: moves it by ``|du| (g + 1)`` below this, i.e. within 1e-4 H of the relief and 1e-4 texel across.
CONE_EXIT = 1e-4

#: Prefix of every datablock name BumpKit makes (node groups, materials, images).
NAME_PREFIX = "BumpKit "

#: The texel-exact marchers in float32 (the OSL shader and the EXACT node group): a point on a cell boundary is
#: nudged this far (in cells) along the ray to pick the cell it enters; the
#: numpy reference (float64) uses 1e-9.
CELL_NUDGE_F32 = 2e-4
#: Most levels of the packed maximum mipmap (a 65536-texel map).
MAX_PYRAMID_LEVELS = 16
