"""The Track panel's choices, generated from the pipeline's registries (issue #17, STYLE.md habit 16).

``mocap track --optimiser`` offers :data:`pipeline.optimise.TRACKER_METHODS` (from
:data:`pipeline.optimise.METHODS`) and ``--likelihood`` the names of
:data:`pipeline.observe.likelihood.LIKELIHOODS`; the panel offers the same, read from those registries
when the pipeline is importable inside Blender. When it is not (the pipeline runs in the preferences'
Pipeline Python), :data:`FALLBACK_OPTIMISERS` and :data:`FALLBACK_LIKELIHOODS` stand in; a test checks
that they equal the registries. This module never imports bpy. The items are made once, when the
add-on's properties are defined (static items: a saved file keeps the names, not positions).
"""

from __future__ import annotations

import functools
import logging

log = logging.getLogger(__name__)

# (name, label, description) of the tracker's optimisers, its default first
FALLBACK_OPTIMISERS: tuple[tuple[str, str, str], ...] = (
    ("cmaes", "CMA-ES", "CMA-ES, the covariance matrix adaptation evolution strategy (Alg. 8)"),
    ("cma_annealing", "CMA-Annealing", "CMA-Annealing, annealing with a learnt covariance (Alg. 9)"),
    ("cma_annealing_first", "CMA-Annealing (first version)",
     "CMA-Annealing as first read (blend velocity, scale-free learning, alpha 0.3 -> 1)"),
    ("apf", "APF", "the annealed particle filter (Alg. 5)"),
)
# the likelihood names, in the registry's order (the first is the default)
FALLBACK_LIKELIHOODS: tuple[str, ...] = (
    "silhouette", "xor", "colour", "ciede2000", "cie94", "mi", "gradual", "compressive", "compressive_single",
    "keypoints",
)  # fmt: skip
LIKELIHOOD_LABELS = {
    "silhouette": ("Silhouette", "relaxed silhouette overlap (fast marching distance maps)"),
    "xor": ("Silhouette XOR", "pixels where the model and the observed silhouettes differ"),
    "colour": ("Colour (Lab)", "CIELab colour distance to the textured model"),
    "ciede2000": ("Colour (CIEDE2000)", "CIEDE2000 colour difference to the textured model"),
    "cie94": ("Colour (CIE94)", "CIE94 colour difference to the textured model"),
    "mi": ("Mutual Information", "mutual information of model and image colours"),
    "gradual": ("Gradual Sampling", "silhouette energy on pixel samples growing over the layers"),
    "compressive": ("Compressive", "compressive (random projection) evaluation of wavelet features"),
    "compressive_single": ("Compressive, single level",
                           "compressive evaluation with one sparsity at every layer"),
    "keypoints": ("2D Keypoints", "robust reprojection error against the landmarks of mocap segment"),
}


@functools.cache
def optimisers() -> tuple[tuple[str, str, str], ...]:
    """(name, label, description) of ``mocap track --optimiser``'s choices, its default first."""
    try:
        from pipeline.optimise import METHODS, TRACKER_METHODS
    except Exception as exc:  # noqa: BLE001 - not importable, or broken here: the add-on must still load
        log.info("pipeline registries not importable here (%s): the panel uses its copy", exc)
        return FALLBACK_OPTIMISERS
    return tuple((n, METHODS[n].label, METHODS[n].description) for n in TRACKER_METHODS)


@functools.cache
def likelihoods() -> tuple[str, ...]:
    """The names ``mocap track --likelihood`` takes (joined by ``+``), the default first."""
    try:
        from pipeline.observe.likelihood import LIKELIHOODS
    except Exception as exc:  # noqa: BLE001 - as in optimisers()
        log.info("pipeline registries not importable here (%s): the panel uses its copy", exc)
        return FALLBACK_LIKELIHOODS
    return tuple(LIKELIHOODS)


@functools.cache
def optimiser_items() -> list[tuple[str, str, str, int]]:
    """EnumProperty items ``(name, label, description, number)``."""
    return [(n, label, desc, i) for i, (n, label, desc) in enumerate(optimisers())]


@functools.cache
def likelihood_items() -> list[tuple[str, str, str, int]]:
    """EnumProperty items of an ``ENUM_FLAG`` property: one bit per likelihood."""
    out = []
    for i, n in enumerate(likelihoods()):
        label, desc = LIKELIHOOD_LABELS.get(n, (n.replace("_", " ").title(), n))
        out.append((n, label, desc, 1 << i))
    return out
