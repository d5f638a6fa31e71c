"""Regenerate the numbers and figures the docs publish, one named step each.

    python experiments/reproduce.py --list             # the steps, their commands, their docs
    python experiments/reproduce.py taga_gait speed    # some steps
    python experiments/reproduce.py --all              # every step (hours: PPO is most of it)
    python experiments/reproduce.py --all --dry-run    # print the commands only

Each step runs the commands the docs cite, in order, from the repository root, into
``reproduce/<step>/`` (logs, stderr and then each command's stdout, in
``reproduce/<step>.log``); its last stdout line (the recipes' JSON) is collected into
``reproduce/summary.json``. An interrupted reproduction
is continued by running the same command again: a step whose commands (as listed now)
all succeeded is skipped, and so is each command of a cut step that succeeded; the
training recipes run with ``resume=auto``, so a sweep cut part way resumes its cut runs,
starts its missing ones and leaves its finished ones as they are. CMA-ES has no resume
(a run takes a minute): a CMA-ES sweep cut part way refuses its finished seeds; delete
its folder and run the step again. ``--force`` runs the named steps afresh: delete
``reproduce/<step>/`` first (the recipes refuse folders that hold runs).
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = "reproduce"
PY = sys.executable

# step -> (the doc it feeds, [commands]); {out} is the step's folder
STEPS: dict[str, tuple[str, list[str]]] = {
    "taga_gait": ("docs/physics.md (Taga's gait), docs/speed.md (both backends), README", [
        "experiments/walk.py experiment=taga_gait hydra.run.dir={out}/taga",
        "experiments/walk.py experiment=taga_gait env.backend=native hydra.run.dir={out}/taga_native",
        "experiments/walk.py actor=zero duration_s=20 hydra.run.dir={out}/zero",
        "experiments/walk.py actor=zero duration_s=20 env.backend=native hydra.run.dir={out}/zero_native",
    ]),
    "physics": ("docs/physics.md (the physics step and the control interval)", [
        "benchmarks/measure_physics.py",
    ]),
    "learning": ("docs/learning.md (ten seeds of cpg_actor_critic, ten of cpg_nac)", [
        "experiments/train.py -m experiment=learning_ten_seeds hydra.sweep.dir={out}/cpg_actor_critic",
        "experiments/train.py -m experiment=learning_ten_seeds algo=cpg_nac hydra.sweep.dir={out}/cpg_nac",
        "experiments/summarize.py {out}/cpg_actor_critic --json {out}/cpg_actor_critic.json",
        "experiments/summarize.py {out}/cpg_nac --json {out}/cpg_nac.json",
    ]),
    "advantage": ("docs/learning.md (the likelihood-ratio actor, algo=advantage and algo=advantage_gains, ten seeds; 20 s episodes after the first walk, six; the pair baseline, ten and ten)", [
        "experiments/train.py -m experiment=learning_ten_seeds algo=advantage hydra.sweep.dir={out}/advantage",
        "experiments/train.py -m experiment=learning_ten_seeds algo=advantage_gains hydra.sweep.dir={out}/advantage_gains",
        "experiments/train.py -m experiment=learning_ten_seeds algo=advantage_gains algo.stop_on_walk=true "
        "\"hydra.sweeper.params.seed='10,11,12,13,14,15,16,17,18,19'\" hydra.sweep.dir={out}/advantage_gains_seeds10_19",
        "experiments/train.py -m experiment=learning_ten_seeds algo=advantage_gains algo.episode_s_after_walk=20 "
        "\"hydra.sweeper.params.seed='4,6,7,2,5,8'\" hydra.sweep.dir={out}/advantage_gains_long20",
        "experiments/train.py -m experiment=learning_ten_seeds algo=advantage_pair "
        "hydra.sweep.dir={out}/advantage_pair",
        "experiments/train.py -m experiment=learning_ten_seeds algo=advantage_pair "
        "\"hydra.sweeper.params.seed='10,11,12,13,14,15,16,17,18,19'\" "
        "hydra.sweep.dir={out}/advantage_pair_seeds10_19",
        "experiments/train.py -m experiment=learning_ten_seeds algo=advantage_pair "
        "algo.nstep=170 algo.stop_on_walk=true hydra.sweep.dir={out}/advantage_pair_nstep170",
        "experiments/summarize.py {out}/advantage --json {out}/advantage.json",
        "experiments/summarize.py {out}/advantage_gains --json {out}/advantage_gains.json",
        "experiments/summarize.py {out}/advantage_gains_seeds10_19 --json {out}/advantage_gains_seeds10_19.json",
        "experiments/summarize.py {out}/advantage_gains_long20 --json {out}/advantage_gains_long20.json",
        "experiments/summarize.py {out}/advantage_pair --json {out}/advantage_pair.json",
        "experiments/summarize.py {out}/advantage_pair_seeds10_19 --json {out}/advantage_pair_seeds10_19.json",
        "experiments/summarize.py {out}/advantage_pair_nstep170 --json {out}/advantage_pair_nstep170.json",
    ]),
    "cmaes": ("docs/learning.md (the CMA-ES yardstick, both backends)", [
        "experiments/train_cmaes.py -m experiment=cmaes_ten_seeds hydra.sweep.dir={out}/native",
        "experiments/train_cmaes.py -m experiment=cmaes_ten_seeds env.backend=bullet "
        "\"hydra.sweeper.params.seed='0,1,2,3,4'\" hydra.sweep.dir={out}/bullet",
        "experiments/train_cmaes.py -m experiment=cmaes_ten_seeds "
        "\"hydra.sweeper.params.seed='10,11,12,13,14,15,16,17,18,19'\" hydra.sweep.dir={out}/native_seeds10_19",
        "experiments/summarize.py {out}/native --json {out}/native.json",
        "experiments/summarize.py {out}/bullet --json {out}/bullet.json",
        "experiments/summarize.py {out}/native_seeds10_19 --json {out}/native_seeds10_19.json",
    ]),
    "backends": ("docs/learning.md (learning on PyBullet against native, five seeds)", [
        "experiments/train.py -m experiment=learning_ten_seeds env.backend=bullet algo.stop_on_walk=true "
        "\"hydra.sweeper.params.seed='0,1,2,3,4'\" hydra.sweep.dir={out}/bullet",
        "experiments/summarize.py {out}/bullet --json {out}/bullet.json",
    ]),
    "w_act": ("docs/learning.md (learning the CPG's own weights: free, and its couplings only)", [
        "experiments/train.py -m experiment=learning_ten_seeds actor.learn_w_act=true "
        "algo.stop_when_settled=true \"hydra.sweeper.params.seed='0,1,2,3,4'\" hydra.sweep.dir={out}/from_zero",
        "experiments/summarize.py {out}/from_zero --json {out}/from_zero.json",
        "experiments/train.py -m experiment=learning_ten_seeds actor.learn_w_act=true "
        "actor.w_act_entries=couplings actor.w_act_bound=0.5 algo.update.w_act_lr_scale=0.1 "
        "algo.stop_when_settled=true \"hydra.sweeper.params.seed='0,1,2,3,4'\" hydra.sweep.dir={out}/couplings",
        "experiments/summarize.py {out}/couplings --json {out}/couplings.json",
    ]),
    "robustness": ("docs/robustness.md (Taga's gains, a CMA-ES and two learned results)", [
        "experiments/robustness.py actor.preset=taga hydra.run.dir={out}/taga",
        "experiments/robustness.py actor.preset=taga env.backend=native hydra.run.dir={out}/taga_native",
        "experiments/robustness.py from_run=reproduce/cmaes/native/seed0 controller=result "
        "hydra.run.dir={out}/cmaes_seed0",
        "experiments/robustness.py from_run=reproduce/learning/cpg_actor_critic/seed0 controller=result "
        "hydra.run.dir={out}/cac_seed0",
        "experiments/robustness.py from_run=reproduce/learning/cpg_actor_critic/seed1 controller=result "
        "hydra.run.dir={out}/cac_seed1",
    ]),
    "ppo": ("docs/results.md (PPO-torque with two rewards, CPG-PPO at two budgets, PPO-virtual, the settings sweep)", [
        "experiments/train_ppo.py -m experiment=ppo_five_seeds hydra.sweep.dir={out}/torque_paper",
        "experiments/train_ppo.py -m experiment=ppo_five_seeds env.reward.preset=locomotion "
        "hydra.sweep.dir={out}/torque_locomotion",
        "experiments/train_ppo.py -m experiment=ppo_five_seeds ppo.env=cpg ppo.episodes=3000 "
        "hydra.sweep.dir={out}/cpg_paper",
        "experiments/train_ppo.py -m experiment=ppo_five_seeds ppo.env=cpg ppo.frames=500000 "
        "hydra.sweep.dir={out}/cpg_paper_500k",
        "experiments/train_ppo.py -m experiment=ppo_five_seeds ppo.env=virtual ppo.frames=500000 "
        "hydra.sweep.dir={out}/virtual_paper_500k",
        "experiments/train_ppo.py -m experiment=ppo_settings_sweep hydra.sweep.dir={out}/settings_sweep",
        "experiments/summarize.py {out}/virtual_paper_500k --json {out}/virtual_paper_500k.json",
        "experiments/summarize.py {out}/settings_sweep --json {out}/settings_sweep.json",
        "experiments/summarize.py {out}/torque_paper --json {out}/torque_paper.json",
        "experiments/summarize.py {out}/torque_locomotion --json {out}/torque_locomotion.json",
        "experiments/summarize.py {out}/cpg_paper --json {out}/cpg_paper.json",
        "experiments/summarize.py {out}/cpg_paper_500k --json {out}/cpg_paper_500k.json",
    ]),
    "compare": ("docs/results.md (the table and the curves)", [
        "experiments/train.py -m experiment=learning_ten_seeds algo.stop_on_walk=true "
        "hydra.sweep.dir={out}/cac_stop_on_walk",
        "experiments/compare.py {out}/cac_stop_on_walk reproduce/advantage/advantage reproduce/cmaes/native "
        "reproduce/ppo/cpg_paper reproduce/ppo/cpg_paper_500k reproduce/ppo/virtual_paper_500k "
        "reproduce/ppo/torque_paper reproduce/ppo/torque_locomotion --out {out}",
        "experiments/compare.py reproduce/advantage/advantage_gains reproduce/cmaes/native "
        "--out {out}/advantage_gains",
        "experiments/compare.py reproduce/advantage/advantage_pair reproduce/cmaes/native "
        "--out {out}/advantage_pair",
        # the rank tests of first walks the docs quote (U and p)
        "experiments/summarize.py reproduce/advantage/advantage_gains --versus reproduce/cmaes/native",
        "experiments/summarize.py reproduce/advantage/advantage_gains_seeds10_19 "
        "--versus reproduce/cmaes/native_seeds10_19",
        "experiments/summarize.py reproduce/advantage/advantage_gains reproduce/advantage/advantage_gains_seeds10_19 "
        "--versus reproduce/cmaes/native reproduce/cmaes/native_seeds10_19",
        "experiments/summarize.py reproduce/advantage/advantage_pair --versus reproduce/cmaes/native",
        "experiments/summarize.py reproduce/advantage/advantage_pair_seeds10_19 "
        "--versus reproduce/cmaes/native_seeds10_19",
        "experiments/summarize.py reproduce/advantage/advantage_pair reproduce/advantage/advantage_pair_seeds10_19 "
        "--versus reproduce/cmaes/native reproduce/cmaes/native_seeds10_19",
        "experiments/summarize.py reproduce/advantage/advantage_pair reproduce/advantage/advantage_pair_seeds10_19 "
        "--versus reproduce/advantage/advantage_gains reproduce/advantage/advantage_gains_seeds10_19",
        "experiments/summarize.py reproduce/backends/bullet --versus reproduce/learning/cpg_actor_critic/seed0 "
        "reproduce/learning/cpg_actor_critic/seed1 reproduce/learning/cpg_actor_critic/seed2 "
        "reproduce/learning/cpg_actor_critic/seed3 reproduce/learning/cpg_actor_critic/seed4",
    ]),
    "benchmark": ("docs/protocol.md (the robust-walk benchmark: the learner and CMA-ES on seeds 0-19, "
                  "the report set on their recorded results, Taga's row; the walk test's calibration)", [
        "experiments/train.py -m experiment=benchmark hydra.sweep.dir={out}/cpg_actor_critic",
        "experiments/train_cmaes.py -m experiment=benchmark_cmaes hydra.sweep.dir={out}/cmaes",
        "experiments/benchmark.py --method cpg_actor_critic {out}/cpg_actor_critic --method cmaes {out}/cmaes "
        "--out {out}/table",
        "benchmarks/calibrate_walk_test.py --seeds 12",
        "benchmarks/backend_agreement.py",
    ]),
    "ppo_benchmark": ("docs/ppo.md (PPO-torque's and CPG-PPO's screens on seeds 100-102, their ten report "
                      "seeds, the diagnostics, the benchmark rows beside the benchmark step's learner and "
                      "CMA-ES on seeds 0-9, PPO-torque's quiet throughput)", [
        "experiments/train_ppo.py -m experiment=screen_ppo hydra.sweep.dir={out}/screen_ppo",
        "experiments/benchmark.py " + " ".join(f"--method n{n} {{out}}/screen_ppo/ppo.n_substeps={n}"
                                               for n in (5, 10, 20)) + " --trial-set selection --out {out}/screen_ppo_table",
        "experiments/train_ppo.py -m experiment=screen_cpg_ppo "
        "hydra.sweep.dir={out}/screen_cpg_ppo",
        "experiments/benchmark.py " + " ".join(f"--method lr{lr} {{out}}/screen_cpg_ppo/ppo.actor_lr={lr}"
                                               for lr in ("0.01", "0.03", "0.1")) + " --trial-set selection "
        "--out {out}/screen_cpg_ppo_table",
        "experiments/train_ppo.py -m experiment=benchmark_ppo hydra.sweep.dir={out}/ppo_torque",
        "experiments/train_ppo.py -m experiment=benchmark_cpg_ppo hydra.sweep.dir={out}/cpg_ppo",
        "benchmarks/ppo_diagnostics.py {out}/ppo_torque",
        "experiments/benchmark.py --method ppo_torque {out}/ppo_torque --method cpg_ppo {out}/cpg_ppo "
        "--method cpg_actor_critic " + " ".join(f"reproduce/benchmark/cpg_actor_critic/seed{s}" for s in range(10))
        + " --method search_cmaes " + " ".join(f"reproduce/benchmark/cmaes/seed{s}" for s in range(10))
        + " --baseline search_cmaes --out {out}/table",
        "benchmarks/bench_ppo.py --envs 64 --intervals 5 --minibatch 4096 --batches 2",
    ]),
    "speed": ("docs/speed.md (throughput, both backends), docs/results.md (PPO throughput)", [
        "benchmarks/bench.py",
        "benchmarks/profile_episode.py --backend native",
        "benchmarks/profile_episode.py --backend bullet",
        "benchmarks/bench_ppo.py --batches 1 --envs 1 16",
        "benchmarks/bench_ppo.py --batches 2 --envs 16 64 --intervals 5",
        # CMA-ES to its first walk, quiet: one run at a time
        "experiments/train_cmaes.py -m experiment=cmaes_ten_seeds hydra.launcher.n_jobs=1 "
        "\"hydra.sweeper.params.seed='0,1,2,3,4'\" hydra.sweep.dir={out}/cmaes_quiet",
        "experiments/summarize.py {out}/cmaes_quiet --json {out}/cmaes_quiet.json",
    ]),
    "reliability": ("docs/reliability.md (fault injection, the NGnet stress test)", [
        "benchmarks/fault_injection.py --out {out}/fault_injection",
        "benchmarks/ngnet_stress.py --out {out}/ngnet_stress.json",
    ]),
    "ngnet": ("docs/ngnet.md (accuracy, the critic in more dimensions)", [
        "benchmarks/bench_ngnet.py",
        "benchmarks/ngnet_dims.py --production fixed",
        "benchmarks/ngnet_dims.py --production neighbour",
    ]),
    "first_episodes": ("docs/learning.md (where the first episodes go)", [
        "benchmarks/gradient_quality.py --episodes 500",
        "benchmarks/gradient_quality.py --signal advantage --lr 0.1 --episodes 500",
    ]),
}  # fmt: skip


RESUMING = ("experiments/train.py", "experiments/train_ppo.py")  # recipes with resume=auto


def commands(step: str, resume: bool = True) -> list[list[str]]:
    """The step's commands; with ``resume``, ``resume=auto`` for the training recipes."""
    out = f"{OUT}/{step}"
    cmds = [shlex.split(c.format(out=out)) for c in STEPS[step][1]]
    return [[PY, *c, *(["resume=auto"] if resume and c[0] in RESUMING else [])] for c in cmds]


def _key(command: list[str]) -> list[str]:
    return [a for a in command if a != "resume=auto"]


def succeeded(entry: dict | None) -> dict[tuple[str, ...], dict]:
    """``summary.json``'s records of ``entry`` with rc 0, by command (without ``resume=auto``)."""
    return {tuple(_key(r["command"])): r for r in (entry or {}).get("results", []) if r["rc"] == 0}


def finished(entry: dict | None, step: str) -> bool:
    """Every command the step lists now is recorded in ``entry`` as succeeded (a step
    whose commands changed since is not finished)."""
    done = succeeded(entry)
    return all(tuple(_key(c[1:])) in done for c in commands(step))


def run_step(step: str, dry: bool, before: dict | None = None, force: bool = False) -> dict:
    """Run the step's commands in order (stopping at a failure); a command ``before``
    records as succeeded is not run again (unless ``force``), its record kept, as long as
    no command before it had to run (what follows a re-run command is run again too)."""
    kept = {} if force else succeeded(before)
    results, ran = [], False
    for cmd in commands(step, resume=not force):
        shown = " ".join(shlex.quote(c) for c in cmd[1:])
        if tuple(_key(cmd[1:])) in kept and not ran:
            print(f"{shown}  (done already)", flush=True)
            results.append(kept[tuple(_key(cmd[1:]))])
            continue
        print(shown, flush=True)
        ran = True
        if dry:
            continue
        t0 = time.perf_counter()
        (ROOT / OUT).mkdir(exist_ok=True)
        with open(ROOT / OUT / f"{step}.log", "a") as log:
            proc = subprocess.run(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=log, text=True)
            log.write(f"--- stdout of {shown}\n{proc.stdout}")  # the tables a script prints
        lines = proc.stdout.strip().splitlines()
        results.append({"command": cmd[1:], "rc": proc.returncode,
                        "wall_s": round(time.perf_counter() - t0, 1),
                        "last_line": lines[-1] if lines else ""})  # fmt: skip
        if proc.returncode != 0:
            print(f"  failed (rc {proc.returncode}); see {OUT}/{step}.log", flush=True)
            break
    return {"doc": STEPS[step][0], "results": results}


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("steps", nargs="*", help=f"of {list(STEPS)}")
    ap.add_argument("--all", action="store_true", help="every step, in the order listed")
    ap.add_argument("--list", action="store_true", help="list the steps and their commands")
    ap.add_argument("--dry-run", action="store_true", help="print the commands, run nothing")
    ap.add_argument("--force", action="store_true",
                    help="run the steps afresh (delete reproduce/<step>/ first)")  # fmt: skip
    args = ap.parse_args(argv)
    if args.list:
        for name, (doc, cmds) in STEPS.items():
            print(f"{name}: {doc}")
            for c in cmds:
                print(f"    python {c.format(out=f'{OUT}/{name}')}")
        return
    steps = list(STEPS) if args.all else args.steps
    unknown = [s for s in steps if s not in STEPS]
    if unknown or not steps:
        ap.error(f"unknown steps {unknown}; choose from {list(STEPS)} or --all" if unknown
                 else "name a step, or --all / --list")  # fmt: skip
    summary_path = ROOT / OUT / "summary.json"
    summary = json.loads(summary_path.read_text()) if summary_path.is_file() else {}
    for step in steps:
        if not args.force and finished(summary.get(step), step):
            print(f"{step}: done already ({OUT}/summary.json); --force to run it again", flush=True)
            continue
        entry = run_step(step, args.dry_run, summary.get(step), args.force)
        if not args.dry_run:
            summary[step] = entry
            summary_path.write_text(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
