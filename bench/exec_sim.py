"""Executed-simulation throughput on the CPU: candidates per minute per worker and where the time goes.

    python bench/exec_sim.py --data runs/quick --n 40

- Runs n candidates of a label dataset (the exec-sim sample: stratified over the bins) through the
  real protocol in this process, one worker: the batched IK gate, RRT-Connect, Newton physics.
  Prints executed candidates per minute per worker, the time split (gate, planning, physics, other),
  the planning time by `plan_status` (exact, timeout, tight_start, ...) and the physics real-time
  factor. Goal: 10,000 candidates in <= 2 h on 2 cores, i.e. <= 1.4 s of CPU per candidate.
- Planner reference: every transit those candidates planned is planned again with OMPL's default
  motion validator (one Python validity call per state, `Planner(batched_edges=False)`), same
  seeds and resolution; prints the median planning time of both and the ratio.
- Physics reference: the first `--physics-ref` candidates that ran in physics run again through
  Newton's `SolverMuJoCo.step` every physics step (`sim.stepping = "newton"`) instead of MuJoCo
  stepped directly (the CPU default), same plans; prints both physics step rates, the ratio and how
  many outcomes differ.
"""

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import machine_info  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True, help="label dataset directory (wgp label)")
    ap.add_argument("--n", type=int, default=40, help="candidates")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--physics-ref", type=int, default=8, help="candidates rerun with Newton stepping (0: none)")
    args = ap.parse_args()

    import warp as wp

    wp.config.quiet = True
    from dataclasses import replace

    from sims.exec_sim import make_executor, plan_exec, plan_seeds
    from sims.executor import ExecConfig, Executor
    from sims.planner import Planner

    print(machine_info())
    plan = plan_exec(args.data, args.n, seed=args.seed, shard_size=args.n)
    t0 = time.perf_counter()
    ex = make_executor(plan.run_config, ExecConfig(), "cpu")
    print(f"setup (world, planner, label context): {time.perf_counter() - t0:.1f} s")
    rows = plan.shard(0)
    ids = rows["candidate_id"].astype(np.int64)
    T = {k: rows[k].astype(np.float64) for k in ("T_W_Oi", "T_Oi_G", "T_W_Of")}
    ex.run(ex.gate(T["T_W_Oi"][:1], T["T_Oi_G"][:1], T["T_W_Of"][:1]), 0,
           {"T_W_Oi": T["T_W_Oi"][0], "T_O_G": T["T_Oi_G"][0], "T_W_Of": T["T_W_Of"][0]}, 0)  # warm the kernels

    t_all = time.perf_counter()
    t0 = time.perf_counter()
    gate = ex.gate(T["T_W_Oi"], T["T_Oi_G"], T["T_W_Of"])
    t_gate = time.perf_counter() - t0
    seeds = plan_seeds(ids, args.seed)
    recs, queries, cands = [], [], []
    for k in range(len(ids)):
        cand = {"T_W_Oi": T["T_W_Oi"][k], "T_O_G": T["T_Oi_G"][k], "T_W_Of": T["T_W_Of"][k]}
        rec, _ = ex.run(gate, k, cand, int(seeds[k]))
        recs.append(rec)
        cands.append(cand)
        if rec["gate"]:
            q_L_i = gate.q_pick[k, gate.pick_count[k] - 1]
            queries.append((q_L_i, gate.q_place[k, 0], T["T_Oi_G"][k], int(seeds[k]), rec["planning_time"]))
    wall = time.perf_counter() - t_all
    plan_s = sum(r["planning_time"] for r in recs)
    phys_s = sum(r["physics_time"] for r in recs)
    sim_s = sum(r["sim_time"] for r in recs)
    n = len(recs)
    print(f"{n} candidates in {wall:.1f} s: {60 * n / wall:.1f} candidates/min per worker, {wall / n:.2f} s each "
          f"(goal <= 1.4 s); success {np.mean([r['success'] for r in recs]):.1%}, gate {np.mean(gate.ok):.1%}, "
          f"executed {sum(r['plan'] for r in recs)}")
    print(f"time split: gate {t_gate:.1f} s ({t_gate / wall:.0%}), planning {plan_s:.1f} s ({plan_s / wall:.0%}), "
          f"physics {phys_s:.1f} s ({phys_s / wall:.0%}), other {wall - t_gate - plan_s - phys_s:.1f} s")
    by_status = {}  # plan_status -> (transits, planning s)
    for r in recs:
        if r["gate"]:
            count, secs = by_status.get(r["plan_status"], (0, 0.0))
            by_status[r["plan_status"]] = (count + 1, secs + r["planning_time"])
    print("planning by plan_status: " + ", ".join(f"{s} {c} ({t:.1f} s)" for s, (c, t) in sorted(by_status.items())))
    if phys_s:
        print(f"physics: {sim_s:.1f} s simulated in {phys_s:.1f} s ({sim_s / phys_s:.2f}x real time, "
              f"{sim_s / ex.world.config.dt / phys_s:,.0f} steps/s)")

    ref = Planner(ex.ctx.checker, ex.config.planner, batched_edges=False)
    ours, theirs = [], []
    for q0, q1, T_O_G, seed, t_ours in queries:
        r = ref.plan(q0, q1, T_O_G=T_O_G, seed=seed)
        ours.append(t_ours)
        theirs.append(r.planning_time)
    if queries:
        a, b = statistics.median(ours), statistics.median(theirs)
        print(f"planning, median of {len(queries)} transits: batched motion validator {1000 * a:.0f} ms, "
              f"OMPL per-state validity calls {1000 * b:.0f} ms; ratio {b / a:.1f}x")

    executed = [k for k, r in enumerate(recs) if r["physics_time"] > 0][: args.physics_ref]
    if executed:
        sim = replace(ex.config.sim, stepping="newton")
        ref_ex = Executor(ex.ctx, ex.world.scene, replace(ex.config, sim=sim), "cpu")
        ref_recs = [ref_ex.run(gate, k, cands[k], int(seeds[k]))[0] for k in executed]
        mine = [recs[k] for k in executed]
        rate = lambda rs: sum(r["sim_time"] for r in rs) / ex.world.config.dt / sum(r["physics_time"] for r in rs)
        a, b = rate(mine), rate(ref_recs)
        differ = sum(r["failure"] != q["failure"] for r, q in zip(mine, ref_recs))
        d_t = np.nanmax([abs(r["e_t"] - q["e_t"]) for r, q in zip(mine, ref_recs)])
        print(f"physics, {len(executed)} candidates: MuJoCo stepped directly {a:,.0f} steps/s, Newton SolverMuJoCo.step "
              f"{b:,.0f} steps/s; ratio {a / b:.1f}x; outcomes differ in {differ}, max |delta e_t| {1000 * d_t:.2f} mm")


if __name__ == "__main__":
    main()
