# SPDX-License-Identifier: GPL-3.0-or-later
"""The choices the operators, panels and preferences offer, each listed once.

(identifier, label, description) triples for Blender EnumProperties; plain
data (no bpy), so every UI module and operator shares the same words. The
techniques' own list is ``addon/techniques.py``.
"""

NORMAL_METHODS = (
    ("central", "Central", "Central differences (h[s+1] - h[s-1]) / 2"),
    ("forward", "Forward", "Forward differences h[s+1] - h[s]"),
    ("sobel", "Sobel", "3x3 Sobel kernel divided by 8 (smooths noise)"),
    ("scharr", "Scharr", "3x3 Scharr kernel (3, 10, 3) divided by 32 (most rotation invariant)"),
)
TANGENT_METHODS = (
    ("MIKKTSPACE", "MikkTSpace", "Blender's own tangents (triangles and quads only; refuses n-gons)"),
    ("LENGYEL", "Lengyel", "Per-triangle solve, averaged over corners sharing position, UV, normal and "
                           "handedness; works on n-gons"),
    ("APPROXIMATE", "Approximate", "Polygon sides weighted by their change in s and t"),
    ("CHEAT", "Cheat", "From the normal alone (x cross n) and a fixed axis; ignores UVs"),
)
HYBRIDS = (
    ("none", "Normal Map", "RGB normal map"),
    ("alpha", "Hybrid (Alpha)", "RGB normal, height in alpha"),
    ("blue", "Hybrid (Blue)", "Normal x, y in red and green, height in blue"),
)
SHADOWS = (
    ("NONE", "None", "No self-shadowing"),
    ("HARD", "Hard", "A second march toward the light; lit or not"),
    ("SOFT", "Soft", "A second march toward the light with a soft penumbra"),
    ("DISC", "Sun Disc", "The fraction of the sun's disc seen over the relief, as a ray tracer shades it; "
                         "follows the light object's direction, angle and strength"),
)
