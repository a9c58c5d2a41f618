"""Benchmark: the default moving-train scenario (15 cars, 200 km/h, dt 0.005 s) in real time.

Prints simulated seconds per wall second (the real-time factor; target >= 20 on one core)
and the per-step cost split: the coupled step (``CoupledStepper.step``: history, solves,
moving contacts, interface), contact forces (vehicle state and wheel forces, safety
filter) and the rest (indices, bridge outputs, the step result); then every operation the step
calls with its exclusive time inside the step (:func:`step_parts`).  Then the step's six main
operations each timed alone, repeatedly on one mid-run state (warm caches, no other work in
between; :func:`pieces`): the least each costs in this formulation, against the per-step budget
of the 20x target (dt / 20 = 250 us at dt 0.005 s).
Single-thread BLAS, set as the ``vrbi`` commands set it (:func:`~vrbi_ros.engine.threads.engine_threads`:
one thread unless OMP/OPENBLAS/MKL_NUM_THREADS are set), medians of several runs.

    .venv/bin/python benchmarks/bench_train.py [--repeats 3] [--steps 600] [--record tcu068]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections import defaultdict

from vrbi_ros.engine.coupling import stepper as stepper_mod
from vrbi_ros.engine.studies import simulate as simulate_mod
from vrbi_ros.engine.studies.scenario import load_scenario
from vrbi_ros.engine.threads import engine_threads

#: the per-step split of :func:`one_run`: (owner, function, phase)
PHASES = [(stepper_mod.CoupledStepper, "step", "coupled_step"),
          (simulate_mod.kernels, "contact_forces", "contact_forces"),       # the wheel forces, then
          (simulate_mod.kernels, "filter_yq", "contact_forces")]            # their filter and YQ


class Timers:
    """Wall time per label of the functions it wraps, exclusive: a wrapped call made inside
    another counts in its own label, not also in the caller's (no double counting)."""

    def __init__(self):
        self.totals = defaultdict(float)
        self._stack = []
        self._originals = []

    def wrap(self, label, fn):
        """``fn`` timed under ``label`` (a string, or a function of the call's arguments giving it)."""
        def wrapped(*a, **k):
            lab = label(*a) if callable(label) else label
            self._stack.append(0.0)
            t = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                elapsed = time.perf_counter() - t
                self.totals[lab] += elapsed - self._stack.pop()
                if self._stack:
                    self._stack[-1] += elapsed
        return wrapped

    def patch(self, owner, name: str, label) -> None:
        """Replace ``owner.name`` by its timed version until :meth:`restore`."""
        fn = getattr(owner, name)
        self._originals.append((owner, name, fn))
        setattr(owner, name, self.wrap(label, fn))

    def restore(self) -> None:
        for owner, name, fn in reversed(self._originals):
            setattr(owner, name, fn)
        self._originals.clear()


def step_parts(sc, steps: int) -> dict:
    """[us per step] the exclusive time of each operation ``Simulation.step`` calls (an
    operation's own timed calls count in theirs, not in it), over ``steps`` steps after 50:
    the coupled step's element pattern, gather of the inverse's blocks, interface matrix and its
    LU, W^T rows, banded substitutions (all rows / the window), history product, compiled
    kernels, the rest of the step (its own Python: argument handling, small numpy operations)
    and the step's result (contact forces, safety indices, bridge outputs).  Timers cost about
    1 us per call, so the parts add up to a little more than an untimed step."""
    from vrbi_ros.engine.integration import kernels
    sim = simulate_mod.Simulation(sc)
    for _ in range(50):
        sim.step()
    part = sim.stepper._part
    timers = Timers()

    C = stepper_mod.CoupledStepper
    targets = [(simulate_mod.Simulation, "step", "simulation_glue"), (simulate_mod.Simulation, "_result", "step_result"),
               (C, "step", "coupled_step_glue"), (C, "_pattern", "element_pattern"),
               (C, "_gather_columns", "gather_inverse_blocks"), (C, "_interface_matrix", "interface_matrix"),
               (C, "_solve_interface", "interface_lu_solve"), (C, "_w_rows", "w_rows"),
               (stepper_mod, "_solve", lambda solver, *a: "substitution_all_rows" if solver.n == part.n
                else "substitution_window")]
    targets += [(kernels, k, "kernel_" + k) for k in ("wheel_rows", "vehicle_rhs", "scatter_wheels", "window_correct",
                                                      "finish_step")]
    history = part.history

    class TimedProduct:                      # the history product r_s = [M | C | F] [...] (a sparse product)
        def __matmul__(self, x):
            return timed_product(x)

    timed_product = timers.wrap("history_product", history.__matmul__)

    n = max(1, min(steps, sim.n_steps - 50))
    try:
        for target in targets:
            timers.patch(*target)
        part.history = TimedProduct()
        t0 = time.perf_counter()
        for _ in range(n):
            sim.step()
        wall = time.perf_counter() - t0
    finally:
        part.history = history
        timers.restore()
    out = {k: 1e6 * v / n for k, v in sorted(timers.totals.items(), key=lambda kv: -kv[1])}
    out["_total"] = 1e6 * wall / n
    return out


def one_run(sc, steps: int, split: bool) -> dict:
    sim = simulate_mod.Simulation(sc)
    timers = Timers()
    try:
        for target in PHASES if split else ():
            timers.patch(*target)
        t0 = time.perf_counter()
        for _ in range(min(steps, sim.n_steps)):
            sim.step()
        wall = time.perf_counter() - t0
    finally:
        timers.restore()
    totals = timers.totals
    n = min(steps, sim.n_steps)
    out = {"steps": n, "wall_s": wall, "ms_per_step": 1e3 * wall / n, "realtime_factor": n * sim.dt / wall,
           "dofs": sim.system.ndof, "contact_dofs": 12 * sc.cars}
    if split:
        accounted = sum(totals.values())
        out["split_ms_per_step"] = {k: 1e3 * v / n for k, v in totals.items()}
        out["split_ms_per_step"]["other"] = 1e3 * (wall - accounted) / n
    return out


def pieces(sim, repeats: int = 2000) -> dict:
    """[us] each main operation of ``CoupledStepper.step`` alone, on the current state, repeated
    ``repeats`` times (median of 5 batches): the history product r_s = [M | C | F] [h_a; h_v; u_g],
    the banded substitution on all rows, the Woodbury correction's substitution on its window,
    the interface matrix assembled from the inverse's blocks, its banded LU solve (dgbsv) and the
    vehicles' W^T rows.  Warm caches: a floor, not the cost inside a step (where the operations
    evict each other's arrays)."""
    from scipy.linalg.lapack import dgbsv

    from vrbi_ros.engine.coupling.stepper import _solve
    st = sim.stepper
    part, nk = st._part, st.nk
    e, R, pat = st._kinematics(st.t)
    W, N = st._w_rows(R), R[:, :, :nk]
    x = st._buffers[st._current][part.n:].copy()
    r = part.history @ x
    w = pat.window
    load = r[:w.t1 - w.t0] if w is not None else None
    ab = st._interface_matrix(pat, W, N)
    Wz = (W.swapaxes(1, 2) @ r[pat.rows].reshape(W.shape[0], W.shape[1], -1)).reshape(-1, r.shape[1])
    kl, ku = pat.coupling.kl, pat.coupling.ku
    work = {
        "history_product": lambda: part.history @ x,
        "banded_solve_all_rows": lambda: part.solve(r),
        "window_solve": (lambda: _solve(w.schur, load)) if w is not None else None,
        "interface_matrix": lambda: st._interface_matrix(pat, W, N),
        "interface_lu_solve": lambda: dgbsv(kl, ku, ab.copy(order="F"), Wz),
        "w_rows": lambda: st._w_rows(R),
    }
    copy = lambda: ab.copy(order="F")  # noqa: E731   (subtracted from the LU's time)
    out = {}
    for name, f in list(work.items()) + [("_copy", copy)]:
        if f is None:
            continue
        f()
        batches = []
        for _ in range(5):
            t = time.perf_counter()
            for _ in range(repeats // 5):
                f()
            batches.append((time.perf_counter() - t) / (repeats // 5) * 1e6)
        out[name] = statistics.median(batches)
    out["interface_lu_solve"] -= out.pop("_copy")
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--steps", type=int, default=600, help="steps timed per run (the train is on the bridge)")
    p.add_argument("--record", default="tcu068")
    p.add_argument("--cars", type=int, default=15)
    args = p.parse_args()
    engine_threads(1)
    from vrbi_ros.engine.integration import kernels
    kernels_s = kernels.compile_all()        # built ahead of time (make), or Numba's JIT at first use
    sc = load_scenario("moving_train").with_overrides(record=args.record, cars=args.cars)
    t0 = time.perf_counter()
    simulate_mod.Simulation(sc)
    setup = time.perf_counter() - t0
    plain = [one_run(sc, args.steps, split=False) for _ in range(args.repeats)]
    split = one_run(sc, args.steps, split=True)
    med = statistics.median(r["ms_per_step"] for r in plain)
    floor_sim = simulate_mod.Simulation(sc)
    for _ in range(min(args.steps, floor_sim.n_steps)):
        floor_sim.step()
    floor = pieces(floor_sim)
    parts = step_parts(sc, args.steps)
    summary = {
        "scenario": "moving_train", "cars": args.cars, "speed_kmh": sc.speed_kmh, "dt_s": sc.dt_s,
        "dofs": plain[0]["dofs"], "contact_dofs": plain[0]["contact_dofs"], "setup_s": setup,
        "kernels_compile_or_load_s": kernels_s, "kernels_backend": kernels.BACKEND,
        "ms_per_step_runs": [r["ms_per_step"] for r in plain], "ms_per_step_median": med,
        "realtime_factor_median": sc.dt_s / (med * 1e-3), "target_realtime_factor": 20.0,
        "split_ms_per_step": split["split_ms_per_step"],
        "step_parts_us": parts, "pieces_alone_us": floor, "pieces_alone_sum_us": sum(floor.values()),
        "budget_us_per_step_at_target": 1e6 * sc.dt_s / 20.0,
    }
    print(f"moving train: {args.cars} cars, {sc.speed_kmh:.0f} km/h, dt {sc.dt_s} s, {summary['dofs']} structure DOFs, "
          f"{summary['contact_dofs']} contact DOFs; set-up {setup:.2f} s; compiled kernels {kernels_s:.2f} s "
          + ("(built ahead of time)" if kernels.BACKEND == "aot" else
             "(Numba's JIT: compiled on a machine's first run, then loaded from its cache)"))
    print(f"  per step (median of {args.repeats} x {plain[0]['steps']} steps): {med:.3f} ms "
          f"-> {summary['realtime_factor_median']:.2f} x real time (target 20)")
    for k, v in summary["split_ms_per_step"].items():
        print(f"    {k:15s} {v:7.3f} ms/step")
    print(f"  inside the step (exclusive times, one timed run of {min(args.steps, floor_sim.n_steps - 50)} steps; us):")
    for k, v in parts.items():
        if k != "_total":
            print(f"    {k:26s} {v:7.1f}")
    print(f"    {'(the timed steps)':26s} {parts['_total']:7.1f}")
    print(f"  the main operations alone (warm caches, after {min(args.steps, floor_sim.n_steps)} steps; us):")
    for k, v in floor.items():
        print(f"    {k:22s} {v:7.1f}")
    print(f"    {'sum':22s} {summary['pieces_alone_sum_us']:7.1f}   (budget per step at 20 x: "
          f"{summary['budget_us_per_step_at_target']:.0f} us, everything included)")
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
