#!/usr/bin/env bash
# The paper's experiment in the pymunk soccer world, by hand: the chain of commands that
# `vslearn pipeline --budget paper` runs for you (same options, same files).
# Usage: examples/paper_in_simulation.sh [OUT_DIR]      (about 1.5 h on 2 cores)
set -euo pipefail
out=${1:-paper_run}

# 1. random-action episodes in the simulation: the data the local predictive models come from
vslearn collect --out "$out/logs/pass" --episodes 100 --behaviour random --scenario pass --no-images --seed 0
vslearn collect --out "$out/logs/shoot" --episodes 100 --behaviour random --scenario shoot --no-images --seed 1
# 2. one CVA model per (observer, target): the paper's Table 1
vslearn identify "$out/logs" --out "$out/models" --lmax 4 --nmax 6
# 3. modular Q-learning on the estimated states: the passer first, then the shooter with it
# the paper's learner: transfer re-learns its Q tables (without --learner: PPO, docs/learning.md)
vslearn train --models "$out/models" --role passer --out "$out/passer" --seed 0 --learner paper
vslearn train --models "$out/models" --role shooter --passer "$out/passer" --out "$out/shooter" --seed 1 \
    --learner paper
# 4. trials of the pair, beside the scripted baseline: report.md with Table 2 in simulation
vslearn evaluate --passer "$out/passer" --shooter "$out/shooter" --out "$out/evaluate" --trials 200 \
    --training "$out/passer" --training "$out/shooter" --seed 2
# 5. the paper's schedule into the gapped world: explore 80/20, re-identify, re-learn, evaluate
vslearn transfer --models "$out/models" --passer "$out/passer" --shooter "$out/shooter" \
    --out "$out/transfer" --world real --seed 3
echo "reports: $out/evaluate/report.md $out/transfer/report.md"
