#!/usr/bin/env bash
# The release run: every protocol experiment (paper_* and jac_*, LQR once per size) of the
# problems named, from a clean checkout of the release tag. Records and model files go into
# the checkout named by RESULTS (default: this one), so that the release can run from a
# worktree of the tag while work goes on in main:
#
#   git worktree add ../release results-1 && cd ../release
#   RESULTS=/path/to/main bash experiments/release.sh burgers van_der_pol satellite
#
# Every step skips the trials already recorded, so the script resumes where it stopped; a
# step that fails (a failed trial is recorded as failed) is reported and the rest still run,
# and the script exits 1 at the end. The experiments refuse an edited checkout
# (require_clean_tree): the records name the tag.
set -uo pipefail
export MLFLOW_DISABLE_TELEMETRY=true PYTHONPATH=$PWD
results=${RESULTS:-$PWD}
failed=()
step() {
    echo "== $1 ($(date -u +%FT%TZ))"
    shift
    "$@" || failed+=("$*")
}
for problem in "$@"; do
    out=(paths.records_dir="$results/experiments/$problem/trials"
         paths.models_dir="$results/experiments/$problem/models")
    step "$problem: data" python -m src.data experiment=paper_"$problem" progress=false
    for experiment in paper jac; do
        step "$problem: $experiment" python -m src.run -m experiment="$experiment"_"$problem" "${out[@]}"
    done
    step "$problem: lqr" python -m src.run -m experiment=paper_"$problem" arch=lqr seed=0 "${out[@]}"
done
echo "== done ($(date -u +%FT%TZ)); failed steps: ${#failed[@]}"
for f in "${failed[@]}"; do echo "  FAILED: $f"; done
[ ${#failed[@]} -eq 0 ]
