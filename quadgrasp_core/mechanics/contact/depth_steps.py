"""
The steps of the search for the depth at which a pad carries a given load.

``nb_first_depth`` guesses the depth from the load at the deepest one, ``nb_bracketed`` keeps a
step inside its bracket, ``nb_next_depth`` shrinks the bracket and takes Newton's step. Both
depth solves use them: the mesh kernel ``mesh_kernels.nb_integrate_pads_at_load`` and the
analytic patches' ``analytic.force_pressed`` (docs/contact_model.md, "Depth from the grip
force"). Depths in metres; loads in any consistent units.
"""

import numba

#: Relative error of the load at which a depth solve stops refining a depth.
LOAD_TOLERANCE = 1e-6
#: Most Newton or bisection steps of a depth solve per pad (bisection alone halves the bracket
# to 2^-60 of the depth).
DEPTH_ITERATIONS = 60


@numba.njit(cache=True, nogil=True)
def nb_first_depth(depth, slope, load, target):
    """
    Return the first depth to try for a load ``target``, from the load at ``depth``.

    ``slope`` is the load's derivative in the depth there. The power law ``c d^p`` through
    that point has slope ``p c d^(p - 1)``, so ``p = slope depth / load`` (1 for a flat face,
    2 for a sphere, 1.5 for a cylinder; kept in [1, 3]) and the law reaches ``target`` at
    ``depth (target / load)^(1 / p)``. Any consistent units (m^3 and m^2 in the kernels,
    newtons and N/m in ``analytic.force_pressed``).
    """
    power = min(max(slope * depth / load, 1.0), 3.0)
    return depth * (target / load) ** (1.0 / power)


@numba.njit(cache=True, nogil=True)
def nb_bracketed(step, lo, hi):
    """
    Return ``step``, or the bracket's midpoint when it leaves ``(lo, hi)``.

    The caller stops when the result is not inside ``(lo, hi)`` (the bracket collapsed).
    """
    if not (lo < step < hi):
        return 0.5 * (lo + hi)
    return step


@numba.njit(cache=True, nogil=True)
def nb_next_depth(depth, slope, load, target, lo, hi):
    """
    Return ``(lo, hi, step)``: the bracket shrunk by the load at ``depth``, and Newton's step.

    The load grows with the depth, so a load above ``target`` bounds the depth from above,
    one below from below; Newton's step uses ``slope``, the load's derivative in the depth
    (the bracket's midpoint where it is not positive).
    """
    if load > target:
        hi = depth
    else:
        lo = depth
    step = depth - (load - target) / slope if slope > 0.0 else 0.5 * (lo + hi)
    return lo, hi, step
