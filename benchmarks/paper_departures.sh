#!/usr/bin/env bash
# docs/paper.md's departures table: each row is the default learner with one departure
# from the 2002 paper undone (tuning seeds 100-104, the benchmark's budget), then the
# paper's learner itself. Resumable: a finished run is skipped (resume=auto), one job.
#   bash benchmarks/paper_departures.sh [ROW...]
set -euo pipefail
cd "$(dirname "$0")/.."
declare -A ROWS=(
  [default]=""
  [nstep1]="algo.nstep=1"
  [critic_paper_state]="critic=ngnet_full"
  [critic_u_itself]="critic.features=[hip_z,hip_vel,theta,dtheta,contact,action_flexor]"
  [sgd]="algo.update.optimizer=sgd algo.update.lr=0.1"
  [paper]="algo=paper algo.update.lr=0.1"
)
set -f  # the overrides hold brackets: no globbing of them
for row in "${@:-default nstep1 critic_paper_state critic_u_itself sgd paper}"; do
  for r in $row; do
    [[ -v "ROWS[$r]" ]] || { echo "unknown row $r (one of: ${!ROWS[*]})" >&2; exit 2; }
    # shellcheck disable=SC2086
    python experiments/train.py -m experiment=paper_departures ${ROWS[$r]} resume=auto \
      "hydra.sweep.dir=multirun/paper/departures/$r"
  done
done
