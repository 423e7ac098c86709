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
# (require_clean_tree): the records name the tag. A release is made on one processor kind:
# trained models are the same bits only on a processor of their record's vendor
# (docs/reproducibility.md), so the script refuses (exit 2) a machine of another vendor than
# the records already in the results.
set -uo pipefail
export MLFLOW_DISABLE_TELEMETRY=true PYTHONPATH=$PWD
results=${RESULTS:-$PWD}
failed=()
step() {
    echo "== $1 ($(date -u +%FT%TZ))"
    shift
    "$@" || failed+=("$*")
}
same_vendor() {  # the records of $1 were all made on this machine's processor vendor
    python - "$1" <<'PY'
import json, sys
from pathlib import Path
from src.runtime import processor_vendor
vendors = {"GenuineIntel": "Intel", "AuthenticAMD": "AMD"}
here = vendors.get(processor_vendor(), processor_vendor())
records = [json.loads(p.read_text()) for p in Path(sys.argv[1]).glob("*.json")]
cpus = {r.get("environment", {}).get("cpu", "") for r in records}
other = sorted(c for c in cpus if c and here not in c)
if other:
    sys.exit(f"invalid settings: {sys.argv[1]} holds records made on {other}, not on {here}")
PY
}
for problem in "$@"; do
    same_vendor "$results/experiments/$problem/trials" || exit 2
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
