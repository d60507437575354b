# SPDX-License-Identifier: GPL-3.0-or-later
"""The technique table: one row per technique, from which everything derives.

The operator enums, the panel's visible options, the command line's choices,
the comparison's technique list, the Add menu and the demo .blend are all
views of :data:`TABLE`. No other module spells a list of techniques (a test
checks that). This module imports neither bpy nor numpy, so the command line
and the core can read it anywhere.

Adding a technique touches four places, all named by its row:

1. ``reference``: its numpy reference, a function in ``addon/core/``;
2. ``node_builder``: its node-group builder in ``addon/blender/nodes/`` (a
   marching technique builds on the skeleton of ``nodes/march.py``);
3. ``osl`` / ``osl_shader``: its branch in an OSL shader (optional);
4. its row here (label, family, options, flags).

The material dispatcher (``blender/materials.build_material``) picks the
family's builder from ``family``; the operator, the panel, the command line,
the comparison, the Add menu and the demo read the row.

Options a row can use (the operator's and the panel's property names):

steps           linear / sphere-tracing steps (POM: the maximum; EXACT: most cells a ray visits)
min_steps       POM's steps at normal incidence
refine_steps    bisection steps after the linear search (relief, PPDM)
step_texels     RELIEF, POM: steps that follow the texture (texels per step, 0 = off)
finish_cells    PPDM: the exact cell traversal below the sphere trace's stop (0 = off)
search_steps    EXACT: even search steps on the triangles before the cell walk (0 = off)
shadow          self-shadowing mode and its steps, light and softness
tangent_source  MikkTSpace or BumpKit's stored attributes
wrap            repeat or clamp edges
sampling        exact (Eevee) or linear height reads
engine          node groups, OSL or automatic (OSL in scenes that render with
                Cycles' OSL on the CPU; ``osl_faster`` rows get the switch suggested)
normal_image    a tangent-space normal map for shading
hybrid_image    a hybrid normal + height map for shading (alone: its height too)
dicing_rate     adaptive subdivision's target polygon size in pixels
"""

from dataclasses import dataclass

#: Families: how a technique gets its look.
SHADING = "shading"        # no UV shift: flat, bump, normal map
PARALLAX = "parallax"      # the parallax family (one shared group builder)
DISTANCE = "distance"      # marching on a baked distance atlas or cone map
GEOMETRY = "geometry"      # real geometry (the ground truth)

MARCH_OPTIONS = frozenset({"steps", "shadow", "tangent_source", "wrap", "sampling", "engine", "normal_image",
                           "hybrid_image"})


@dataclass(frozen=True)
class Technique:
    """One technique. ``id`` is the operator's enum value; ``key`` its lower-case name."""

    id: str
    label: str
    description: str
    family: str
    options: frozenset = frozenset()
    marches: bool = False            # shifts the UV by a ray march (parallax family and beyond)
    needs_distance_map: bool = False  # needs a baked distance atlas (PPDM)
    needs_cone_map: bool = False     # needs a baked cone map (CONE)
    needs_exact_cells: bool = False  # needs a baked cell image (EXACT)
    osl: int = -1                    # technique code in its OSL shader, -1: no OSL branch
    osl_shader: str = ""             # shaders/<name>.osl
    osl_faster: bool = False         # its OSL script (OSL scene) measured faster than its node groups (SVM)
    reference: str = ""              # numpy reference, "module:function" under addon.core
    node_builder: str = ""           # node group builder, "module:function" under addon.blender.nodes
    add_menu: bool = True            # offered in the Shader Editor's Add > BumpKit menu
    compared: bool = True            # a column of the comparison (the ground truth is always there)
    demo: bool = True                # an object of the demo .blend
    engines: tuple = ("cycles", "eevee")  # render engines that show it (the comparison's columns)

    @property
    def key(self):
        return self.id.lower()

    def uses(self, option):
        return option in self.options

    @property
    def shadows(self):
        """Offers self-shadowing (the ``shadow`` option)."""
        return "shadow" in self.options

    @property
    def has_osl(self):
        return self.osl >= 0


TABLE = (
    Technique("FLAT", "Flat", "Colour only, no relief (the baseline)", SHADING, add_menu=False),
    Technique("BUMP", "Bump", "Blender's Bump node on the height (Distance = height scale); no UV shift",
              SHADING, add_menu=False),
    Technique("NORMAL_MAP", "Normal Map",
              "Normal map baked from the height with k = H / texel size (matches the Displace modifier)",
              SHADING, options=frozenset({"normal_image", "tangent_source"}),
              node_builder="normal_map:ensure_normal_map_group"),
    Technique("PARALLAX", "Parallax", "Kaneko 2001: one offset by the height over V.z; cheap, swims at grazing angles",
              PARALLAX, options=MARCH_OPTIONS - {"steps"}, marches=True, osl=0, osl_shader="bumpkit_parallax",
              reference="raymarch:parallax", node_builder="parallax:ensure_parallax_group"),
    Technique("PARALLAX_LIMITED", "Parallax (Offset Limited)",
              "Welsh 2004: the offset is not divided by V.z, so it never blows up at grazing angles",
              PARALLAX, options=MARCH_OPTIONS - {"steps"}, marches=True, osl=1, osl_shader="bumpkit_parallax",
              reference="raymarch:parallax_limited", node_builder="parallax:ensure_parallax_group"),
    Technique("RELIEF", "Relief Mapping", "Policarpo et al. 2005: linear search, then binary refinement",
              PARALLAX, options=MARCH_OPTIONS | {"refine_steps", "step_texels"}, marches=True, osl=2,
              osl_shader="bumpkit_parallax", osl_faster=True,
              reference="raymarch:relief", node_builder="parallax:ensure_parallax_group"),
    Technique("POM", "Parallax Occlusion",
              "Tatarchuk 2006: linear search with view-dependent steps, then interpolation",
              PARALLAX, options=MARCH_OPTIONS | {"min_steps", "step_texels"}, marches=True, osl=3,
              osl_shader="bumpkit_parallax", osl_faster=True,
              reference="raymarch:pom", node_builder="parallax:ensure_parallax_group"),
    Technique("PPDM", "Distance-Map Displacement", "Donnelly 2005: sphere tracing through a baked distance volume",
              DISTANCE, options=MARCH_OPTIONS | {"refine_steps", "finish_cells"}, marches=True,
              needs_distance_map=True, osl=0, osl_shader="bumpkit_ppdm", reference="sphere_trace:sphere_trace",
              node_builder="ppdm:ensure_ppdm_group"),
    Technique("CONE", "Relaxed Cone Stepping", "Dummer 2006: cone steps on a baked cone map",
              DISTANCE, options=MARCH_OPTIONS - {"shadow", "normal_image"}, marches=True,
              needs_cone_map=True, osl=0, osl_shader="bumpkit_cone", osl_faster=True,
              reference="sphere_trace:cone_step", node_builder="cone:ensure_cone_group"),
    Technique("EXACT", "Exact (Texel Grid)",
              "Cell-by-cell traversal with an exact hit on the Displace modifier's triangles (Amanatides and Woo "
              "1987; Tevs et al. 2008 maximum mipmaps in OSL)",
              DISTANCE, options=MARCH_OPTIONS | {"search_steps"}, marches=True, needs_exact_cells=True, osl=0,
              osl_shader="bumpkit_exact", reference="exact:exact", node_builder="exact:ensure_exact_group"),
    Technique("DISPLACE_MODIFIER", "Displace Modifier",
              "Ground truth: a subdivided copy with Blender's Displace modifier (true geometry)",
              GEOMETRY, add_menu=False, compared=False),
    Technique("DISPLACE_ADAPTIVE", "Adaptive Displacement (Cycles)",
              "Cycles adaptive subdivision (dicing rate in pixels) with material displacement: real "
              "geometry, diced per render for the camera, the way a Cycles user displaces",
              GEOMETRY, options=frozenset({"dicing_rate", "wrap"}), add_menu=False, demo=False,
              engines=("cycles",)),
)

BY_ID = {t.id: t for t in TABLE}
IDS = tuple(t.id for t in TABLE)


def get(technique_id):
    """The row of ``technique_id`` (upper- or lower-case). Raises KeyError with the choices."""
    row = BY_ID.get(str(technique_id).upper())
    if row is None:
        raise KeyError(f"unknown technique {technique_id!r}; use one of {', '.join(IDS)}")
    return row


def select(**where):
    """Rows whose attributes equal the given values, in table order: ``select(marches=True)``."""
    return tuple(t for t in TABLE if all(getattr(t, k) == v for k, v in where.items()))


def ids(**where):
    return tuple(t.id for t in select(**where))


def keys(**where):
    """Lower-case names (the command line's and the comparison's spelling)."""
    return tuple(t.key for t in select(**where))


def enum_items(rows=TABLE):
    """(identifier, label, description) triples for a Blender EnumProperty."""
    return [(t.id, t.label, t.description) for t in rows]


def osl_ids(shader=None):
    """Techniques with an OSL branch (in ``shaders/<shader>.osl`` when given)."""
    return tuple(t.id for t in TABLE if t.has_osl and (shader is None or t.osl_shader == shader))


def osl_codes(shader):
    """``{id: code}`` of the techniques in ``shaders/<shader>.osl``."""
    return {t.id: t.osl for t in TABLE if t.has_osl and t.osl_shader == shader}


def labels(rows=TABLE):
    return ", ".join(t.id for t in rows)
