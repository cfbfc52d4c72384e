"""From a :class:`~isph_jax.case.Case` to a :class:`Setup`: particles, stage chain,
time step.

:func:`build` works in two parts:

1. the *layout*, concrete: the lattice, which particles are fluid and which are wall,
   the kernel, the domain, the neighbour builder, the time step and the step count,
   and the two-level preconditioner's coarse operator (of the concrete initial state);
2. the *assembly*, traceable: the initial fields (velocity, pressure, Φ, density and
   viscosity per phase, the walls' velocities) and the chain of stages.  ``Setup.make``
   repeats it for a case whose float settings are replaced by traced values, which is
   how :func:`isph_jax.scene_function` differentiates any continuous setting of any
   case, with the time step and the particles of the concrete build.

Every input check that needs the particles (an empty region, a region function of the
wrong shape, overlapping solids, a wall velocity function that returns the wrong
shape) raises :class:`~isph_jax.params.ParameterError` here, before any compilation.
"""
from __future__ import annotations

import dataclasses
import math
import os
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from . import compilation
from .case import SIDES, Case, FreeSlip, traceable, with_settings
from .schemes import flow_chain, transport_chain
from .domain import Domain
from .kernels import Kernel, make_kernel
from .metrics import observations
from .neighbors import Neighbors
from .operators import pair_geometry
from .options import ISPH, Explicit, Jacobi, is_traced
from .params import ParameterError
from .preconditioners import CoarseCorrection, CoarseGrid
from .stages.chain import Chain
from .stages.interface import assign_materials
from .stages.surface_tension import surface_tension
from .stages.projection import pressure_operator
from .state import FLUID, WALL, State
from .walls import Boundaries, BoxWalls, WallMotion, lattice

__all__ = ["Setup", "StageContext", "build", "stable_dt", "stable_limit", "viscous_nu_max", "ensure_dtype", "coarse_correction"]


def ensure_dtype(dtype: str):
    """float64 needs JAX's x64 mode, a process-wide switch: turned on when a float64 case
    is built; float32 arrays made with an explicit dtype stay float32 afterwards."""
    if dtype == "float64" and not jax.config.jax_enable_x64:
        jax.config.update("jax_enable_x64", True)


def stable_dt(*, h: float, u_ref: float, nu_max: float | None, courant: float) -> float:
    """``dt <= courant h / V_max`` (advective; ``Numerics.courant``) and ``dt <= 0.125 h^2 /
    nu_max`` (viscous; ``nu_max=None`` for an implicit viscous step); no sound speed:
    this is ISPH."""
    adv = courant * h / u_ref
    return adv if nu_max is None else min(adv, 0.125 * h * h / nu_max)


@dataclasses.dataclass(frozen=True, eq=False)
class Setup:
    """A built case, ready for :func:`isph_jax.simulate`.

    state: the initial State; step: the :class:`~isph_jax.stages.Chain`; n_steps, dt,
    dx; kernel, domain, neighbors (the jax-md builder), boundaries (box walls and
    solids); n_fluid: fluid particles come first in every array; u_ref: the velocity
    scale of the time-step rule and the blow-up guard; save_every;
    observe(state) -> dict: the shared and the case's per-step scalars;
    config: the resolved configuration (written to outputs); dt_stable: the stable step
    of the time-step rule (:func:`stable_dt`, with the capillary limit) at cfl = 1;
    differentiable: the traceable settings by path with their values;
    make(theta) -> (state, chain): both again for settings ``theta`` (path -> traced
    value), everything else as built.
    """

    case: Case
    state: State
    step: Chain
    n_steps: int
    dt: float
    dx: float
    kernel: Kernel
    domain: Domain
    neighbors: Neighbors
    boundaries: Boundaries | None
    n_fluid: int
    u_ref: float
    save_every: int
    observe: Callable[[State], dict]
    make: Callable[[dict], tuple]
    differentiable: dict
    config: dict = dataclasses.field(default_factory=dict)
    dt_stable: float | None = None

    @property
    def walls(self) -> BoxWalls | None:
        return None if self.boundaries is None else self.boundaries.box

    @property
    def until(self):
        """``until(history) -> bool`` for the runner, or None."""
        if self.case.until is None:
            return None
        return lambda history: self.case.until(history, self)

    @property
    def fluid(self) -> np.ndarray:
        """(N,) bool: the fluid rows."""
        return np.arange(self.state.n) < self.n_fluid


# --- layout (concrete) ----------------------------------------------------------------

def _region(fn, x, what: str, *, distance: bool = False) -> np.ndarray:
    """Evaluate a region function on the lattice: (M,) values, checked."""
    try:
        out = host_eval(fn, x)
    except Exception as err:  # a user function: say which one failed
        raise ParameterError(f"{what}: calling it on positions of shape {x.shape} failed: "
                             f"{type(err).__name__}: {err}") from err
    shape = np.shape(out)
    if shape != (x.shape[0],):
        raise ParameterError(f"{what}: a region function must map positions ({x.shape[0]}, "
                             f"{x.shape[1]}) to ({x.shape[0]},), got shape {shape}")
    out = np.asarray(out)
    if distance and out.dtype == bool:
        raise ParameterError(f"{what}: Φ needs a signed distance function (float values, "
                             "negative inside), got a boolean mask")
    if out.dtype != bool and not np.all(np.isfinite(out)):
        raise ParameterError(f"{what}: returned non-finite values")
    return out


_TRACE_ERRORS = (jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError,
                 jax.errors.TracerBoolConversionError, jax.errors.TracerIntegerConversionError)


def host_eval(fn, *args):
    """``fn(*args)`` for host arrays ``args``, compiled as one program (one XLA
    compilation, kept by the persistent cache) rather than op by op; a function that
    cannot be traced (NumPy calls, Python branches on values) runs as it is."""
    dev = [compilation.to_device(a) for a in args]
    try:
        return compilation.jit(fn)(*dev)
    except _TRACE_ERRORS:
        return fn(*dev)


def _inside(values) -> np.ndarray:
    return values if values.dtype == bool else values < 0


@dataclasses.dataclass(frozen=True, eq=False)
class _Layout:
    x: np.ndarray            # (N, d) float64 positions: fluid, box walls, solids
    kind: np.ndarray         # (N,) int8
    n_fluid: int
    wall_rows: list          # [(mask (N,) bool, where)]: where = ("box", side) or ("solid", i)
    box_walls: BoxWalls | None
    boundaries: Boundaries | None
    domain: Domain
    kernel: Kernel
    neighbors: Neighbors
    dtype: Any


@dataclasses.dataclass(frozen=True)
class StageContext:
    """What a user stage's factory (``Insert`` / ``Replace`` of ``Case.stages``) is
    called with: ``make(ctx, **params) -> Stage``.  ``case`` (its traced settings
    included), ``dt``, ``dx``, ``kernel``, ``domain``, ``neighbors`` (the jax-md
    builder), ``boundaries`` (box walls and solids, or None), ``n`` particles,
    ``n_fluid`` (fluid rows come first)."""

    case: Case
    dt: float
    dx: float
    kernel: Kernel
    domain: Domain
    neighbors: Neighbors
    boundaries: Boundaries | None
    n: int
    n_fluid: int


MAX_STEPS = 10**7  # a run asking for more is refused (a time step far too small)
BYTES_PER_SLOT = 16 * 8  # memory a step keeps per neighbour slot, in float64 (see memory_estimate)


def memory_estimate(n: int, *, support: float, skin: float, dx: float, dim: int,
                    capacity: float, itemsize: int) -> tuple[float, int]:
    """Bytes a run's step keeps, and the neighbour slots per particle it will have:
    ``n x slots x 16`` numbers of ``itemsize`` bytes.  The pair geometry alone is 8 numbers
    a slot (index, mask, 2 displacements, distance, kernel value, 2 gradient components)
    and the solves and the scan keep about as much again; measured: 965 MB of XLA
    buffers for a 20-step chunk of the 160,000-particle tgv with 58 slots (104 bytes a
    slot in float64; benchmarks/scaling.py)."""
    r = (support + skin) / dx
    per = (math.pi * r**2 if dim == 2 else 4.0 / 3.0 * math.pi * r**3)
    slots = int(math.ceil(per * capacity))
    return float(n) * slots * 16 * itemsize, slots


def _size(b: float) -> str:
    return f"{b / 2**30:.1f} GiB" if b >= 2**30 else f"{b / 2**20:.0f} MiB"


def _machine_memory() -> int | None:
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        return None


def _check_sizes(case: Case, kernel: Kernel, n: int):
    """Contradictions a case can hold that no single setting shows: a kernel wider than
    the box, a run of too many steps, more memory than the machine has."""
    box, num = case.box, case.numerics
    short = min(h - l for l, h in zip(box.lo, box.hi))
    reach = kernel.support + num.skin * case.dx
    if reach >= 0.5 * short:
        raise ParameterError(
            f"h_factor (Numerics.h_factor = {num.h_factor:g}): the kernel support plus the "
            f"skin ({reach:.3g}) must be under half the box's shortest side ({short:g} / 2); "
            "lower h_factor or skin, or refine dx (nx)")
    itemsize = 8 if num.dtype == "float64" else 4
    need, slots = memory_estimate(n, support=kernel.support, skin=num.skin * case.dx,
                                  dx=case.dx, dim=box.dim, capacity=num.neighbor_capacity,
                                  itemsize=itemsize)
    have = _machine_memory()
    if have is not None and need > 0.8 * have:
        raise ParameterError(
            f"memory: the run needs about {_size(need)} ({n} particles x {slots} "
            f"neighbour slots x 16 numbers of {itemsize} bytes) and this machine has "
            f"{_size(have)}; coarsen dx (nx) or use float32")


def _displaced(case: Case, xl: np.ndarray, per) -> np.ndarray:
    """The lattice moved by ``Case.displacement`` (checked: shape, finite, in the box;
    wrapped on periodic axes)."""
    box = case.box
    try:
        d = np.asarray(host_eval(case.displacement, xl), dtype=np.float64)
    except Exception as err:  # a user function: say whose it is
        raise ParameterError(f"Case.displacement: calling it on the lattice (N, {box.dim}) "
                             f"failed: {type(err).__name__}: {err}") from err
    if d.shape != xl.shape or not np.all(np.isfinite(d)):
        raise ParameterError(f"Case.displacement: must return finite (N, {box.dim}) "
                             f"displacements, got shape {d.shape}")
    x = xl + d
    blo, bhi = np.asarray(box.lo), np.asarray(box.hi)
    outside = ~np.asarray(per) & ((x <= blo) | (x >= bhi))
    if outside.any():
        raise ParameterError(f"Case.displacement: moves {int(outside.any(axis=1).sum())} "
                             "lattice points out of the box; keep it inside the walls")
    return np.where(per, blo + np.mod(x - blo, bhi - blo), x)


def _layout(case: Case) -> _Layout:
    num = case.numerics
    box = case.box
    dtype = jnp.float64 if num.dtype == "float64" else jnp.float32
    dx = case.dx
    kernel = make_kernel(num.kernel, h=num.h_factor * dx, dim=box.dim)
    per = box.axes_periodic
    walled = tuple(not p for p in per)
    box_walls = (BoxWalls.for_kernel(box.lo, box.hi, dx=dx, support=kernel.support,
                                     walled=None if all(walled) else walled)
                 if any(walled) else None)
    lo = box.lo if box_walls is None else box_walls.outer_lo
    hi = box.hi if box_walls is None else box_walls.outer_hi
    domain = Domain(tuple(lo), tuple(hi), periodic=per if len(set(per)) > 1 else per[0])

    xl = lattice(box.lo, box.hi, dx)
    if case.jitter > 0:
        rng = np.random.default_rng(case.seed)
        xl = xl + case.jitter * dx * rng.uniform(-1.0, 1.0, xl.shape)
        blo, side = np.asarray(box.lo), np.asarray(box.hi) - np.asarray(box.lo)
        xl = np.where(per, blo + np.mod(xl - blo, side), xl)
    if case.displacement is not None:
        xl = _displaced(case, xl, per)
    fluid = np.ones(len(xl), bool)
    if case.fluid is not None:
        fluid = _inside(_region(case.fluid, xl, "Case.fluid"))
        if not fluid.any():
            raise ParameterError(f"Case.fluid: the region holds no particle at dx = {dx:g}; "
                                 "enlarge it or refine dx")
    solid_of = np.full(len(xl), -1)
    for i, solid in enumerate(case.solids):
        inside = _inside(_region(solid.region, xl, f"Case.solids[{i}].region"))
        if not inside.any():
            raise ParameterError(f"Case.solids[{i}].region: holds no particle at dx = {dx:g}; "
                                 "enlarge it or refine dx")
        clash = inside & (solid_of >= 0)
        if clash.any():
            j = int(solid_of[np.argmax(clash)])
            raise ParameterError(f"Case.solids[{i}].region overlaps Case.solids[{j}].region "
                                 f"({int(clash.sum())} lattice points in both)")
        solid_of[inside] = i
    fluid &= solid_of < 0
    if not fluid.any():
        raise ParameterError("Case.solids: the solids leave no fluid particle in the box")
    if isinstance(case.solver, ISPH) and not np.all(fluid | (solid_of >= 0)):
        raise ParameterError("Case.fluid: the ISPH solver has no free surface: the fluid "
                             "must fill the box outside the solids (use Solid(...) for "
                             "regions without fluid)")

    xw = np.zeros((0, box.dim)) if box_walls is None else box_walls.particles()
    xs = [xl[solid_of == i] for i in range(len(case.solids))]
    x = np.concatenate([xl[fluid], xw, *xs])
    n, nf = len(x), int(fluid.sum())
    kind = np.full(n, WALL, np.int8)
    kind[:nf] = FLUID

    wall_rows = []
    if box_walls is not None:
        face = np.full(n, -2)
        face[nf:nf + len(xw)] = box_walls.side_of(xw)
        for k, name in enumerate(SIDES[:2 * box.dim]):
            if name in box.walls:
                wall_rows.append((face == k, ("box", name)))
    start = nf + len(xw)
    for i, solid in enumerate(case.solids):
        rows = np.zeros(n, bool)
        rows[start:start + len(xs[i])] = True
        start += len(xs[i])
        wall_rows.append((rows, ("solid", i)))
    solids = tuple(s.region for s in case.solids)
    boundaries = (None if box_walls is None and not solids
                  else Boundaries(box=box_walls, solids=solids, dx=dx))
    neighbors = Neighbors(domain=domain, cutoff=kernel.support, skin=num.skin * dx,
                          capacity_multiplier=num.neighbor_capacity)
    return _Layout(x=x, kind=kind, n_fluid=nf, wall_rows=wall_rows, box_walls=box_walls,
                   boundaries=boundaries, domain=domain, kernel=kernel, neighbors=neighbors,
                   dtype=dtype)


def _wall_of(case: Case, where):
    kind, key = where
    return case.box.walls[key] if kind == "box" else case.solids[key]


def _wall_motion(case: Case, lay: _Layout, dtype) -> WallMotion | None:
    """The prescribed velocity of every particle (zero for fluid; corner blocks of the
    box walls, beyond two faces at once, are at rest), from ``case``'s walls (traced
    values in a differentiable run)."""
    if not (lay.kind == WALL).any():
        return None
    dim = case.box.dim
    fixed, moving, mirror = [], [], None
    for rows, where in lay.wall_rows:
        wall = _wall_of(case, where)
        if isinstance(wall, FreeSlip):  # mirror the normal component, copy the others
            mirror = np.ones((len(lay.x), dim)) if mirror is None else mirror
            axis = SIDES.index(where[1]) // 2
            mirror[rows] = np.eye(dim)[axis]
            continue
        vel = wall.velocity
        if vel is None:
            continue
        if callable(vel):
            moving.append((rows, vel))
        else:
            fixed.append((rows, vel))
    if is_traced([v for _, v in fixed]):
        steady = jnp.zeros((len(lay.x), dim), dtype)
        for rows, vel in fixed:
            steady = jnp.where(jnp.asarray(rows)[:, None], jnp.asarray(vel, dtype), steady)
    else:  # on the host: no XLA dispatch in a concrete build
        host = np.zeros((len(lay.x), dim))
        for rows, vel in fixed:
            host[rows] = np.asarray(vel, np.float64)
        steady = compilation.to_device(host, dtype)
    return WallMotion(steady=steady, moving=tuple(moving), mirror=mirror)


def _check_wall_functions(case: Case, lay: _Layout):
    for rows, (kind, key) in lay.wall_rows:
        wall = _wall_of(case, (kind, key))
        if callable(getattr(wall, "velocity", None)):
            where = f"Case.solids[{key}]" if kind == "solid" else f"Box.walls[{key!r}]"
            try:
                out = np.shape(wall.velocity(0.0))
            except Exception as err:
                raise ParameterError(f"{where}.velocity: the function failed at t = 0: "
                                     f"{type(err).__name__}: {err}") from err
            if out != (case.box.dim,):
                raise ParameterError(f"{where}.velocity: a function of time must return a "
                                     f"vector of {case.box.dim} numbers, got shape {out}")


# --- assembly (traceable) -------------------------------------------------------------

def _initial_state(case: Case, lay: _Layout, motion: WallMotion | None, nbrs) -> State:
    dtype = lay.dtype
    x = jnp.asarray(lay.x, dtype)
    n = len(lay.x)
    fluid = jnp.asarray(lay.kind == FLUID)
    solver = case.solver
    phi = None
    if len(case.phases) == 2:
        phi = jnp.asarray(case.phases[1].region(x)).astype(dtype)
    if isinstance(solver, ISPH):
        walls_v = jnp.zeros((n, case.box.dim), dtype) if motion is None else motion.at(0.0, dtype)
        v0 = walls_v if case.velocity is None else jnp.where(
            fluid[:, None], jnp.asarray(case.velocity(x)).astype(dtype), walls_v)
        p0 = (jnp.zeros(n, dtype) if case.pressure is None
              else jnp.asarray(case.pressure(x)).astype(dtype))
        ph0 = case.phases[0]
        if phi is None:
            rho, mu = jnp.full(n, ph0.rho, dtype), jnp.full(n, ph0.mu, dtype)
        else:
            ph1 = case.phases[1]
            rho = jnp.where(phi < 0, ph1.rho, ph0.rho).astype(dtype)
            mu = jnp.where(phi < 0, ph1.mu, ph0.mu).astype(dtype)
    else:
        v0 = jnp.where(fluid[:, None], solver.velocity(x, 0.0), 0.0).astype(dtype)
        p0 = rho = mu = None
    return State(x=x, v=v0, phi=phi, kind=jnp.asarray(lay.kind),
                 volume=jnp.full(n, case.dx ** case.box.dim, dtype),
                 t=jnp.asarray(0.0, dtype), step=jnp.asarray(0, jnp.int32), nbrs=nbrs,
                 p=p0, rho=rho, mu=mu)


def _concrete_state(case: Case, lay: _Layout, motion: WallMotion | None, nbrs) -> State:
    """:func:`_initial_state` of a concrete build, as one compiled program (the case's
    field functions traced once) where the functions can be traced."""
    def init(nbrs):
        return _initial_state(case, lay, motion, nbrs)

    try:
        return compilation.jit(init)(nbrs)
    except _TRACE_ERRORS:
        return init(nbrs)


def coarse_correction(case: Case, state: State, *, domain: Domain, kernel: Kernel):
    """The two-level preconditioner's coarse blocks (``TwoLevel.block`` dx) and the
    inverse of the Galerkin coarse operator of ``state`` (the initial configuration;
    ``state.nbrs`` allocated), or None for Jacobi or a case without a pressure solve."""
    solver = case.solver
    if not isinstance(solver, ISPH) or isinstance(solver.cg.preconditioner, Jacobi):
        return None
    grid = CoarseGrid.over(lo=domain.lo, hi=domain.hi, periodic=domain.axes,
                           block=solver.cg.preconditioner.block * case.dx)

    def operator(st):
        s = st.replace(pairs=pair_geometry(st.x, st.nbrs.idx, domain=domain, kernel=kernel))
        op = pressure_operator(s, h=kernel.h)
        return op.diag_pairs, op.offdiag, op.cols, op.rank_one

    diag, offdiag, cols, rank_one = compilation.jit(operator)(state)
    return CoarseCorrection.of(grid, x=state.x, diag=diag, offdiag=offdiag, cols=cols,
                               rank_one=rank_one)


def _chain(case: Case, lay: _Layout, *, dt: float, motion, coarse, consts) -> Chain:
    """The scheme's chain for the case, then the case's own edits (``Case.stages``)."""
    step = _scheme(case, lay, dt=dt, motion=motion, coarse=coarse, consts=consts)
    ctx = StageContext(case=case, dt=dt, dx=case.dx, kernel=lay.kernel, domain=lay.domain,
                       neighbors=lay.neighbors, boundaries=lay.boundaries, n=len(lay.x),
                       n_fluid=lay.n_fluid)
    for i, edit in enumerate(case.stages):
        try:
            step = edit.apply(step, ctx)
        except (ValueError, TypeError) as err:
            raise ParameterError(f"Case.stages.{i} ({type(edit).__name__}): {err}") from None
    return step


def _scheme(case: Case, lay: _Layout, *, dt: float, motion, coarse, consts) -> Chain:
    solver = case.solver
    common = dict(dt=dt, dx=case.dx, kernel=lay.kernel, domain=lay.domain,
                  neighbors=lay.neighbors, boundaries=lay.boundaries, n=len(lay.x),
                  phi=len(case.phases) == 2)
    if not isinstance(solver, ISPH):
        return transport_chain(solver, **common)
    materials, variable, tension = None, False, None
    if len(case.phases) == 2:
        ph0, ph1 = case.phases
        materials = assign_materials(rho=(ph1.rho, ph0.rho), mu=(ph1.mu, ph0.mu))
        variable = is_traced(ph0.rho) or is_traced(ph1.rho) or ph0.rho != ph1.rho
        sigma = case.surface_tension
        if is_traced(sigma) or sigma > 0:
            tension = surface_tension(sigma=sigma, dt=dt, width=solver.csf_width * case.dx,
                                      rho_mean=0.5 * (ph0.rho + ph1.rho))
    return flow_chain(solver, **common, motion=motion, gravity=case.body_force, coarse=coarse,
                      w0=consts[0], n0=consts[1], materials=materials,
                      variable_density=variable, surface_tension=tension)


def _steps(case: Case, t_end: float, dt: float, rounding) -> int:
    n = t_end / dt
    if not n < MAX_STEPS:
        raise ParameterError(f"dt: t_end = {t_end:g} at dt = {dt:.3g} would take {n:.3g} steps "
                             f"(at most {MAX_STEPS:g}); give a larger dt or a shorter run")
    return max(1, int(rounding(n)))


def viscous_nu_max(case: Case) -> float | None:
    """The kinematic viscosity of the explicit viscous step's limit (None: no limit):
    the largest ``mu / rho`` of the phases and, with the arithmetic mean, of a pair
    across the interface (``(mu_a + mu_b) / 2`` over the lighter density)."""
    if not (isinstance(case.solver, ISPH) and isinstance(case.solver.viscous, Explicit)):
        return None
    nu_max = max(p.mu / p.rho for p in case.phases)
    if len(case.phases) == 2 and case.solver.viscosity_mean == "arithmetic":
        a, b = case.phases
        nu_max = max(nu_max, 0.5 * (a.mu + b.mu) / min(a.rho, b.rho))
    return None if nu_max == 0 else nu_max


def stable_limit(case: Case, *, h: float, u_ref: float) -> float:
    """The stable step of the time-step rule at cfl = 1 (the one rule, used by the build
    and by a failed run's suggestion): advective, viscous (explicit predictor) and
    capillary limits."""
    limit = stable_dt(h=h, u_ref=u_ref, nu_max=viscous_nu_max(case),
                      courant=case.numerics.courant)
    sigma = case.surface_tension
    if not is_traced(sigma) and sigma > 0:  # the capillary limit (Brackbill et al. 1992)
        rho_mean = 0.5 * sum(p.rho for p in case.phases)
        limit = min(limit, math.sqrt(rho_mean * h**3 / (2 * math.pi * sigma)))
    return limit


def _time_step(case: Case, lay: _Layout, u_ref: float) -> tuple[float, int, float | None]:
    """(dt, n_steps, the stable step at cfl = 1; None where a setting is traced)."""
    num = case.numerics
    if num.dt is not None:
        try:
            limit = float(stable_limit(case, h=lay.kernel.h, u_ref=u_ref))
        except jax.errors.ConcretizationTypeError:
            limit = None
        return num.dt, _steps(case, case.t_end, num.dt, round), limit
    limit = stable_limit(case, h=lay.kernel.h, u_ref=u_ref)
    dt_max = num.cfl * limit
    n = _steps(case, case.t_end, dt_max, lambda v: math.ceil(v - 1e-9))
    return case.t_end / n, n, limit


def _u_ref(case: Case, state: State, motion) -> float:
    if case.u_ref is not None:
        return case.u_ref
    fluid = np.asarray(state.fluid)
    speeds = [float(np.max(np.linalg.norm(np.asarray(state.v)[fluid], axis=1)))]
    if motion is not None:
        speeds.append(float(np.max(np.linalg.norm(np.asarray(motion.steady), axis=1))))
        for _, fn in motion.moving:
            ts = np.linspace(0.0, case.t_end, 33)
            speeds.append(max(float(np.linalg.norm(np.asarray(fn(t)))) for t in ts))
    u = max(speeds)
    if u <= 0 and case.body_force is not None and not callable(case.body_force):
        # free fall over the box: the speed a body force can give in the box's height
        g = float(np.linalg.norm(np.asarray(case.body_force)))
        u = math.sqrt(g * max(h - l for l, h in zip(case.box.lo, case.box.hi)))
    if not u > 0:
        raise ParameterError("Case.u_ref: the time-step rule needs a velocity scale and the "
                             "case starts at rest with no moving wall or constant body "
                             "force; give u_ref (> 0) or numerics.dt")
    return u


def build(case: Case, *, config: dict | None = None) -> Setup:
    """Build a case: validate what needs the particles, lay them out, assemble the
    initial state and the chain, choose the time step."""
    if not isinstance(case, Case):
        raise TypeError(f"build: expected a Case, got {case!r}")
    ensure_dtype(case.numerics.dtype)
    lay = _layout(case)
    _check_sizes(case, lay.kernel, len(lay.x))  # before anything is allocated
    _check_wall_functions(case, lay)
    dtype = lay.dtype
    if len(case.phases) == 2:
        fl = lay.kind == FLUID
        phi_np = _region(case.phases[1].region, lay.x, "Case.phases[1].region", distance=True)
        if not (phi_np[fl] < 0).any():
            raise ParameterError(f"Case.phases[1].region: holds no fluid particle at "
                                 f"dx = {case.dx:g}; enlarge it or refine dx")
        if (phi_np[fl] < 0).all():
            raise ParameterError("Case.phases[1].region: covers all the fluid, leaving none "
                                 "for phases[0]")
    shifting = case.solver.shifting is not None
    needs_nbrs = isinstance(case.solver, ISPH) or shifting
    nbrs = lay.neighbors.allocate(np.asarray(lay.x, dtype)) if needs_nbrs else None
    motion = _wall_motion(case, lay, dtype)
    state = _concrete_state(case, lay, motion, nbrs)
    u_ref = _u_ref(case, state, motion)
    dt, n_steps, dt_stable = _time_step(case, lay, u_ref)
    with jax.ensure_compile_time_eval():  # constants, also when make() runs under a trace
        consts = (float(lay.kernel.w(0.0)), lay.kernel.lattice_sum(case.dx))  # NumPy
    coarse = coarse_correction(case, state, domain=lay.domain, kernel=lay.kernel)

    def make(theta: dict):
        c = with_settings(case, theta) if theta else case
        m = _wall_motion(c, lay, dtype)
        st = _initial_state(c, lay, m, nbrs)
        return st, _chain(c, lay, dt=dt, motion=m, coarse=coarse, consts=consts)

    step = _chain(case, lay, dt=dt, motion=motion, coarse=coarse, consts=consts)
    save_every = case.save_every or max(1, -(-n_steps // case.frames))
    setup = Setup(case=case, state=state, step=step, n_steps=n_steps, dt=dt, dx=case.dx,
                  kernel=lay.kernel, domain=lay.domain, neighbors=lay.neighbors,
                  boundaries=lay.boundaries, n_fluid=lay.n_fluid, u_ref=u_ref,
                  save_every=save_every, observe=lambda s: {}, make=make,
                  differentiable=traceable(case), config=dict(config or {}),
                  dt_stable=dt_stable)
    return dataclasses.replace(setup, observe=observations(setup))
