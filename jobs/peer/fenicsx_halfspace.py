"""FEniCSx peer of meltpoint on the peer-halfspace scene (dolfinx 0.5, Debian bookworm).

P1 Lagrange on a structured tetrahedral box mesh (the same vertices as meltpoint's
`structured = true` box at the same edge length), backward Euler, CG + hypre BoomerAMG.
The laser is a Neumann flux on the top face, the untruncated Gaussian (5.4)

    q = A P 2/(pi R^2) exp(-2 ((x - x_s)^2 + (y - y_s)^2)/R^2),

a UFL expression of the spot centre (x_s, y_s), two `Constant`s set every step to the centre
at the step's midpoint t_n + dt/2 (as meltpoint does: src/laser/path.rs, midpoint rule in time).
All other faces are insulated. Step:

    (rho c/dt) M T^{n+1} + K T^{n+1} = (rho c/dt) M T^n + int_top q(t_{n+1/2}) v ds.

Run: mpirun -n 1 python3 fenicsx_halfspace.py SCENE --edge 5e-6 --out result.json
Prints nothing but a summary line on rank 0; the JSON holds the probe values, the peak, the
energy and the timings. PETSc options pass through after `--` (e.g. `-- -ksp_monitor`).
"""

import argparse
import json
import sys
import time
from pathlib import Path

T_START = time.perf_counter()

import numpy as np
from mpi4py import MPI
from petsc4py import PETSc

import dolfinx
import dolfinx.fem.petsc
import ufl
from dolfinx import fem, geometry, mesh

sys.path.insert(0, str(Path(__file__).resolve().parent))
from problem import Problem  # noqa: E402

T_IMPORTED = time.perf_counter()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("scene")
    ap.add_argument("--edge", type=float, help="cell size [m] (default: the scene's edge length)")
    ap.add_argument("--dt", type=float)
    ap.add_argument("--t-end", type=float)
    ap.add_argument("--quadrature-degree", type=int, default=6, help="of the flux term on the top face")
    ap.add_argument("--profile", choices=("5.4", "5.5"), default="5.4",
                    help="the beam profile: (5.4) untruncated (the problem posed), or (5.5) truncated at R and "
                    "renormalised, meltpoint's (a cross-check of exact.py's (5.5) solution)")
    ap.add_argument("--rtol", type=float, default=1e-10)
    ap.add_argument("--out", help="JSON result (rank 0)")
    a, petsc_args = ap.parse_known_args()
    comm = MPI.COMM_WORLD
    prob = Problem.from_scene(a.scene, edge=a.edge, dt=a.dt, t_end=a.t_end)

    opts = PETSc.Options()
    for k, v in {"ksp_type": "cg", "pc_type": "hypre", "pc_hypre_type": "boomeramg", "ksp_rtol": a.rtol}.items():
        opts.setValue(f"heat_{k}", v)
    extra = [s for s in petsc_args if s != "--"]
    i = 0
    while i < len(extra):  # -name [value] pairs, given without a prefix
        name = extra[i].lstrip("-")
        val = extra[i + 1] if i + 1 < len(extra) and not extra[i + 1].startswith("-") else None
        opts.setValue(f"heat_{name}", val if val is not None else "")
        i += 2 if val is not None else 1

    n = prob.cells()
    domain = mesh.create_box(
        comm, [np.array(prob.box_min), np.array(prob.box_max)], list(n), cell_type=mesh.CellType.tetrahedron
    )
    V = fem.FunctionSpace(domain, ("Lagrange", 1))
    fdim = domain.topology.dim - 1
    top = mesh.locate_entities_boundary(domain, fdim, lambda x: np.isclose(x[2], prob.z_top))
    tags = mesh.meshtags(domain, fdim, top, np.full(len(top), 1, dtype=np.int32))
    ds = ufl.Measure("ds", domain=domain, subdomain_data=tags, metadata={"quadrature_degree": a.quadrature_degree})

    T = ufl.TrialFunction(V)
    v = ufl.TestFunction(V)
    Tn = fem.Function(V)
    Tn.x.array[:] = prob.T0
    Th = fem.Function(V)
    xs = fem.Constant(domain, PETSc.ScalarType(0.0))
    ys = fem.Constant(domain, PETSc.ScalarType(0.0))
    x = ufl.SpatialCoordinate(domain)
    R = prob.radius
    r2 = (x[0] - xs) ** 2 + (x[1] - ys) ** 2
    q = prob.absorbed_power * 2.0 / (np.pi * R**2) * ufl.exp(-2.0 * r2 / R**2)
    if a.profile == "5.5":
        q = ufl.conditional(ufl.le(r2, R**2), q / (1.0 - np.exp(-2.0)), 0.0)
    rc_dt = prob.rho * prob.c / prob.dt
    a_form = fem.form(rc_dt * T * v * ufl.dx + prob.k * ufl.inner(ufl.grad(T), ufl.grad(v)) * ufl.dx)
    L_form = fem.form(rc_dt * Tn * v * ufl.dx + q * v * ds(1))
    energy_form = fem.form(prob.rho * prob.c * (Th - prob.T0) * ufl.dx)

    A = dolfinx.fem.petsc.assemble_matrix(a_form)
    A.assemble()
    b = dolfinx.fem.petsc.create_vector(L_form)
    ksp = PETSc.KSP().create(comm)
    ksp.setOperators(A)
    ksp.setOptionsPrefix("heat_")
    ksp.setFromOptions()
    t_setup = time.perf_counter()

    its = []
    t = 0.0
    for step in range(prob.steps):
        xm, ym = prob.beam(t + 0.5 * prob.dt)
        xs.value = float(xm)
        ys.value = float(ym)
        with b.localForm() as loc:
            loc.set(0.0)
        dolfinx.fem.petsc.assemble_vector(b, L_form)
        b.ghostUpdate(addv=PETSc.InsertMode.ADD, mode=PETSc.ScatterMode.REVERSE)
        ksp.solve(b, Th.vector)
        if ksp.getConvergedReason() <= 0:
            raise SystemExit(f"step {step}: KSP diverged, reason {ksp.getConvergedReason()}")
        its.append(ksp.getIterationNumber())
        Th.x.scatter_forward()
        Tn.x.array[:] = Th.x.array
        t += prob.dt
    t_solve = time.perf_counter()

    # Probes: bounding-box tree, the cell that holds each point, Function.eval; each rank
    # evaluates the points in its cells and rank 0 takes the first value found.
    probes = prob.probes()
    pts = np.array([p for _, p in probes], dtype=np.float64)
    tree = geometry.BoundingBoxTree(domain, domain.topology.dim)
    cand = geometry.compute_collisions(tree, pts)
    hits = geometry.compute_colliding_cells(domain, cand, pts)
    local = np.full(len(pts), np.nan)
    idx = [i for i in range(len(pts)) if len(hits.links(i)) > 0]
    if idx:
        cells = [hits.links(i)[0] for i in idx]
        local[idx] = Th.eval(pts[idx], np.array(cells, dtype=np.int32)).ravel()
    allv = comm.gather(local, root=0)
    nowned = V.dofmap.index_map.size_local
    peak_local = float(np.max(Th.x.array[:nowned])) if nowned else -np.inf
    arg = int(np.argmax(Th.x.array[:nowned])) if nowned else 0
    peak_xyz = V.tabulate_dof_coordinates()[arg] if nowned else np.zeros(3)
    peaks = comm.gather((peak_local, [float(c) for c in peak_xyz]), root=0)
    e = comm.allreduce(fem.assemble_scalar(energy_form), op=MPI.SUM)
    ndofs = V.dofmap.index_map.size_global
    t_end = time.perf_counter()
    if comm.rank == 0:
        vals = []
        for i in range(len(pts)):
            found = [v[i] for v in allv if not np.isnan(v[i])]
            vals.append(found[0] if found else float("nan"))
        pk = max(peaks, key=lambda p: p[0])
        res = {
            "code": "fenicsx",
            "dolfinx": dolfinx.__version__,
            "profile": a.profile,
            "ranks": comm.size,
            "edge_m": prob.edge,
            "cells_per_axis": list(n),
            "dofs": int(ndofs),
            "steps": prob.steps,
            "dt_s": prob.dt,
            "ksp_iterations": its,
            "probes": {name: val for (name, _), val in zip(probes, vals)},
            "peak_K": pk[0],
            "peak_at_m": pk[1],
            "energy_J": e,
            "absorbed_J_exact": prob.absorbed_power * prob.t_end,
            "seconds": {
                "import": T_IMPORTED - T_START,
                "setup": t_setup - T_IMPORTED,
                "solve": t_solve - t_setup,
                "probes": t_end - t_solve,
                "total_in_process": t_end - T_START,
            },
        }
        if a.out:
            Path(a.out).write_text(json.dumps(res, indent=1))
        print(
            f"fenicsx: edge {prob.edge:.3g} m, {ndofs} dofs, {prob.steps} steps, KSP its {min(its)}-{max(its)}, "
            f"peak {pk[0]:.2f} K, energy {e:.4e} J (A P t = {prob.absorbed_power * prob.t_end:.4e} J), "
            f"{t_end - T_START:.2f} s in process"
        )


if __name__ == "__main__":
    main()
