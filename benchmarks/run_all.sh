#!/usr/bin/env bash
# Rerun the speed benchmarks and record them in docs/performance.md (run on a quiet machine: ~15 min here).
#   ./dev bash benchmarks/run_all.sh
set -euo pipefail
cd "$(dirname "$0")/.."
python benchmarks/bench_symbolic.py --repeats 20 --write
python benchmarks/bench_renderer.py --frames 100000 --batch 256 --threads 1 2 --write
python benchmarks/bench_ensemble.py --presets quick paper --threads 1 2 --train-steps 10 --paper-train-steps 2 --latency-reps 100
python benchmarks/bench_gp_variance.py --fit-iterations 60 --repeats 3 --threads 2 --write
python benchmarks/bench_mppi.py --commands 30 --tasks 2 --threads 2 --write
python benchmarks/bench_control_step.py --steps 10 --threads 1 2 --write
