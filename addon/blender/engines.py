# SPDX-License-Identifier: GPL-3.0-or-later
"""Which engine path each Material Output of a marching material gets.

A marching material carries one technique node per Material Output target
(:func:`engine_specs`), because each engine compiles only its own output and
what is cheapest and exact differs between them: Cycles reads Linear images
exactly (no mipmaps), so one Linear read per height sample serves it where
Eevee needs four Closest reads (nodes/sampling.py); Cycles can run OSL, Eevee
cannot. ``March(engine="AUTO")`` is resolved here (:func:`auto_engine`).
"""

from dataclasses import replace

#: Label suffix of the technique node that serves the EEVEE-target output.
EEVEE_LABEL = " (Eevee)"


def engine_specs(spec):
    """``[(target, spec)]``: the spec each Material Output target's technique node is built from.

    Each engine compiles only its own output, so each gets what is cheapest
    and exact there. Cycles reads Linear exactly, so its node samples heights
    with one Linear read (sampling LINEAR) where the spec asks for EXACT; with
    engine OSL it is the script node. Eevee cannot run OSL and mipmaps Linear
    reads, so its node is always a node group with the spec's own sampling.
    One ``("ALL", spec)`` where both would be the same.
    """
    m = spec.march
    eevee = spec.with_(march=replace(m, engine="NODES"))
    if m.use_osl:
        cycles = spec
    elif m.sampling == "EXACT":
        cycles = spec.with_(march=replace(m, sampling="LINEAR"))
    else:
        return [("ALL", spec)]
    return [("CYCLES", cycles), ("EEVEE", eevee)]


def scene_runs_osl(scene):
    """True where ``scene`` renders with Cycles' OSL shading system on the CPU."""
    return (scene is not None and scene.render.engine == "CYCLES" and bool(scene.cycles.shading_system)
            and scene.cycles.device == "CPU")


def auto_engine(spec, scene):
    """What ``March(engine="AUTO")`` builds for Cycles' output: "OSL" or "NODES".

    OSL where the technique has an OSL branch, the spec needs nothing the
    shader lacks (a normal or hybrid image), and ``scene`` already renders
    with Cycles' OSL shading system on the CPU: there node groups would run
    through OSL too, node by node, and the script's true loops stop at the
    hit. Everywhere else (SVM, a GPU device, Eevee) the node groups. The
    scene is never switched here, since OSL makes every other material of it
    run through OSL as well; for the rows with ``osl_faster`` (the OSL script
    in an OSL scene measured faster than the node groups under SVM: RELIEF,
    POM, CONE) the operator suggests the switch in its report. Eevee's output
    always uses node groups (``engine_specs``).
    """
    row = spec.row
    node_only = (spec.shadow.mode == "DISC" or spec.lighting.occlusion != "NONE" or spec.march.finish_cells
                 or spec.march.search_steps
                 or spec.lighting.cavity_image is not None)  # built in the node groups only
    if row.has_osl and spec.normal.image is None and not node_only and scene_runs_osl(scene):
        return "OSL"
    return "NODES"
