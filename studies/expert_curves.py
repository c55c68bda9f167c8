"""The network's and its search teacher's held-out curves over a generalist run, from iteration 0.

    python studies/expert_curves.py --run runs/expert --checkpoints runs/expert_ckpts \
        --out docs/generalization/expert_curves.json --figure docs/generalization/expert_curves.png

For every checkpoint of the run (``--checkpoints``: a folder of the run's checkpoint steps; a
run keeps only its newest ``keep_checkpoints``, so copy them aside while it trains to have
them all) and for the initial network (iteration 0, the seed's ``init``), the greedy network
and the teacher of the expert phase (the network improved by its own rollouts,
``search_budget`` candidates per AUV, :func:`apaa_jax.training.generalist.search_policy`) play
the run's own held-out scenarios of one size (``--size``, the learning curve's
``eval_scenarios``). The teacher is evaluated at the first checkpoint, every
``--teacher-every``-th one after it and the last (it costs ``N_u x budget`` rollouts per
decision; the initial network's would run every rollout to the step limit). ``random``,
``random-macro``, ``greedy`` and
``coalition`` on the same scenarios are the reference lines. Wall time per checkpoint comes
from the run's ``timing.json`` (compile included, as the run spent it).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import jax
import numpy as np

from apaa_jax.play.evaluation import evaluate_batch, evaluate_jit, per_scenario
from apaa_jax.policies import CLASSICAL
from apaa_jax.training.checkpoint import Checkpointer
from apaa_jax.training.generalist import network_policy, search_policy
from apaa_jax.training.generalist_loop import heldout_batches
from apaa_jax.training.make_train import seed_keys
from apaa_jax.training.provenance import provenance
from apaa_jax.training.runs import program_of
from apaa_jax.training.seed_blocks import SeedLayout

REFERENCES = ("random", "random-macro", "greedy", "coalition")



def _fractions(metrics, batch) -> dict:
    per = per_scenario(metrics, batch)
    return {k: float(np.mean(per[k])) for k in ("task_fraction", "salvage_rate")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--run", required=True)
    ap.add_argument("--checkpoints", default=None, help="default: the run's checkpoints/")
    ap.add_argument("--size", default="3x5")
    ap.add_argument("--teacher-every", type=int, default=4)
    ap.add_argument("--budget", type=int, default=None, help="default: the run's search_budget")
    ap.add_argument("--out", required=True)
    ap.add_argument("--figure", default=None)
    args = ap.parse_args()

    run = Path(args.run)
    stored = json.loads((run / "config.json").read_text())
    program = program_of(stored)
    train = program.programs()["train"]
    config = program.config
    budget = args.budget or config.generalist.search_budget
    batch = heldout_batches(train, config.generalist.eval_scenarios)[args.size]
    layout = SeedLayout.from_dict(stored["layout"])
    keys = seed_keys(config, layout.indices())
    template = jax.eval_shape(jax.vmap(train.init), keys)
    ck_dir = Path(args.checkpoints) if args.checkpoints else run / "checkpoints"
    steps = sorted(int(p.name) for p in ck_dir.iterdir() if p.name.isdigit())
    timeline = json.loads((run / "timing.json").read_text())["timeline"]
    wall = {int(pos): w for pos, w, _ in timeline}

    refs = {name: _fractions(evaluate_jit(CLASSICAL[name], batch), batch) for name in REFERENCES}
    # One program each for the network and the teacher, the parameters an argument.
    net_eval = jax.jit(lambda p, b: evaluate_batch(
        network_policy(train.network, p, config.interface), b))
    teacher_eval = jax.jit(lambda p, b: evaluate_batch(search_policy(train.network, p, budget), b))
    print("references:", {k: round(v["task_fraction"], 4) for k, v in refs.items()}, flush=True)

    def params_at(step):
        if step == 0:
            return jax.tree.map(lambda x: x[0], jax.vmap(train.init)(keys).params)
        ck = Checkpointer(ck_dir, keep=10**6)
        try:
            state = ck.restore(template, step=step)
        finally:
            ck.close()
        return jax.tree.map(lambda x: x[0], layout.select(state).params)

    rows = []
    for i, step in enumerate([0, *steps]):
        params = params_at(step)
        row = {"iteration": step, "wall_s": 0.0 if step == 0 else wall.get(step),
               "network": _fractions(net_eval(params, batch), batch)}
        # The initial network's episodes run to the step limit, and so do its rollouts: its
        # teacher would cost ~70x a trained one's, so the teacher's curve starts at the first
        # checkpoint.
        if step > 0 and ((i - 1) % args.teacher_every == 0 or step == steps[-1]):
            row["teacher"] = _fractions(teacher_eval(params, batch), batch)
        rows.append(row)
        print(step, row.get("wall_s"), round(row["network"]["task_fraction"], 4),
              round(row["teacher"]["task_fraction"], 4) if "teacher" in row else "", flush=True)

    phases = [(p, n) for p, n in program.phases() if n]
    out = {"run": str(run), "size": args.size, "scenarios": int(config.generalist.eval_scenarios),
           "budget": budget, "phases": phases, "references": refs, "rows": rows,
           "cpu": provenance()["cpu_model"],
           "command": "python studies/expert_curves.py " + " ".join(
               f"--{k.replace('_', '-')} {v}" for k, v in vars(args).items() if v is not None)}
    Path(args.out).write_text(json.dumps(out, indent=1))
    if args.figure:
        plot(out, args.figure)


def replot(json_path, figure) -> None:
    """Redraw the figure of a written JSON (``python -c "from studies.expert_curves import
    replot; replot(JSON, PNG)"``)."""
    plot(json.loads(Path(json_path).read_text()), figure)


def plot(out: dict, path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = out["rows"]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    it = [r["iteration"] for r in rows]
    net = [r["network"]["task_fraction"] for r in rows]
    t_rows = [r for r in rows if "teacher" in r]
    styles = {"random": ("grey", ":"), "random-macro": ("tab:purple", "-."),
              "greedy": ("tab:green", (0, (5, 2))), "coalition": ("tab:red", "--")}
    values = [r["network"]["task_fraction"] for r in rows] + [
        r["teacher"]["task_fraction"] for r in t_rows]
    low = min(min(values), *(ref["task_fraction"] for name, ref in out["references"].items()
                             if name != "random")) - 0.03
    for ax in axes:
        for name, ref in out["references"].items():
            color, ls = styles[name]
            off = ref["task_fraction"] < low
            ax.axhline(max(ref["task_fraction"], low), color=color, lw=1.0, ls=ls,
                       label=f"{name} {ref['task_fraction']:.3f}" + (" (below the axis)"
                                                                     if off else ""))
        ax.set_ylim(low, 1.0)
        ax.grid(alpha=0.3)
        ax.set_ylabel(f"held-out {out['size']} task reward / max")
    axes[0].plot(it, net, "o-", ms=3, color="tab:blue", label="network (greedy)")
    axes[0].plot([r["iteration"] for r in t_rows], [r["teacher"]["task_fraction"] for r in t_rows],
                 "s-", ms=4, color="tab:orange", label=f"teacher (search, K = {out['budget']})")
    end = 0
    for phase, n in out["phases"]:
        end += n
        if end < it[-1]:
            axes[0].axvline(end, color="grey", lw=0.8)
            axes[0].text(end, axes[0].get_ylim()[0], f" {phase} ends", fontsize=7, color="grey",
                         va="bottom")
    axes[0].set_xlabel("iteration")
    axes[0].set_title("from iteration 0", fontsize=9)
    timed = [r for r in rows if r["wall_s"] is not None]
    axes[1].plot([r["wall_s"] / 60 for r in timed], [r["network"]["task_fraction"] for r in timed],
                 "o-", ms=3, color="tab:blue", label="network (greedy)")
    tt = [r for r in t_rows if r["wall_s"] is not None]
    axes[1].plot([r["wall_s"] / 60 for r in tt], [r["teacher"]["task_fraction"] for r in tt], "s-",
                 ms=4, color="tab:orange", label=f"teacher (search, K = {out['budget']})")
    axes[1].set_xlabel(f"training wall time, minutes ({out['cpu']}, compile included)")
    axes[1].set_title("against wall time", fontsize=9)
    axes[1].legend(fontsize=7, loc="lower right", ncol=2)
    fig.suptitle(f"expert iteration: the network and its teacher on {out['scenarios']} held-out "
                 f"{out['size']} scenarios", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    main()
