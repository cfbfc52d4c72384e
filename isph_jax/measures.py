"""What every summary measure means (JAX-free: the command line lists them).
:data:`SHARED` holds those every run reports; each scene documents its own
(``Scene.measures``); ``isph-jax measures [SCENE]`` prints both."""

__all__ = ["SHARED"]

SHARED = {
    "status": "ok, interrupted or failed",
    "scene": "the case's name",
    "n_particles": "particles, fluid and wall",
    "n_fluid": "fluid particles (they come first in every array)",
    "steps_total": "steps taken",
    "dt": "the time step",
    "t_end": "the time reached",
    "neighbor_rebuilds": "rebuilds of the jax-md neighbour list (Verlet skin exceeded)",
    "neighbor_reallocations": "overflows that grew the list on the host (the chunk re-ran)",
    "neighbor_capacity": "neighbour slots per particle at the end",
    "compile_s": "seconds compiling (a warm persistent cache makes it small)",
    "wall_s": "seconds running after compilation",
    "ms_per_step": "wall_s per step, in ms",
    "cg_iters_mean": "mean CG iterations of the pressure solve per step",
    "cg_iters_max": "most CG iterations of one step",
    "cg_residual_max": "largest relative residual a pressure solve ended with",
    "cg_not_converged": "steps whose solve ended above the tolerance (kept; below 100x it)",
    "visc_cg_iters_mean": "mean CG iterations of the implicit viscous solve per step",
    "visc_cg_iters_max": "most CG iterations of one implicit viscous solve",
    "n_phase1": "phase-1 (Φ < 0) fluid particles at the start",
    "volume_error_max": "max over steps of |1 - V_n|, V_n the phase-1 volume over its "
                        "start (§5.1)",
    "volume_error_final": "|1 - V_n| at the end",
    "E_V_final": "the accumulated volume error E_V (5.6) at the end",
    "E_V_linear_r2": "R^2 of a straight line through E_V(t) (how linearly it grows, §5.1)",
    "misclassified": "fluid particles whose phase (Φ < 0) disagrees with the exact region, "
                     "ties within round-off not counted",
    "misclassified_deep": "misclassified particles more than 2 dx inside the wrong side",
    "misclassified_fraction": "misclassified over the phase-1 count at the start",
    "headline": "the measures the command line prints when the run ends",
    "figures": "the figure files written",
    "config": "the resolved configuration",
}
