"""Peer benchmark driver (called by jobs/bench-peer.sh): meltpoint and FEniCSx on the same
moving-Gaussian half-space problem, at several resolutions, against the exact solution.

For each code and edge length it runs the whole program as a subprocess (set-up included) and
times it from outside; then it reads the final temperatures at the probes, and prints and
writes the error against the exact solution next to the wall time.

- The problem posed: the untruncated Gaussian (5.4) as a surface flux (problem.py). FEniCSx
  solves exactly that. meltpoint's `gaussian` source is (5.5), truncated at R and renormalised,
  deposited in a layer of thickness d = the edge length; so meltpoint is also measured against
  the exact solutions of its own source: (5.5) on the surface, and (5.5) in the layer d.
- Probes: problem.Problem.probes() plus the peak (maximum nodal value against the exact
  maximum). With the default edges every probe is a grid vertex of both codes: meltpoint's
  value is its nodal temperature there (from fields/field_*.h5), FEniCSx's is Function.eval
  (the nodal value). At other edges a probe between vertices is interpolated linearly over
  meltpoint's node cloud (scipy LinearNDInterpolator, Delaunay of the nodes; P1 FEniCSx evaluates
  its own interpolant); the CSV says which.
- Errors are in % of the exact peak rise (T_peak - T0) of the reference they are measured
  against: rms over the probes and the peak, and the largest.
- Wall time: each configuration's fastest of --repeat interleaved runs of the whole process;
  the CSV also has all of them (walls_s) and, from the last run, the time inside the process
  (in_process_s) and in the linear solves (solve_s).
- meltpoint's source forms (--meltpoint-forms): `layer` is the scene's `gaussian` source as it
  is, `layer-on-body` the same renormalized to the beam's power on the body; `surface` is the surface flux (5.3) of the problem posed, `laser.source = "surface-flux"`
  with `laser.profile = "gaussian-untruncated"` (5.4), measured against (5.4) only.
- Both codes run on one core each: `mpirun -n 1` binds the rank to a core and
  RAYON_NUM_THREADS=1 keeps meltpoint to one thread. Both use the same dt and spot position
  (the centre at each step's midpoint, as meltpoint does). Linear solvers: each code's own
  choice — FEniCSx CG + BoomerAMG (set up once), meltpoint its default (PETSc's GMRES + ILU,
  Newton on the linear problem).
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import exact  # noqa: E402
from problem import Problem  # noqa: E402

ENV = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1", RAYON_NUM_THREADS="1")


def run(cmd, log):
    """Runs `cmd`, output to `log`; returns the wall time [s] of the whole process."""
    t0 = time.perf_counter()
    with open(log, "w") as f:
        r = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, env=ENV)
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        sys.exit(f"bench-peer: {' '.join(map(str, cmd))} failed with {r.returncode}; see {log}")
    return wall


def h5_column(path, dataset):
    """One dataset of a meltpoint field file as float64, through h5dump's binary output
    (hdf5-tools, already installed by the default set-up)."""
    tmp = Path(str(path) + dataset.replace("/", "_") + ".bin")
    subprocess.run(["h5dump", "-d", dataset, "-b", "LE", "-o", str(tmp), str(path)], check=True, stdout=subprocess.DEVNULL)
    a = np.fromfile(tmp, dtype="<f8")
    tmp.unlink()
    return a


def meltpoint_values(out_dir, prob, probes, edge):
    fields = sorted((out_dir / "fields").glob("field_*.h5"))
    if not fields:
        sys.exit(f"bench-peer: no field output in {out_dir}/fields")
    last = fields[-1]
    pos = h5_column(last, "/nodes/positions").reshape(-1, 3)
    temp = h5_column(last, "/nodes/temperature")
    vals, how = [], []
    interp = None
    for _, p in probes:
        d = np.linalg.norm(pos - np.array(p), axis=1)
        i = int(np.argmin(d))
        if d[i] < 1e-3 * edge:
            vals.append(float(temp[i]))
            how.append("vertex")
        else:
            if interp is None:
                from scipy.interpolate import LinearNDInterpolator

                interp = LinearNDInterpolator(pos, temp)
            vals.append(float(interp(np.array([p]))[0]))
            how.append("interp")
    return vals, float(temp.max()), pos[int(np.argmax(temp))].tolist(), how, len(temp)


def errors(values, peak, ref_values, ref_peak, T0):
    """(rms %, max %) of the probes and the peak, in % of the reference's peak rise."""
    e = np.array(list(values) + [peak]) - np.array(list(ref_values) + [ref_peak])
    scale = ref_peak - T0
    return 100 * float(np.sqrt(np.mean(e**2))) / scale, 100 * float(np.max(np.abs(e))) / scale


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", required=True, help="meltpoint binary")
    ap.add_argument("--scene", default="jobs/scenes/peer-halfspace.toml")
    ap.add_argument("--meltpoint-edges", default="1e-5,6.6666666666666667e-6,5e-6")
    ap.add_argument("--fenicsx-edges", default="1e-5,6.6666666666666667e-6,5e-6")
    ap.add_argument("--dt", type=float, help="time step [s] for both codes (default: the scene's)")
    ap.add_argument("--ranks", default="1", help="comma-separated MPI rank counts, e.g. 1,2")
    ap.add_argument("--meltpoint-forms", default="layer,surface",
                    help="meltpoint source forms: layer (the scene's gaussian layer source), layer-on-body (the same with "
                         "laser.layer_power = on-body), surface (the (5.4) surface flux), surface-galerkin (the same "
                         "with physics.conduction = galerkin: a linear system)")
    ap.add_argument("--fenicsx-dt-factors", default="1",
                    help="comma-separated factors of dt FEniCSx runs every edge at, e.g. 1,0.5,0.25 (backward Euler is "
                         "fixed for FEniCSx: a smaller dt is how it lowers its time error)")
    ap.add_argument("--meltpoint-dt-factors", default="1",
                    help="comma-separated factors of dt meltpoint runs every edge and form at, e.g. 1,2")
    ap.add_argument("--meltpoint-set", action="append", default=[], metavar="KEY=VALUE",
                    help="a scene override for every meltpoint run (repeatable), e.g. discretization.gamma_lme=2")
    ap.add_argument("--no-dt-check", dest="dt_check", action="store_false",
                    help="skip the FEniCSx run at its finest edge with dt/2 (which measures the time-step error)")
    ap.add_argument("--repeat", type=int, default=3, help="runs per configuration; the fastest counts")
    ap.add_argument("--out", default="runs/peer")
    ap.add_argument("--docs-png", help="also copy the plot here")
    a = ap.parse_args()

    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    t_bench = time.perf_counter()
    prob = Problem.from_scene(a.scene, dt=a.dt)
    mp_edges = [float(x) for x in a.meltpoint_edges.split(",") if x]
    fx_edges = [float(x) for x in a.fenicsx_edges.split(",") if x]
    ranks = [int(x) for x in a.ranks.split(",") if x]
    forms = [x for x in a.meltpoint_forms.split(",") if x]
    form_sets = {"layer": [], "layer-on-body": ["--set", "laser.layer_power=on-body"],
                 "surface": ["--set", "laser.source=surface-flux", "--set", "laser.profile=gaussian-untruncated"],
                 # The same with Galerkin conduction: a linear system (constant properties), which
                 # meltpoint solves with one Newton update per step on a tangent and PC kept for the
                 # run (solver.newton.linear_steps = "reuse"), as FEniCSx assembles once.
                 "surface-galerkin": ["--set", "laser.source=surface-flux", "--set",
                                      "laser.profile=gaussian-untruncated", "--set", "physics.conduction=galerkin"]}
    # The same with the second-order implicit integrator (time.integrator = "bdf2").
    form_sets["surface-galerkin-bdf2"] = form_sets["surface-galerkin"] + ["--set", "time.integrator=bdf2"]
    fx_factors = [float(x) for x in a.fenicsx_dt_factors.split(",") if x]
    mp_factors = [float(x) for x in a.meltpoint_dt_factors.split(",") if x]
    for fm in forms:
        if fm not in form_sets:
            sys.exit(f"bench-peer: --meltpoint-forms: unknown form `{fm}` (known: {', '.join(form_sets)})")
    probes = prob.probes()
    pts = [p for _, p in probes]
    T0 = prob.T0
    print(
        f"bench-peer: {a.scene}: box {[round(b * 1e6) for b in prob.box_max]} µm, R = {prob.radius * 1e6:g} µm, "
        f"A P = {prob.absorbed_power:g} W, v = {prob.tracks[0][2]:g} m/s, kappa = {prob.kappa:.3g} m^2/s, "
        f"t = {prob.t_end:g} s, dt = {prob.dt:g} s ({prob.steps} steps)"
    )

    # --- the exact solution and its checks ---------------------------------------------------
    t0 = time.perf_counter()
    ver = exact.verify(prob, probes, log=lambda s: print("  " + s))
    ref = {"5.4": exact.temperature(prob, pts, profile="5.4"), "5.5": exact.temperature(prob, pts, profile="5.5")}
    ref_peak = {k: exact.peak(prob, k)[1] for k in ref}
    wall_img = exact.wall_effect(prob, pts)
    wall_rel = float(np.max(np.abs(wall_img))) / (ref_peak["5.4"] - T0)
    print(
        f"  walls: the image sources of the five insulated far walls change the probes by at most "
        f"{np.max(np.abs(wall_img)):.1e} K ({100 * wall_rel:.1e} % of the peak rise)"
    )
    layer_refs = {}  # (5.5) in the layer d = edge, per edge meltpoint runs at
    for h in mp_edges:
        pl = Problem.from_scene(a.scene, edge=h, dt=a.dt)
        layer_refs[h] = (exact.temperature(pl, pts, profile="5.5", layer=pl.layer), exact.peak(pl, "5.5", layer=pl.layer)[1], pl.layer)
    print(f"  exact solution and checks: {time.perf_counter() - t0:.1f} s")
    print(
        f"  beam profiles: (5.4) puts {100 * (1 - math.exp(-2)):.2f} % of A P within r <= R, meltpoint's (5.5) 100 % with a "
        f"{1 / (1 - math.exp(-2)):.4f}x higher peak flux; exact peak T: (5.4) {ref_peak['5.4']:.2f} K, (5.5) {ref_peak['5.5']:.2f} K"
    )
    print("  probes (exact, end time):")
    for (n, p), a4, a5 in zip(probes, ref["5.4"], ref["5.5"]):
        print(f"    {n:22s} ({p[0] * 1e6:5.0f}, {p[1] * 1e6:5.0f}, {p[2] * 1e6:5.0f}) µm   (5.4) {a4:9.3f} K   (5.5) {a5:9.3f} K")

    rows = []
    probe_rows = []

    def record(code, nranks, edge, wall, values, peak, how, ndofs, energy, extra, dt=prob.dt, form=""):
        row = {
            "code": code,
            "form": form,
            "ranks": nranks,
            "edge_m": edge,
            "dofs": ndofs,
            "steps": int(round(prob.t_end / dt)),
            "dt_s": dt,
            "wall_s": wall,
            "peak_K": peak,
            "energy_J": energy,
            "energy_vs_APt": energy / (prob.absorbed_power * prob.t_end),
            "probe_values": ",".join(sorted(set(how))),
        }
        row["rms_pct_5.4"], row["max_pct_5.4"] = errors(values, peak, ref["5.4"], ref_peak["5.4"], T0)
        if code == "meltpoint" and form.startswith("layer"):
            row["rms_pct_5.5"], row["max_pct_5.5"] = errors(values, peak, ref["5.5"], ref_peak["5.5"], T0)
            lv, lp, d = layer_refs[edge]
            row["layer_m"] = d
            row["rms_pct_5.5_layer"], row["max_pct_5.5_layer"] = errors(values, peak, lv, lp, T0)
        row.update(extra)
        rows.append(row)
        for (n, p), v, hw, e4 in zip(probes, values, how, ref["5.4"]):
            probe_rows.append({"code": code, "form": form, "ranks": nranks, "edge_m": edge, "dt_s": dt, "probe": n, "x_m": p[0], "y_m": p[1], "z_m": p[2], "T_K": v, "how": hw, "exact_5.4_K": e4})
        probe_rows.append({"code": code, "form": form, "ranks": nranks, "edge_m": edge, "dt_s": dt, "probe": "peak", "x_m": "", "y_m": "", "z_m": "", "T_K": peak, "how": "max node", "exact_5.4_K": ref_peak["5.4"]})
        print(
            f"  {code:9s} {form:8s} n={nranks} edge {edge * 1e6:6.3f} µm dt {dt:.2g} s: {wall:7.2f} s, {ndofs} dofs, rms {row['rms_pct_5.4']:.2f} % "
            f"max {row['max_pct_5.4']:.2f} % vs (5.4)"
            + (f"; vs (5.5) {row['rms_pct_5.5']:.2f} / {row['max_pct_5.5']:.2f} %, vs (5.5) in layer {row['rms_pct_5.5_layer']:.2f} / {row['max_pct_5.5_layer']:.2f} %" if "rms_pct_5.5" in row else "")
        )

    # --- FEniCSx: warm-up (JIT form compilation, cached in ~/.cache/fenics), then the runs ----
    fx = [sys.executable, str(HERE / "fenicsx_halfspace.py"), a.scene]
    if fx_edges:
        wu = run(["mpirun", "-n", "1"] + fx + ["--edge", str(max(fx_edges)), "--t-end", str(prob.dt), "--out", str(out / "fenicsx-warmup.json")] + (["--dt", str(a.dt)] if a.dt else []), out / "fenicsx-warmup.log")
        print(f"  fenicsx warm-up (form compilation, not counted): {wu:.1f} s")
    fx_runs = [(n, h, prob.dt * f) for f in fx_factors for n in ranks for h in fx_edges]
    if a.dt_check and fx_edges and (1, min(fx_edges), prob.dt / 2) not in fx_runs:
        fx_runs.append((1, min(fx_edges), prob.dt / 2))
    mp_runs = [(n, h, fm, prob.dt * f) for f in mp_factors for fm in forms for n in ranks for h in mp_edges]

    def mp_tag(n, h, fm, dt):
        return f"meltpoint-{fm}-n{n}-h{h:.4g}" + ("" if dt == prob.dt else f"-dt{dt:.3g}")
    walls = {}
    # Repetitions interleave the configurations, so that load from elsewhere on the machine hits
    # them alike; each configuration's wall time is its fastest repetition.
    for rep in range(a.repeat):
        for n, h, dt in fx_runs:
            tag = f"fenicsx-n{n}-h{h:.4g}" + ("" if dt == prob.dt else f"-dt{dt:.3g}")
            cmd = ["mpirun", "-n", str(n)] + fx + ["--edge", repr(h), "--dt", repr(dt), "--out", str(out / f"{tag}.json")]
            walls.setdefault(tag, []).append(run(cmd, out / f"{tag}.log"))
        for n, h, fm, dt in mp_runs:
            tag = mp_tag(n, h, fm, dt)
            d = out / tag
            if d.exists():
                shutil.rmtree(d)
            cmd = ["mpirun", "-n", str(n), a.bin, "run", a.scene, "--out", str(d), "--set", f"geometry.edge_length_m={h!r}", "--set", f"time.dt_s={dt!r}"] + form_sets[fm] + [x for kv in a.meltpoint_set for x in ("--set", kv)]
            walls.setdefault(tag, []).append(run(cmd, out / f"{tag}.log"))
        print(f"  repetition {rep + 1}/{a.repeat} (load average {os.getloadavg()[0]:.1f}): " + ", ".join(f"{k} {v[-1]:.2f} s" for k, v in walls.items()))
    for n, h, dt in fx_runs:
        tag = f"fenicsx-n{n}-h{h:.4g}" + ("" if dt == prob.dt else f"-dt{dt:.3g}")
        r = json.loads((out / f"{tag}.json").read_text())
        vals = [r["probes"][name] for name, _ in probes]
        record("fenicsx", n, h, min(walls[tag]), vals, r["peak_K"], ["eval"] * len(vals), r["dofs"], r["energy_J"],
               {"in_process_s": r["seconds"]["total_in_process"], "solve_s": r["seconds"]["solve"],
                "ksp_its_per_step": float(np.mean(r["ksp_iterations"])), "walls_s": " ".join(f"{w:.3f}" for w in walls[tag])}, dt=dt)
    for n, h, fm, dt in mp_runs:
        tag = mp_tag(n, h, fm, dt)
        d = out / tag
        s = json.loads((d / "summary.json").read_text())
        vals, peak, _, how, nn = meltpoint_values(d, prob, probes, h)
        record("meltpoint", n, h, min(walls[tag]), vals, peak, how, nn, s["energy"]["input_J"],
               {"in_process_s": s["wall_s"], "solve_s": s["stages"].get("ksp", {}).get("seconds_max", float("nan")),
                "ksp_its_per_step": s["counts"]["ksp_iterations"] / s["steps"], "points": s["counts"]["points"],
                "surface_power_max_rel_error": s["qoi"].get("surface_power_max_relative_error", ""),
                "energy_audit": s["energy"]["relative_error"],
                "walls_s": " ".join(f"{w:.3f}" for w in walls[tag])}, form=fm, dt=dt)

    # --- table, CSV, plot ---------------------------------------------------------------------
    keys = ["code", "form", "ranks", "edge_m", "dofs", "points", "steps", "dt_s", "wall_s", "in_process_s", "solve_s", "ksp_its_per_step",
            "rms_pct_5.4", "max_pct_5.4", "rms_pct_5.5", "max_pct_5.5", "layer_m", "rms_pct_5.5_layer", "max_pct_5.5_layer",
            "peak_K", "energy_J", "energy_vs_APt", "surface_power_max_rel_error", "energy_audit", "probe_values", "walls_s"]
    with open(out / "peer.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow(r)
    with open(out / "probes.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(probe_rows[0].keys()))
        w.writeheader()
        w.writerows(probe_rows)
    json.dump({"exact_checks": ver, "wall_effect_max_K": float(np.max(np.abs(wall_img))), "exact_peak_K": ref_peak,
               "probes": {n: {"xyz_m": p, "exact_5.4_K": float(e4), "exact_5.5_K": float(e5)} for (n, p), e4, e5 in zip(probes, ref["5.4"], ref["5.5"])}},
              open(out / "exact.json", "w"), indent=1)

    def fmt(r, k):
        v = r.get(k)
        return "—" if v is None else f"{v:.2f}"

    print()
    print(f"Peer benchmark: error at {len(probes)} probes + the peak, in % of the exact peak rise; wall = the whole process (set-up included), one core per rank")
    print(f"{'code':10}{'form':>8}{'ranks':>6}{'edge µm':>9}{'dofs':>8}{'steps':>6}{'wall s':>8}{'rms% (5.4)':>11}{'max% (5.4)':>11}{'rms% (5.5)':>11}{'max% (5.5)':>11}{'rms% layer':>11}{'max% layer':>11}{'energy/APt':>11}")
    for r in rows:
        print(f"{r['code']:10}{r['form']:>8}{r['ranks']:>6}{r['edge_m'] * 1e6:>9.3f}{r['dofs']:>8}{r['steps']:>6}{r['wall_s']:>8.2f}{fmt(r, 'rms_pct_5.4'):>11}{fmt(r, 'max_pct_5.4'):>11}"
              f"{fmt(r, 'rms_pct_5.5'):>11}{fmt(r, 'max_pct_5.5'):>11}{fmt(r, 'rms_pct_5.5_layer'):>11}{fmt(r, 'max_pct_5.5_layer'):>11}{r['energy_vs_APt']:>11.4f}")
    print("(5.4): against the problem posed, the untruncated Gaussian surface flux; (5.5): against meltpoint's own truncated profile on the"
          " surface; layer: (5.5) deposited uniformly over a layer d = the edge length, as meltpoint's layer source does."
          " meltpoint forms: layer = `gaussian` (5.5) in a layer d = h; surface = `surface-flux` with the (5.4) profile.")

    # Time to accuracy: each code's (and form's) fastest run at or below 5, 2 and 1 % rms (5.4).
    print("\nTime to accuracy (fastest whole run with rms (5.4) at or below the target; — = not reached):")
    groups = sorted({(r["code"], r["form"]) for r in rows})
    print(f"{'code':10}{'form':>24}" + "".join(f"{f'<= {g:g} %':>30}" for g in (5, 2, 1)))
    for code, fm in groups:
        cells = []
        for goal in (5.0, 2.0, 1.0):
            ok = [r for r in rows if r["code"] == code and r["form"] == fm and r["rms_pct_5.4"] <= goal]
            if ok:
                b = min(ok, key=lambda r: r["wall_s"])
                cells.append(f"{b['wall_s']:.2f} s ({b['edge_m'] * 1e6:.3g} µm, dt {b['dt_s']:.2g})")
            else:
                cells.append("—")
        print(f"{code:10}{fm:>24}" + "".join(f"{c:>30}" for c in cells))

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    fig, axes = plt.subplots(1, 2, figsize=(11, 5.0), sharex=True)
    series = [("fenicsx", "", "5.4", "FEniCSx P1 vs exact (5.4)", "C0", "o", "-"),
              ("meltpoint", "surface", "5.4", "meltpoint surface flux (5.4) vs exact (5.4)", "C2", "D", "-"),
              ("meltpoint", "surface-galerkin", "5.4", "meltpoint surface flux, Galerkin (linear steps), vs exact (5.4)", "C4", "v", "-"),
              ("meltpoint", "surface-galerkin-bdf2", "5.4", "meltpoint surface flux, Galerkin, BDF2, vs exact (5.4)", "C5", "P", "-"),
              ("meltpoint", "layer", "5.4", "meltpoint layer (5.5), d = h, vs exact (5.4), the problem posed", "C3", "s", "-"),
              ("meltpoint", "layer", "5.5", "meltpoint layer vs exact (5.5) on the surface", "C3", "s", "--"),
              ("meltpoint", "layer", "5.5_layer", "meltpoint layer vs exact (5.5) in its layer d = h", "C1", "^", ":")]
    for ax, kind in zip(axes, ("rms", "max")):
        for code, fm, refk, label, col, mk, ls in series:
            dts = sorted({r["dt_s"] for r in rows if r["code"] == code and r["form"] == fm}, reverse=True)
            for n in ranks:
              for k, dt in enumerate(dts):
                sel = [r for r in rows if r["code"] == code and r["form"] == fm and r["ranks"] == n and r["dt_s"] == dt and f"{kind}_pct_{refk}" in r]
                # The dt-check row alone (FEniCSx's finest edge at dt/2) is a star below.
                if not sel or (code == "fenicsx" and len(sel) == 1 and dt != prob.dt and len(fx_edges) > 1):
                    continue
                sel.sort(key=lambda r: r["wall_s"])
                xs = [r["wall_s"] for r in sel]
                ys = [r[f"{kind}_pct_{refk}"] for r in sel]
                frac = "" if dt == prob.dt else f", dt × {dt / prob.dt:.3g}"
                ax.plot(xs, ys, ls=(ls if k == 0 else (":" if k == 1 else "-.")), marker=mk, color=col, alpha=(1.0 if n == 1 else 0.5) * (1.0 if k == 0 else 0.7),
                        label=label + frac + ("" if n == 1 else f", {n} ranks"))
                if refk in ("5.4",) and n == ranks[0] and fm != "layer":
                    for r, x, y in zip(sel, xs, ys):
                        ax.annotate(f"{r['edge_m'] * 1e6:.3g} µm", (x, y), textcoords="offset points", xytext=(4, 4), fontsize=7, color=col)
        extra = [r for r in rows if r["code"] == "fenicsx" and r["dt_s"] != prob.dt
                 and sum(1 for q in rows if q["code"] == "fenicsx" and q["dt_s"] == r["dt_s"]) == 1 and len(fx_edges) > 1]
        for r in extra:
            ax.plot([r["wall_s"]], [r[f"{kind}_pct_5.4"]], marker="*", color="C0", ms=10, ls="none",
                    label=f"FEniCSx {r['edge_m'] * 1e6:.3g} µm, dt/2" if kind == "rms" else None)
        ax.set_xscale("log")
        ax.set_yscale("log")
        for axis in (ax.xaxis, ax.yaxis):
            axis.set_major_locator(matplotlib.ticker.LogLocator(subs=(1.0, 2.0, 5.0)))
            axis.set_major_formatter(matplotlib.ticker.FormatStrFormatter("%g"))
            axis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_xlabel("wall time of the whole run [s] (1 core per rank)")
        ax.set_ylabel(f"{kind} probe error [% of exact peak rise]")
        ax.grid(True, which="both", alpha=0.3)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=3, fontsize=8, frameon=False)
    fig.suptitle(f"Peer benchmark: moving Gaussian on an insulated half-space, dt = {prob.dt:g} s, {prob.steps} steps", fontsize=10)
    fig.tight_layout(rect=(0, 0.12, 1, 1))
    png = out / "pareto.png"
    fig.savefig(png, dpi=110)
    if a.docs_png:
        fig.savefig(a.docs_png, dpi=80)
    print(f"machine: {os.cpu_count()} cores, load average (1 min) {os.getloadavg()[0]:.1f} at the end: other work on the machine slows some repetitions")
    print(f"\nCSV: {out / 'peer.csv'} (per run), {out / 'probes.csv'} (per probe); plot: {png}; total {time.perf_counter() - t_bench:.0f} s")


if __name__ == "__main__":
    main()
